"""The depth-peeling baseline renderer (thesis 3.3: the classic multi-pass approach the
single-pass fragment-list renderer is compared against).

It computes what :class:`~glvol.render.fraglist.FragmentListRenderer` computes
(``docs/rendering-model.md``), but instead of collecting every fragment of a pixel first it
rasterizes all leaves again for every depth layer and ray casts one segment per layer.

Pass order per frame:

1. :class:`PeelCountPass` (``glsl/depthpeel/count.frag``), once: every fragment adds +1 (back
   face) or -1 (front face) to its pixel's inside counter of its leaf, so the counters start at
   ``#back - #front`` over the whole ray: the inside state at ``t = 0``, exactly as the
   fragment-list kernel derives it from its whole list (a camera inside an object needs no
   special case). The same pass takes the nearest fragment's depth, the first layer's front.
   A samples-passed query gives the number of fragments; zero ends the frame.
2. For each layer ``k = 1 .. max_layers``:

   a. :class:`PeelPass` (``glsl/depthpeel/peel.frag``): all leaves again. Fragments nearer
      than the layer's front were crossed before and are discarded; those within the group
      tolerance of the front (``GROUP_EPSILON_ABS + GROUP_EPSILON_REL * t``, the fragment-list
      walk's rule, ``glsl/lib/fragment_record.glsl``) are appended to the pixel's group
      record, so coincident faces (A - A, A u A) are crossed together; the nearest fragment
      behind the group becomes the next front (atomicMin). A samples-passed query counts the
      fragments behind the groups.

      A group record holds ``group_capacity`` fragments (8 at first). A group with more is
      counted in full but not stored, the frame is finished, then repeated with records of the
      largest group's size (at most ``MAX_GROUP_REGROWS`` times), so no group is ever split or
      cut short: coincident faces have no count limit, as in the fragment-list walk.
   b. :class:`PeelLayerPass` (``glsl/depthpeel/layer.comp``): per pixel, the segment from the
      previous layer to this front (``lib/segment.glsl``), then the group crossing with its
      CSG evaluation and surfaces (``lib/segment_walk.glsl``), the same GLSL as the
      fragment-list kernel; a ray that reaches the early-termination opacity ends here.

   The loop stops when the query of 2a reports no fragment behind any group.

Depth is compared as the bit pattern of the float ``t`` (non-negative floats order like their
bits) with atomicMin, not with a depth attachment: a depth buffer would hold ``t`` only after
a division into [0, 1] (``gl_FragDepth`` is clamped there), so the layers and the coincident
groups would depend on its rounding, and writing ``gl_FragDepth`` disables early depth tests,
so the hardware test would buy nothing. ``t`` is computed by the same vertex shader
(``glsl/fraglist/build.vert``) and the same expression as in the fragment-list build, so both
renderers see bit-identical fragments.

Ray state (colour, transmittance, inside counters, previous t) lives in storage buffers of
per-pixel records that the layer kernel updates in place (``glsl/depthpeel/peel_state.glsl``):
there are no texture copies to ping-pong.

Layer cap: a pixel with more layers than ``RenderOptions.max_layers`` is truncated, and the
frame says so like the fragment-list renderer's K overflow: ``RenderResult.truncated_pixels``
and ``stats["capped_pixels"]`` count the pixels that still had fragments behind the last layer,
``stats["layer_cap_reached"]`` is True, and the render warns (:class:`~glvol.errors.TruncatedImageWarning`)
or, with ``RenderOptions.truncation = "error"``, raises :class:`~glvol.errors.TruncatedImageError`.
Their image is the front part of the ray; the missing part can add at most ``1 - alpha`` (the
transmittance left).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import DeviceLimitError, FragmentOverflowError
from ..gl import layout
from ..gl.context import GLContext
from ..scene.camera import Camera
from ..scene.scene import Scene
from ..gl.uniforms import set_uniforms
from .gpu_scene import GpuScene
from .options import RenderOptions
from .records import light_records, specialization
from .scene_renderer import (RenderResult, SceneRenderer, bind_scene_resources, rasterize_leaves, report_truncation,
                             secondary_ray_truncation, segment_uniforms)

#: Specialization keys of the fragment-list kernel that peeling does not use (no K cap).
FRAGMENT_LIST_ONLY = ("MAX_FRAGMENTS", "EXACT_FRAGMENTS")
#: Fragments a pixel's group record holds in the first frame (PEEL_GROUP_CAPACITY); grown on demand.
INITIAL_GROUP_CAPACITY = 8
#: Frames repeated with larger group records before a frame whose groups still outgrow them raises.
MAX_GROUP_REGROWS = 4


def peel_group_bytes(capacity: int) -> int:
    """Bytes of one PeelGroup record holding ``capacity`` fragments."""
    return layout.peel_group_record(capacity).itemsize


def peel_ray_bytes(num_leaves: int) -> int:
    """Bytes of one PeelRay record of a scene of ``num_leaves`` leaves (std430: a multiple of 16)."""
    return layout.peel_ray_record(num_leaves).itemsize


def grown_capacity(largest: int) -> int:
    """A power of two at least ``largest``: few distinct capacity programs get compiled."""
    return 1 << math.ceil(math.log2(largest))


def peel_layers(renderer, camera: Camera, buffers, max_passes: int, t0: float) -> tuple:
    """The peeling loop of both depth-peeling renderers: ``renderer``'s count pass, then its peel pass
    and layer kernel per pass until no fragment is left to peel or ``max_passes`` ran.

    Returns ``(fragments, passes, t_count, t_peel, t_layers)`` in seconds, ``t_count`` since ``t0``
    (the frame's start: buffer set-up included)."""
    ctx, gpu, options = renderer.glctx.ctx, renderer.gpu, renderer.options
    lights = ctx.buffer(light_records(gpu.scene, camera))
    if gpu.bvh is not None:
        gpu.bvh.reset_stats()
    fragments = renderer.count_pass.run(gpu, camera, buffers)
    t_count = time.perf_counter() - t0
    t_peel = t_layers = 0.0
    passes, left = 0, fragments
    try:
        while left > 0 and passes < max_passes:
            t1 = time.perf_counter()
            left = renderer.peel_pass.run(gpu, camera, buffers)
            passes += 1
            t2 = time.perf_counter()
            renderer.layer_pass.run(gpu, camera, options, buffers, lights, first=passes == 1, last=passes == max_passes)
            ctx.finish()
            t_peel += t2 - t1
            t_layers += time.perf_counter() - t2
    finally:
        lights.release()
    return fragments, passes, t_count, t_peel, t_layers


def peel_result(renderer, camera: Camera, buffers, image, stats: dict, timings: dict, cap_message: str) -> RenderResult:
    """The frame's RenderResult from both depth-peeling renderers: ``stats`` completed with what they
    share, the layer cap (``cap_message``, when pixels were capped) and lost secondary-ray hits reported."""
    gpu, options = renderer.gpu, renderer.options
    capped = stats["capped_pixels"]
    stats.update({"layer_cap_reached": capped > 0, "max_layers": int(options.max_layers),
                  "triangles": gpu.triangle_count, "peel_state_bytes": buffers.nbytes,
                  **{f"{k}_bytes": v for k, v in gpu.memory_bytes().items()}})
    timings["scene_build"] = gpu.build_seconds * 1e3
    truncation = cap_message if capped else None
    # Secondary rays that lost hits, counted per layer invocation (a pixel may count once per layer).
    cut, secondary = secondary_ray_truncation(gpu, camera.width * camera.height)
    if secondary:
        truncation = f"{truncation}; {secondary}" if truncation else secondary
    return RenderResult(image, stats, timings, list(gpu.log), capped + cut, truncation)


class PeelBuffers:
    """Per-viewport state of the peeling passes (``glsl/depthpeel/peel_state.glsl``): ray,
    depth and group records, the output image and the stats counters."""

    def __init__(self, glctx: GLContext, width: int, height: int, num_leaves: int, group_capacity: int):
        ctx = glctx.ctx
        self.width, self.height, self.num_leaves, self.group_capacity = width, height, num_leaves, group_capacity
        pixels = width * height
        sizes = {"PeelRays": pixels * peel_ray_bytes(num_leaves), "PeelGroups": pixels * peel_group_bytes(group_capacity)}
        for name, size in sizes.items():
            if size > glctx.max_ssbo_size:
                raise DeviceLimitError(f"depth peeling at {width}x{height} needs {size / 2**20:.1f} MiB for {name}"
                                       f"{f' ({group_capacity} coincident fragments per group)' if name == 'PeelGroups' else ''}, "
                                       f"above the device's storage-block limit of {glctx.max_ssbo_size / 2**20:.0f} MiB; "
                                       "lower the resolution")
        self.rays = ctx.buffer(reserve=sizes["PeelRays"])
        self.depths = ctx.buffer(reserve=pixels * layout.PEEL_DEPTH.itemsize)
        self.groups = ctx.buffer(reserve=sizes["PeelGroups"])
        self.stats = ctx.buffer(reserve=layout.PEEL_STATS.itemsize)
        self.output = ctx.texture((width, height), 4, dtype="f4")
        self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 1, dtype="f1")])

    def fits(self, width: int, height: int, num_leaves: int, group_capacity: int) -> bool:
        return (self.width, self.height, self.num_leaves, self.group_capacity) == (width, height, num_leaves, group_capacity)

    def reset(self) -> None:
        """Every pixel back to the state before the count pass: no layer crossed, counters 0, no depth."""
        self.rays.clear()
        self.depths.clear(chunk=np.uint32(layout.CONSTANTS["PEEL_NONE"]).tobytes())
        self.groups.clear()
        self.stats.clear()

    def bind(self) -> None:
        b = layout.BINDINGS
        self.rays.bind_to_storage_buffer(b["BINDING_PEEL_RAYS"])
        self.depths.bind_to_storage_buffer(b["BINDING_PEEL_DEPTHS"])
        self.groups.bind_to_storage_buffer(b["BINDING_PEEL_GROUPS"])
        self.stats.bind_to_storage_buffer(b["BINDING_RAY_STATS"])

    @property
    def nbytes(self) -> int:
        return self.rays.size + self.depths.size + self.groups.size + self.width * self.height * 16

    def read_stats(self) -> dict:
        s = np.frombuffer(self.stats.read(), layout.PEEL_STATS)[0]
        return {"samples": int(s["stat_samples"]), "group_overflow_pixels": int(s["stat_group_overflow_pixels"]),
                "capped_pixels": int(s["stat_capped_pixels"]), "layers": int(s["stat_max_layers"]),
                "fragments_crossed": int(s["stat_fragments"]), "largest_group": int(s["stat_largest_group"])}

    def read_image(self) -> np.ndarray:
        """(H, W, 4) float32 premultiplied RGBA, row 0 = top."""
        return np.frombuffer(self.output.read(), np.float32).reshape(self.height, self.width, 4)[::-1].copy()

    def release(self) -> None:
        for obj in (self.rays, self.depths, self.groups, self.stats, self.output, self.fbo):
            obj.release()


class _GeometryPass:
    """A rasterization of every leaf with ``glsl/fraglist/build.vert`` and a peeling fragment
    stage, counted by a samples-passed query."""

    FRAGMENT = None

    def __init__(self, glctx: GLContext):
        self.glctx = glctx
        self._query = glctx.ctx.query(samples=True)

    def program(self, gpu: GpuScene, camera: Camera, group_capacity: int):
        defines = {"NUM_LEAVES": len(gpu.order), "ORTHOGRAPHIC": camera.projection == "orthographic",
                   "PEEL_GROUP_CAPACITY": int(group_capacity)}
        return self.glctx.programs.graphics("fraglist/build.vert", self.FRAGMENT, None, defines)

    def run(self, gpu: GpuScene, camera: Camera, buffers: PeelBuffers) -> int:
        """Draw all leaves; returns the fragments that survived the fragment stage."""
        program, _ = self.program(gpu, camera, buffers.group_capacity)
        buffers.bind()
        with self._query:
            rasterize_leaves(self.glctx, program, gpu, camera, buffers.fbo, {"viewportWidth": camera.width})
        self.glctx.ctx.memory_barrier()
        return int(self._query.samples)


class PeelCountPass(_GeometryPass):
    """Inside counters at t = 0 and the first layer's front; returns the number of fragments."""

    FRAGMENT = "depthpeel/count.frag"


class PeelPass(_GeometryPass):
    """One peeled layer: its group record and the next front; returns the fragments behind it."""

    FRAGMENT = "depthpeel/peel.frag"


class PeelLayerPass:
    """Ray cast of one layer's segment and group crossing (``glsl/depthpeel/layer.comp``)."""

    ENTRY = "depthpeel/layer.comp"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx

    @staticmethod
    def defines(gpu: GpuScene, camera: Camera, options: RenderOptions, group_capacity: int) -> dict:
        d = specialization(gpu.scene, gpu.order, gpu.csg, camera, options)
        return {**{k: v for k, v in d.items() if k not in FRAGMENT_LIST_ONLY}, "PEEL_GROUP_CAPACITY": int(group_capacity)}

    def program(self, gpu: GpuScene, camera: Camera, options: RenderOptions, group_capacity: int):
        return self.glctx.programs.compute(self.ENTRY, self.defines(gpu, camera, options, group_capacity))

    def run(self, gpu: GpuScene, camera: Camera, options: RenderOptions, buffers: PeelBuffers, lights,
            first: bool, last: bool) -> None:
        program, _ = self.program(gpu, camera, options, buffers.group_capacity)
        buffers.bind()
        bind_scene_resources(gpu, lights, buffers.output)
        set_uniforms(program, {
            **segment_uniforms(camera, options, gpu.scene),
            "viewportSize": (camera.width, camera.height),
            "firstLayer": bool(first),
            "lastLayer": bool(last),
        })
        tile = layout.WORK_GROUPS["TILE_SIZE"]
        program.run(group_x=-(-camera.width // tile), group_y=-(-camera.height // tile))
        self.glctx.ctx.memory_barrier()


class DepthPeelingRenderer(SceneRenderer):
    """Multi-volume polyhedral ray casting by front-to-back depth peeling (thesis 3.3 baseline).

    Parameters
    ----------
    scene : Scene
    options : RenderOptions
        As for the fragment-list renderer; ``max_layers`` (default 64) caps the layers per
        frame, ``max_fragments`` / ``exact_fragments`` do not apply (peeling keeps no list).
    glctx : GLContext, optional (default: the process's shared context)
    backend : str, optional
        ``egl`` | ``osmesa`` | ``auto`` for the shared context.

    ``render(camera)`` returns a :class:`~glvol.render.scene_renderer.RenderResult` whose image equals
    the fragment-list renderer's (``tests/test_depthpeel.py`` states the tolerance). Stats:

    =====================  ==========================================================
    key                    meaning
    =====================  ==========================================================
    fragments              fragments rasterized per geometry pass (count-pass query)
    layers                 layers of the deepest pixel
    peel_passes            peel passes run (each rasterizes every leaf once more)
    geometry_passes        peel passes + the count pass
    fragments_crossed      fragments crossed by the layer kernel over all layers
    capped_pixels          pixels with fragments left behind layer ``max_layers``
    layer_cap_reached      ``capped_pixels > 0`` (the image misses their far part)
    group_overflow_pixels  pixel-layers of the last frame repeat whose group outgrew its record (0)
    largest_group          most coincident fragments crossed as one group
    group_capacity         fragments a group record held in the frame returned
    group_regrows          frames repeated with larger group records
    samples                volume sample steps
    =====================  ==========================================================

    ``RenderResult.truncated_pixels`` is ``capped_pixels`` (see the module docstring, "Layer cap").

    The pass order and the design choices are in the module docstring.
    """

    def __init__(self, scene: Scene, options: RenderOptions = None, glctx: GLContext = None, backend: str = None):
        super().__init__(scene, options, glctx, backend)
        self.count_pass = PeelCountPass(self.glctx)
        self.peel_pass = PeelPass(self.glctx)
        self.layer_pass = PeelLayerPass(self.glctx)
        self._buffers = None
        self.group_capacity = INITIAL_GROUP_CAPACITY

    def _buffers_for(self, camera: Camera) -> PeelBuffers:
        n = len(self.gpu.order)
        if self._buffers is None or not self._buffers.fits(camera.width, camera.height, n, self.group_capacity):
            if self._buffers is not None:
                self._buffers.release()
            self._buffers = PeelBuffers(self.glctx, camera.width, camera.height, n, self.group_capacity)
        return self._buffers

    def render(self, camera: Camera) -> RenderResult:
        """Render a frame: the count pass, then peel pass + layer kernel per layer; the frame is
        repeated with larger group records while one of its groups outgrew them."""
        self.glctx.make_current()
        regrow_log = []
        for regrows in range(MAX_GROUP_REGROWS + 1):
            result = self._frame(camera)
            largest = result.stats["largest_group"]
            if result.stats["group_overflow_pixels"] == 0:
                result.stats["group_regrows"] = regrows
                result.log += regrow_log
                report_truncation(result, self.options)
                return result
            grown = grown_capacity(largest)
            regrow_log.append(f"{result.stats['group_overflow_pixels']} pixel layers had more than {self.group_capacity} "
                              f"coincident fragments (largest group {largest}); group records grown to {grown}, "
                              "frame repeated")
            self.group_capacity = grown
        raise FragmentOverflowError(f"depth peeling: groups of coincident fragments still outgrew their records after "
                                    f"{MAX_GROUP_REGROWS} repeats (largest {largest}); the scene has too many coincident faces")

    def _frame(self, camera: Camera) -> RenderResult:
        """One frame with the current group records (the caller repeats it when a group outgrew them)."""
        options = self.options
        t0 = time.perf_counter()
        buffers = self._buffers_for(camera)
        buffers.reset()
        fragments, peel_passes, t_count, t_peel, t_layers = peel_layers(self, camera, buffers, options.max_layers, t0)
        if peel_passes:
            image = buffers.read_image()
            pass_stats = buffers.read_stats()
        else:  # nothing in view
            image = np.zeros((camera.height, camera.width, 4), np.float32)
            pass_stats = {"samples": 0, "group_overflow_pixels": 0, "capped_pixels": 0, "layers": 0, "fragments_crossed": 0,
                          "largest_group": 0}
        total = time.perf_counter() - t0
        stats = {"fragments": fragments, **pass_stats, "group_capacity": buffers.group_capacity,
                 "peel_passes": peel_passes, "geometry_passes": peel_passes + 1}
        timings = {"count": t_count * 1e3, "peel": t_peel * 1e3, "layers": t_layers * 1e3, "total": total * 1e3}
        cap = (f"layer cap reached: {pass_stats['capped_pixels']} of {camera.width * camera.height} pixels still "
               f"had fragments behind layer {options.max_layers} (RenderOptions.max_layers); their far part "
               "is missing from the image (raise max_layers, or truncation='error' to refuse such frames)")
        return peel_result(self, camera, buffers, image, stats, timings, cap)

    def shader_source(self, camera: Camera) -> str:
        """The final GLSL of the layer kernel for this scene and camera."""
        self.glctx.make_current()
        return self.layer_pass.program(self.gpu, camera, self.options, self.group_capacity)[1].text

    def release(self):
        self.glctx.make_current()
        if self._buffers is not None:
            self._buffers.release()
            self._buffers = None
        self.gpu.release()
