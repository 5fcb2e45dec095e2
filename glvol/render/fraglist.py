"""The single-pass fragment-list renderer (thesis 3.2).

Pass order per frame:

1. :class:`FragmentListBuildPass` rasterizes every triangle of every leaf once
   into per-pixel linked lists (head SSBO, node SSBO, atomic counter). On
   overflow the pool grows and the pass reruns; past the memory cap it raises.
2. :class:`RaycastPass` runs the compute kernel ``glsl/fraglist/raycast.comp``
   over a pixel list (a full frame is every pixel, in 8x8 tiles): sort,
   inside state, homogeneous segments, CSG, sampling, compositing.

Both passes take their inputs as arguments and own only their buffers. The renderer base and
the leaf rasterization shared with the depth-peeling baseline are in :mod:`.scene_renderer`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import FragmentOverflowError
from ..gl import layout
from ..gl.context import GLContext
from ..gl.uniforms import set_uniforms
from ..scene.camera import Camera
from ..scene.scene import Scene
from .gpu_scene import GpuScene
from .options import RenderOptions
from .records import light_records, specialization
from .scene_renderer import (RenderResult, SceneRenderer, bind_scene_resources, rasterize_leaves, report_truncation,
                             secondary_ray_truncation, segment_uniforms)

FRAGMENT_NODE_BYTES = layout.FRAGMENT_NODE.itemsize
MAX_REBUILDS = 4


def tile_key(ys, xs, tiles_x: int, tile: int = layout.WORK_GROUPS["TILE_SIZE"]) -> np.ndarray:
    """Rank of pixels in tile-by-tile order: tiles row by row, then pixels row by row inside a tile."""
    ys, xs = np.asarray(ys, np.int64), np.asarray(xs, np.int64)
    return ((ys // tile) * tiles_x + xs // tile) * tile * tile + (ys % tile) * tile + (xs % tile)


def tiled_pixel_list(width: int, height: int, tile: int = layout.WORK_GROUPS["TILE_SIZE"]) -> np.ndarray:
    """All pixels, packed ``x | y << 16`` (GL window y, bottom row 0), ordered tile by tile."""
    ys, xs = np.mgrid[0:height, 0:width]
    order = np.argsort(tile_key(ys, xs, -(-width // tile), tile).ravel(), kind="stable")
    return (xs.ravel().astype(np.uint32) | (ys.ravel().astype(np.uint32) << 16))[order]


def pixels_from_image_coordinates(rows, cols, height: int) -> np.ndarray:
    """Pack image pixels (row 0 = top) for the ray kernel, ordered tile by tile.

    The order does not change the image; it makes the rays of one work group neighbours
    (coherent fetches, similar loop lengths): a random half of a CT's object pixels traced
    in this order took 38 instead of 57 ms here.
    """
    rows, cols = np.asarray(rows, np.int64).ravel(), np.asarray(cols, np.int64).ravel()
    if len(cols):
        order = np.argsort(tile_key(rows, cols, int(cols.max()) // layout.WORK_GROUPS["TILE_SIZE"] + 1), kind="stable")
        rows, cols = rows[order], cols[order]
    return cols.astype(np.uint32) | ((np.uint32(height - 1) - rows.astype(np.uint32)) << 16)


@dataclass
class FragmentLists:
    """Output of the build pass: the per-pixel lists on the GPU."""

    heads: object
    nodes: object
    counter: object
    width: int
    height: int
    fragments: int  # nodes written (= requested)
    capacity: int

    def read(self):
        """Decode to numpy: heads (H, W) uint32 (image rows top first) and nodes (n, 4) with t, meta, normal, next."""
        heads = np.frombuffer(self.heads.read(), np.uint32).reshape(self.height, self.width)[::-1]
        raw = np.frombuffer(self.nodes.read(size=self.fragments * FRAGMENT_NODE_BYTES), np.uint32).reshape(-1, 4)
        return heads, raw

    def counts(self) -> np.ndarray:
        """Fragments per pixel, (H, W) int (row 0 = top), by walking the lists."""
        heads, raw = self.read()
        nxt = raw[:, 3]
        counts = np.zeros(heads.size, np.int64)
        cur = heads.reshape(-1).astype(np.int64)
        nil = layout.CONSTANTS["FRAGMENT_NIL"]
        alive = cur != nil
        while alive.any():
            counts[alive] += 1
            cur[alive] = nxt[cur[alive]]
            alive = cur != nil
        return counts.reshape(heads.shape)


class FragmentListBuildPass:
    """Rasterize every leaf's boundary once into per-pixel fragment lists (thesis 3.2.1)."""

    VERTEX = "fraglist/build.vert"
    FRAGMENT = "fraglist/build.frag"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx
        self._capacity = 0
        self._nodes = None
        self._viewport = None
        self._heads = self._counter = self._fbo = None
        self.log = []

    def _ensure(self, width, height, capacity):
        ctx = self.glctx.ctx
        if self._viewport != (width, height):
            for obj in (self._heads, self._fbo):
                if obj is not None:
                    obj.release()
            self._heads = ctx.buffer(reserve=width * height * 4)
            self._fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 1, dtype="f1")])
            self._viewport = (width, height)
        if self._counter is None:
            self._counter = ctx.buffer(reserve=4)
        if capacity > self._capacity:
            if self._nodes is not None:
                self._nodes.release()
            self._nodes = ctx.buffer(reserve=capacity * FRAGMENT_NODE_BYTES)
            self._capacity = capacity

    @staticmethod
    def first_capacity(options: RenderOptions, max_ssbo_size: int) -> int:
        """Nodes of the first frame's pool: the initial capacity within the memory cap."""
        cap_bytes = min(options.fragment_memory_cap, max_ssbo_size)
        return min(options.initial_fragment_capacity, cap_bytes // FRAGMENT_NODE_BYTES)

    def run(self, gpu: GpuScene, camera: Camera, options: RenderOptions) -> FragmentLists:
        ctx = self.glctx.ctx
        cap_bytes = min(options.fragment_memory_cap, self.glctx.max_ssbo_size)
        capacity = max(self._capacity, self.first_capacity(options, self.glctx.max_ssbo_size))
        ortho = {"ORTHOGRAPHIC": camera.projection == "orthographic"}
        program, _ = self.glctx.programs.graphics(self.VERTEX, self.FRAGMENT, None, ortho)
        for attempt in range(MAX_REBUILDS + 1):
            self._ensure(camera.width, camera.height, capacity)
            self._heads.clear(chunk=b"\xff\xff\xff\xff")
            self._counter.clear()
            self._heads.bind_to_storage_buffer(layout.BINDINGS["BINDING_FRAGMENT_HEADS"])
            self._nodes.bind_to_storage_buffer(layout.BINDINGS["BINDING_FRAGMENT_NODES"])
            self._counter.bind_to_storage_buffer(layout.BINDINGS["BINDING_FRAGMENT_COUNTER"])
            rasterize_leaves(self.glctx, program, gpu, camera, self._fbo, {"viewportWidth": camera.width, "nodeCapacity": capacity})
            ctx.memory_barrier()
            requested = int(np.frombuffer(self._counter.read(), np.uint32)[0])
            if requested <= capacity:
                return FragmentLists(self._heads, self._nodes, self._counter, camera.width, camera.height, requested, capacity)
            grown = 1 << math.ceil(math.log2(requested * 1.25))
            if grown * FRAGMENT_NODE_BYTES > cap_bytes:
                if requested * FRAGMENT_NODE_BYTES > cap_bytes:
                    raise FragmentOverflowError(
                        f"{requested} fragments need {requested * FRAGMENT_NODE_BYTES / 2**20:.0f} MiB, above the cap of "
                        f"{cap_bytes / 2**20:.0f} MiB (fragment_memory_cap / device SSBO limit); lower the resolution or "
                        "the depth complexity"
                    )
                grown = cap_bytes // FRAGMENT_NODE_BYTES
            self.log.append(f"fragment pool overflow: {requested} > {capacity} nodes; grown to {grown}, frame rebuilt")
            capacity = grown
        raise FragmentOverflowError(f"fragment pool still overflowing after {MAX_REBUILDS} rebuilds")

    def release(self):
        for obj in (self._heads, self._nodes, self._counter, self._fbo):
            if obj is not None:
                obj.release()


@dataclass
class RaycastOutput:
    image: np.ndarray  # (H, W, 4) float32 premultiplied RGBA, row 0 = top
    overflow_pixels: int
    max_depth: int
    samples: int
    fragments_read: int


class RaycastPass:
    """Resolve + ray cast of a pixel list (``glsl/fraglist/raycast.comp``)."""

    ENTRY = "fraglist/raycast.comp"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx
        self._stats = None
        self._pixels = {}
        self._output = None
        self._output_size = None

    def program(self, defines: dict):
        return self.glctx.programs.compute(self.ENTRY, defines)

    def _pixel_buffer(self, width, height, pixels):
        ctx = self.glctx.ctx
        if pixels is None:
            key = (width, height)
            if key not in self._pixels:
                self._pixels = {key: (ctx.buffer(tiled_pixel_list(width, height).tobytes()), width * height)}
            return self._pixels[key]
        pixels = np.ascontiguousarray(pixels, np.uint32)
        return ctx.buffer(pixels.tobytes() if len(pixels) else b"\0\0\0\0"), len(pixels)

    def run(self, gpu: GpuScene, lists: FragmentLists, camera: Camera, options: RenderOptions, pixels=None) -> RaycastOutput:
        ctx = self.glctx.ctx
        defines = specialization(gpu.scene, gpu.order, gpu.csg, camera, options)
        program, _ = self.program(defines)
        if self._output_size != (camera.width, camera.height):
            if self._output is not None:
                self._output.release()
            self._output = ctx.texture((camera.width, camera.height), 4, dtype="f4")
            self._output_size = (camera.width, camera.height)
        if pixels is not None:
            self._output.write(np.zeros((camera.height, camera.width, 4), np.float32).tobytes())
        if self._stats is None:
            self._stats = ctx.buffer(reserve=layout.RAY_STATS.itemsize)
        self._stats.clear()
        pixel_buffer, count = self._pixel_buffer(camera.width, camera.height, pixels)
        lights = ctx.buffer(light_records(gpu.scene, camera))
        b = layout.BINDINGS
        lists.heads.bind_to_storage_buffer(b["BINDING_FRAGMENT_HEADS"])
        lists.nodes.bind_to_storage_buffer(b["BINDING_FRAGMENT_NODES"])
        pixel_buffer.bind_to_storage_buffer(b["BINDING_PIXELS"])
        self._stats.bind_to_storage_buffer(b["BINDING_RAY_STATS"])
        bind_scene_resources(gpu, lights, self._output)
        set_uniforms(program, {**segment_uniforms(camera, options, gpu.scene), "pixelCount": int(count), "viewportWidth": camera.width})
        groups = -(-count // layout.WORK_GROUPS["RAY_GROUP_SIZE"])
        if groups:
            program.run(group_x=groups)
        ctx.memory_barrier()
        image = np.frombuffer(self._output.read(), np.float32).reshape(camera.height, camera.width, 4)[::-1].copy()
        stats = np.frombuffer(self._stats.read(), layout.RAY_STATS)[0]
        lights.release()
        if pixels is not None:
            pixel_buffer.release()
        return RaycastOutput(image, int(stats["stat_overflow_pixels"]), int(stats["stat_max_depth"]),
                             int(stats["stat_samples"]), int(stats["stat_fragments"]))

    def release(self):
        for obj in (self._stats, self._output, *(p for p, _ in self._pixels.values())):
            if obj is not None:
                obj.release()


class FragmentListRenderer(SceneRenderer):
    """Single-pass multi-volume polyhedral ray casting (thesis Ch. 3).

    Parameters
    ----------
    scene : Scene
    options : RenderOptions
    glctx : GLContext, optional (default: the process's shared context)

    ``render(camera)`` returns a :class:`RenderResult`. GPU resources of the
    scene are built on construction; frames reuse them.
    """

    def __init__(self, scene: Scene, options: RenderOptions = None, glctx: GLContext = None, backend: str = None):
        super().__init__(scene, options, glctx, backend)
        self.build_pass = FragmentListBuildPass(self.glctx)
        self.raycast_pass = RaycastPass(self.glctx)

    def frame_memory(self) -> dict:
        """The fragment pool of the first frame (it grows on overflow, within fragment_memory_cap)."""
        nodes = FragmentListBuildPass.first_capacity(self.options, self.glctx.max_ssbo_size)
        return {"fragment pool (first frame)": nodes * FRAGMENT_NODE_BYTES}

    def build_fragments(self, camera: Camera) -> FragmentLists:
        self.glctx.make_current()
        return self.build_pass.run(self.gpu, camera, self.options)

    def render(self, camera: Camera, pixels=None) -> RenderResult:
        """Render a frame (or only ``pixels``, packed by :func:`pixels_from_image_coordinates`)."""
        ctx = self.glctx.ctx
        t0 = time.perf_counter()
        lists = self.build_fragments(camera)  # makes the context current
        ctx.finish()
        t1 = time.perf_counter()
        if self.gpu.bvh is not None:
            self.gpu.bvh.reset_stats()
        out = self.raycast_pass.run(self.gpu, lists, camera, self.options, pixels)
        ctx.finish()
        t2 = time.perf_counter()
        log = list(self.gpu.log) + self.build_pass.log
        self.build_pass.log = []
        truncation = None
        traced = camera.width * camera.height if pixels is None else len(pixels)
        if out.overflow_pixels:
            truncation = (f"{out.overflow_pixels} of {traced} pixels had more than K={self.options.max_fragments} "
                          f"fragments (the deepest {out.max_depth}); their farthest fragments were dropped, so each "
                          "misses at most its remaining transmittance (raise max_fragments up to 256, or "
                          "exact_fragments=True; truncation='error' refuses such frames)")
        secondary = secondary_ray_truncation(self.gpu, traced)
        truncated_pixels = out.overflow_pixels + secondary[0]  # a pixel cut both ways counts twice
        if secondary[1]:
            truncation = f"{truncation}; {secondary[1]}" if truncation else secondary[1]
        stats = {
            "fragments": lists.fragments,
            "fragment_capacity": lists.capacity,
            "fragment_pool_bytes": lists.capacity * FRAGMENT_NODE_BYTES,
            "max_depth": out.max_depth,
            "overflow_pixels": out.overflow_pixels,
            "samples": out.samples,
            "triangles": self.gpu.triangle_count,
            **{f"{k}_bytes": v for k, v in self.gpu.memory_bytes().items()},
            **self.gpu.empty_space_stats(),
            **(self.gpu.bvh.bvh.stats() if self.gpu.bvh is not None else {}),
        }
        timings = {"fragments": (t1 - t0) * 1e3, "raycast": (t2 - t1) * 1e3, "total": (t2 - t0) * 1e3,
                   "scene_build": self.gpu.build_seconds * 1e3}
        result = RenderResult(out.image, stats, timings, log, truncated_pixels, truncation)
        report_truncation(result, self.options)
        return result

    def shader_source(self, camera: Camera) -> str:
        """The final GLSL of the ray kernel for this scene and camera."""
        self.glctx.make_current()
        defines = specialization(self.scene, self.gpu.order, self.gpu.csg, camera, self.options)
        return self.raycast_pass.program(defines)[1].text

    def release(self):
        self.glctx.make_current()
        self.build_pass.release()
        self.raycast_pass.release()
        self.gpu.release()


#: ``render(renderer=...)`` names -> renderer class (module, class name): fragment lists, single and dual peeling.
RENDERERS = {"fraglist": (".fraglist", "FragmentListRenderer"), "depthpeel": (".depthpeel", "DepthPeelingRenderer"),
             "dualpeel": (".dualpeel", "DualDepthPeelingRenderer")}


def renderer_class(name: str) -> type:
    """The renderer class of a :data:`RENDERERS` name; other names are refused."""
    import importlib

    from ..validation import ValidationError

    if name not in RENDERERS:
        raise ValidationError(f"renderer must be one of {', '.join(RENDERERS)}, got {name!r}")
    module, cls = RENDERERS[name]
    return getattr(importlib.import_module(module, __package__), cls)


def render(scene: Scene, camera: Camera = None, options: RenderOptions = None, backend: str = None,
           renderer: str = "fraglist", **option_changes) -> np.ndarray:
    """Render ``scene`` and return the (H, W, 4) float32 premultiplied RGBA image (row 0 = top).

    ``renderer``: "fraglist" (single-pass fragment lists), "depthpeel" (depth peeling) or
    "dualpeel" (dual depth peeling); all three draw the same image. ``option_changes`` are
    :class:`RenderOptions` fields (step_factor, max_fragments, ...).
    """
    cls = renderer_class(renderer)
    options = (options or RenderOptions()).with_(**option_changes) if option_changes else (options or RenderOptions())
    camera = camera or scene.camera or scene.default_camera()
    renderer = cls(scene, options, backend=backend)
    try:
        return renderer.render(camera).image
    finally:
        renderer.release()
