"""Dual depth peeling (Bavoil & Myers 2008), the stronger multi-pass baseline: the thesis (3.3)
compares the single-pass fragment lists against it, and VTK uses it for translucency.

It computes what :class:`~glvol.render.depthpeel.DepthPeelingRenderer` and the fragment-list
renderer compute (``docs/rendering-model.md``, "Dual depth peeling"), peeling the nearest and
the farthest unpeeled layer of every pixel in the same pass, so a pixel of ``L`` layers needs
about ``L / 2`` geometry passes instead of ``L``.

Pass order per frame:

1. The count pass (``glsl/depthpeel/dual_count.frag``), once: the inside counters at ``t = 0``
   as in single peeling, and the first front (atomicMin of the depth key) and back (atomicMax):
   Bavoil & Myers' min/max blending of ``(-depth, depth)``, on the exact float keys single
   peeling uses (``glvol/render/depthpeel.py``, "Depth is compared as the bit pattern").
2. For each pass ``k = 1 .. ceil(max_layers / 2)``:

   a. The peel pass (``glsl/depthpeel/dual_peel.frag``): all leaves again. Of the unpeeled
      fragments (``front <= key <= back``), those within the group tolerance of the front form
      the front group (the single-peeling group record); the others within the group tolerance
      below the back form the back chunk, pushed on the pixel's back stack; the nearest and
      farthest of the rest are the next front and back, and a samples-passed query counts them.
   b. The layer kernel (``glsl/depthpeel/dual_layer.comp``): while fragments remain between
      front and back, the segment up to the front group and the group's crossing, as in single
      peeling; once none remain (the front and the back met), the front group and the whole back
      stack are sorted by ``t`` and walked as the fragment-list kernel walks its list (grouping
      from each group's first fragment, CSG, surfaces in leaf order). The compositing therefore
      stays front to back along every ray with the exact segment walk, and the images are those
      of the other two renderers (``tests/test_dualpeel.py``).

   The loop stops when the query of 2a reports no fragment between any front and back.

Memory: the single-peeling state (``PeelRay``, ``PeelGroup``) plus a 16-byte ``DualDepth`` and a
back stack of ``4 + 12 * back_capacity`` bytes per pixel: the back layers must wait for the
front ones, since compositing is not commutative. ``back_capacity`` starts at
``INITIAL_BACK_CAPACITY`` fragments and, like the group records, is grown to the largest stack's
size (a power of two) and the frame repeated when a pixel peeled more (``stats["back_regrows"]``).

Layer cap: ``RenderOptions.max_layers`` caps the layers peeled per pixel, front and back
together, so a frame runs at most ``ceil(max_layers / 2)`` peel passes. A pixel whose front and
back have not met by then is truncated: its image is the front part of the ray (its back stack
is dropped), off by at most the transmittance left, and the frame reports it as single peeling
does (``truncated_pixels``, ``stats["capped_pixels"]``, ``stats["layer_cap_reached"]``,
:class:`~glvol.errors.TruncatedImageWarning` or, with ``truncation="error"``,
:class:`~glvol.errors.TruncatedImageError`).
"""
from __future__ import annotations

import time

import numpy as np

from ..errors import DeviceLimitError, FragmentOverflowError
from ..gl import layout
from ..gl.context import GLContext
from ..gl.uniforms import set_uniforms
from ..scene.camera import Camera
from ..scene.scene import Scene
from .depthpeel import (INITIAL_GROUP_CAPACITY, MAX_GROUP_REGROWS, PeelLayerPass, grown_capacity, peel_group_bytes,
                        peel_layers, peel_ray_bytes, peel_result)
from .gpu_scene import GpuScene
from .options import RenderOptions
from .scene_renderer import (RenderResult, SceneRenderer, bind_scene_resources, rasterize_leaves, report_truncation,
                             segment_uniforms)

#: Back fragments a pixel's back stack holds in the first frame (DUAL_BACK_CAPACITY); grown on demand.
INITIAL_BACK_CAPACITY = 16


def dual_back_bytes(capacity: int) -> int:
    """Bytes of one DualBack record holding ``capacity`` fragments."""
    return layout.dual_back_record(capacity).itemsize


def dual_passes(max_layers: int) -> int:
    """Peel passes a frame runs at most: two layers (front and back) per pass."""
    return -(-int(max_layers) // 2)


class DualPeelBuffers:
    """Per-viewport state of the dual peeling passes (``glsl/depthpeel/dual_state.glsl``): the
    single-peeling ray and group records, the dual depth records, the back stacks, the output image
    and the stats counters."""

    def __init__(self, glctx: GLContext, width: int, height: int, num_leaves: int, group_capacity: int,
                 back_capacity: int):
        ctx = glctx.ctx
        self.shape = (width, height, num_leaves, group_capacity, back_capacity)
        self.width, self.height, self.group_capacity, self.back_capacity = width, height, group_capacity, back_capacity
        pixels = width * height
        sizes = {"PeelRays": pixels * peel_ray_bytes(num_leaves), "PeelGroups": pixels * peel_group_bytes(group_capacity),
                 "DualBacks": pixels * dual_back_bytes(back_capacity)}
        for name, size in sizes.items():
            if size > glctx.max_ssbo_size:
                detail = {"PeelGroups": f" ({group_capacity} coincident fragments per group)",
                          "DualBacks": f" ({back_capacity} back fragments per pixel)"}.get(name, "")
                raise DeviceLimitError(f"dual depth peeling at {width}x{height} needs {size / 2**20:.1f} MiB for {name}"
                                       f"{detail}, above the device's storage-block limit of "
                                       f"{glctx.max_ssbo_size / 2**20:.0f} MiB; lower the resolution")
        self.rays = ctx.buffer(reserve=sizes["PeelRays"])
        self.depths = ctx.buffer(reserve=pixels * layout.DUAL_DEPTH.itemsize)
        self.groups = ctx.buffer(reserve=sizes["PeelGroups"])
        self.backs = ctx.buffer(reserve=sizes["DualBacks"])
        self.stats = ctx.buffer(reserve=layout.DUAL_STATS.itemsize)
        self.output = ctx.texture((width, height), 4, dtype="f4")
        self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 1, dtype="f1")])

    def fits(self, *shape) -> bool:
        return self.shape == shape

    def reset(self) -> None:
        """Every pixel back to the state before the count pass: nothing peeled, counters 0."""
        none, no_back = layout.CONSTANTS["PEEL_NONE"], 0  # no_back: DUAL_NO_BACK, the atomicMax identity
        self.rays.clear()
        self.depths.clear(chunk=np.array([none, no_back, none, no_back], np.uint32).tobytes())
        self.groups.clear()
        self.backs.clear()
        self.stats.clear()

    def bind(self) -> None:
        b = layout.BINDINGS
        self.rays.bind_to_storage_buffer(b["BINDING_PEEL_RAYS"])
        self.depths.bind_to_storage_buffer(b["BINDING_DUAL_DEPTHS"])
        self.groups.bind_to_storage_buffer(b["BINDING_PEEL_GROUPS"])
        self.backs.bind_to_storage_buffer(b["BINDING_DUAL_BACKS"])
        self.stats.bind_to_storage_buffer(b["BINDING_RAY_STATS"])

    @property
    def nbytes(self) -> int:
        return self.rays.size + self.depths.size + self.groups.size + self.backs.size + self.width * self.height * 16

    def read_stats(self) -> dict:
        s = np.frombuffer(self.stats.read(), layout.DUAL_STATS)[0]
        return {"samples": int(s["stat_samples"]), "group_overflow_pixels": int(s["stat_group_overflow_pixels"]),
                "capped_pixels": int(s["stat_capped_pixels"]), "layers": int(s["stat_max_layers"]),
                "fragments_crossed": int(s["stat_fragments"]), "largest_group": int(s["stat_largest_group"]),
                "back_overflow_pixels": int(s["stat_back_overflow_pixels"]), "largest_back": int(s["stat_largest_back"])}

    def read_image(self) -> np.ndarray:
        """(H, W, 4) float32 premultiplied RGBA, row 0 = top."""
        return np.frombuffer(self.output.read(), np.float32).reshape(self.height, self.width, 4)[::-1].copy()

    def release(self) -> None:
        for obj in (self.rays, self.depths, self.groups, self.backs, self.stats, self.output, self.fbo):
            obj.release()


def _capacity_defines(group_capacity: int, back_capacity: int) -> dict:
    return {"PEEL_GROUP_CAPACITY": int(group_capacity), "DUAL_BACK_CAPACITY": int(back_capacity)}


class DualGeometryPass:
    """A rasterization of every leaf with ``glsl/fraglist/build.vert`` and a dual-peeling fragment
    stage (``fragment``), counted by a samples-passed query."""

    def __init__(self, glctx: GLContext, fragment: str):
        self.glctx, self.fragment = glctx, fragment
        self._query = glctx.ctx.query(samples=True)

    def run(self, gpu: GpuScene, camera: Camera, buffers: DualPeelBuffers) -> int:
        """Draw all leaves; returns the fragments that survived the fragment stage."""
        defines = {"NUM_LEAVES": len(gpu.order), "ORTHOGRAPHIC": camera.projection == "orthographic",
                   **_capacity_defines(buffers.group_capacity, buffers.back_capacity)}
        program, _ = self.glctx.programs.graphics("fraglist/build.vert", self.fragment, None, defines)
        buffers.bind()
        with self._query:
            rasterize_leaves(self.glctx, program, gpu, camera, buffers.fbo, {"viewportWidth": camera.width})
        self.glctx.ctx.memory_barrier()
        return int(self._query.samples)


class DualLayerPass:
    """The walk of one pass's front group, or of the front group and back stack once they met
    (``glsl/depthpeel/dual_layer.comp``)."""

    ENTRY = "depthpeel/dual_layer.comp"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx

    def program(self, gpu: GpuScene, camera: Camera, options: RenderOptions, group_capacity: int, back_capacity: int):
        defines = {**PeelLayerPass.defines(gpu, camera, options, group_capacity),
                   **_capacity_defines(group_capacity, back_capacity)}
        return self.glctx.programs.compute(self.ENTRY, defines)

    def run(self, gpu: GpuScene, camera: Camera, options: RenderOptions, buffers: DualPeelBuffers, lights,
            first: bool, last: bool) -> None:
        program, _ = self.program(gpu, camera, options, buffers.group_capacity, buffers.back_capacity)
        buffers.bind()
        bind_scene_resources(gpu, lights, buffers.output)
        set_uniforms(program, {**segment_uniforms(camera, options, gpu.scene), "viewportSize": (camera.width, camera.height),
                               "firstLayer": bool(first), "lastLayer": bool(last)})
        tile = layout.WORK_GROUPS["TILE_SIZE"]
        program.run(group_x=-(-camera.width // tile), group_y=-(-camera.height // tile))
        self.glctx.ctx.memory_barrier()


class DualDepthPeelingRenderer(SceneRenderer):
    """Multi-volume polyhedral ray casting by dual depth peeling (Bavoil & Myers 2008; the thesis
    3.3 baseline in its stronger form).

    Parameters and result as for :class:`~glvol.render.depthpeel.DepthPeelingRenderer`;
    ``max_layers`` caps the layers peeled per pixel, front and back together
    (``ceil(max_layers / 2)`` passes). Stats are single peeling's (``layers`` counts the groups of
    coincident fragments crossed at the deepest pixel; single peeling also counts a layer whose
    segment ended the ray by early termination), plus:

    ====================  ==========================================================
    key                   meaning
    ====================  ==========================================================
    back_capacity         back fragments a pixel's back stack held in the frame returned
    largest_back          most back fragments peeled at a pixel
    back_overflow_pixels  pixel-passes of the frame returned whose back stack outgrew it (0)
    back_regrows          frames repeated with larger back stacks
    ====================  ==========================================================

    The design and its memory cost are in the module docstring.
    """

    def __init__(self, scene: Scene, options: RenderOptions = None, glctx: GLContext = None, backend: str = None):
        super().__init__(scene, options, glctx, backend)
        self.count_pass = DualGeometryPass(self.glctx, "depthpeel/dual_count.frag")
        self.peel_pass = DualGeometryPass(self.glctx, "depthpeel/dual_peel.frag")
        self.layer_pass = DualLayerPass(self.glctx)
        self._buffers = None
        self.group_capacity = INITIAL_GROUP_CAPACITY
        self.back_capacity = INITIAL_BACK_CAPACITY

    def _buffers_for(self, camera: Camera) -> DualPeelBuffers:
        shape = (camera.width, camera.height, len(self.gpu.order), self.group_capacity, self.back_capacity)
        if self._buffers is None or not self._buffers.fits(*shape):
            if self._buffers is not None:
                self._buffers.release()
            self._buffers = DualPeelBuffers(self.glctx, *shape)
        return self._buffers

    def render(self, camera: Camera) -> RenderResult:
        """Render a frame: the count pass, then peel pass + layer kernel per pass; the frame is
        repeated with larger group records or back stacks while one outgrew them."""
        self.glctx.make_current()
        log = []
        group_regrows = back_regrows = 0
        for _ in range(2 * MAX_GROUP_REGROWS + 1):
            result = self._frame(camera)
            s = result.stats
            if s["group_overflow_pixels"] == 0 and s["back_overflow_pixels"] == 0:
                s["group_regrows"], s["back_regrows"] = group_regrows, back_regrows
                result.log += log
                report_truncation(result, self.options)
                return result
            if s["group_overflow_pixels"]:
                group_regrows += 1
                self.group_capacity = grown_capacity(s["largest_group"])
                log.append(f"{s['group_overflow_pixels']} pixel passes had more than {s['group_capacity']} coincident "
                           f"fragments (largest group {s['largest_group']}); group records grown to "
                           f"{self.group_capacity}, frame repeated")
            if s["back_overflow_pixels"]:
                back_regrows += 1
                self.back_capacity = grown_capacity(s["largest_back"])
                log.append(f"{s['back_overflow_pixels']} pixel passes had more than {s['back_capacity']} back fragments "
                           f"(largest {s['largest_back']}); back stacks grown to {self.back_capacity}, frame repeated")
            if group_regrows > MAX_GROUP_REGROWS or back_regrows > MAX_GROUP_REGROWS:
                break
        raise FragmentOverflowError(f"dual depth peeling: group records or back stacks still overflowed after "
                                    f"{MAX_GROUP_REGROWS} repeats (largest group {s['largest_group']}, largest back stack "
                                    f"{s['largest_back']}); the scene has too many coincident faces or layers")

    def _frame(self, camera: Camera) -> RenderResult:
        """One frame with the current capacities (the caller repeats it when one was outgrown)."""
        options = self.options
        t0 = time.perf_counter()
        buffers = self._buffers_for(camera)
        buffers.reset()
        fragments, passes, t_count, t_peel, t_layers = peel_layers(self, camera, buffers,
                                                                   dual_passes(options.max_layers), t0)
        if passes:
            image = buffers.read_image()
            pass_stats = buffers.read_stats()
        else:  # nothing in view
            image = np.zeros((camera.height, camera.width, 4), np.float32)
            pass_stats = {"samples": 0, "group_overflow_pixels": 0, "capped_pixels": 0, "layers": 0, "fragments_crossed": 0,
                          "largest_group": 0, "back_overflow_pixels": 0, "largest_back": 0}
        total = time.perf_counter() - t0
        stats = {"fragments": fragments, **pass_stats, "group_capacity": buffers.group_capacity,
                 "back_capacity": buffers.back_capacity, "peel_passes": passes, "geometry_passes": passes + 1}
        timings = {"count": t_count * 1e3, "peel": t_peel * 1e3, "layers": t_layers * 1e3, "total": total * 1e3}
        cap = (f"layer cap reached: {pass_stats['capped_pixels']} of {camera.width * camera.height} pixels still "
               f"had fragments between their front and back layers after {passes} dual peel passes "
               f"({options.max_layers} layers, RenderOptions.max_layers); their far part is missing from the "
               "image (raise max_layers, or truncation='error' to refuse such frames)")
        return peel_result(self, camera, buffers, image, stats, timings, cap)

    def shader_source(self, camera: Camera) -> str:
        """The final GLSL of the layer kernel for this scene and camera."""
        self.glctx.make_current()
        return self.layer_pass.program(self.gpu, camera, self.options, self.group_capacity, self.back_capacity)[1].text

    def release(self):
        self.glctx.make_current()
        if self._buffers is not None:
            self._buffers.release()
            self._buffers = None
        self.gpu.release()
