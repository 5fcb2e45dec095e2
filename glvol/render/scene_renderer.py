"""What every scene renderer shares (the fragment-list renderer, thesis 3.2, and the depth-peeling
baseline, 3.3): the :class:`SceneRenderer` base and its :class:`RenderResult`, the rasterization of
every leaf's boundary with ``glsl/fraglist/build.vert``, and the camera and segment uniforms and
resource bindings of the segment-casting kernels.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import TruncatedImageError, TruncatedImageWarning
from ..gl import layout
from ..gl.context import GL_DEPTH_CLAMP, GLContext, shared_context
from ..gl.uniforms import mat4_uniform, set_uniforms
from ..scene.camera import Camera
from ..scene.scene import Scene
from .gpu_scene import GpuScene
from .options import RenderOptions
from .records import lighting_uniforms, separable_uniforms


def camera_uniforms(camera: Camera) -> dict:
    world_from_view = np.linalg.inv(camera.view_from_world())[:3, :3]
    return {
        "cameraEye": tuple(camera.eye),
        "cameraWorldFromView": tuple(world_from_view.T.reshape(-1)),  # column-major
        "cameraViewport": (float(camera.width), float(camera.height)),
        "cameraTanHalfFov": float(np.tan(np.radians(camera.fov_y) / 2)),
        "cameraOrthoHalfHeight": float(camera.ortho_height / 2),
    }


def bind_scene_resources(gpu: GpuScene, lights, output) -> None:
    """Bind what every segment-casting kernel reads: leaf and CSG records, lights, the volume
    atlas (and the gradient atlas when precomputed), the TF table, and ``output`` as the RGBA image it writes."""
    b = layout.BINDINGS
    gpu.leaf_buffer.bind_to_storage_buffer(b["BINDING_LEAVES"])
    gpu.csg_buffer.bind_to_storage_buffer(b["BINDING_CSG"])
    lights.bind_to_uniform_block(b["BINDING_LIGHTS"])
    gpu.atlas.texture.use(layout.UNITS["UNIT_VOLUME_ATLAS"])
    gpu.tf_table.texture.use(layout.UNITS["UNIT_TRANSFER_TABLE"])
    if gpu.gradient_atlas is not None:
        gpu.gradient_atlas.texture.use(layout.UNITS["UNIT_GRADIENT_ATLAS"])
    if gpu.bvh is not None:  # secondary rays (glsl/lib/ray_hits.glsl); the renderer clears its counters per frame
        gpu.bvh.bind()
    output.bind_to_image(layout.UNITS["IMAGE_UNIT_OUTPUT"], read=False, write=True)


def segment_uniforms(camera: Camera, options: RenderOptions, scene=None) -> dict:
    """Uniforms of the camera and of the segment integration (glsl/lib/segment.glsl, lighting;
    with ``scene``, its separable AND groups')."""
    return {
        **(separable_uniforms(scene) if scene is not None else {}),
        **camera_uniforms(camera),
        "stepFactor": float(options.step_factor),
        "earlyTermination": float(options.early_termination),
        "maxSegmentSamples": int(options.max_segment_samples),
        **lighting_uniforms(options),
    }


def clip_planes(scene_bounds: np.ndarray, camera: Camera):
    """Near/far for the rasterizer's projection; with depth clamping they only bound depth range."""
    corners = np.array([[x, y, z] for x in scene_bounds[:, 0] for y in scene_bounds[:, 1] for z in scene_bounds[:, 2]])
    far = float(np.max(np.linalg.norm(corners - camera.eye, axis=1))) * 2.0 + 1.0
    return far * 1e-5, far


def rasterize_leaves(glctx: GLContext, program, gpu: GpuScene, camera: Camera, fbo, uniforms: dict) -> None:
    """Rasterize every leaf's world-space boundary once with ``program`` (thesis 3.2.1).

    ``program`` is ``glsl/fraglist/build.vert`` with a fragment stage whose work is its side
    effects (the fragment-list build, the depth-peeling passes). Depth test, culling,
    multisampling and colour writes are off; depth clamping is on, so nothing in front of the
    camera is lost to a near plane. Per leaf the uniforms worldFromObject,
    normalWorldFromObject, leafIndex and flipWinding are set; ``uniforms`` are set once.
    """
    ctx = glctx.ctx
    near, far = clip_planes(gpu.scene.bounds(), camera)
    clip_from_world = camera.clip_from_view(near, far) @ camera.view_from_world()
    fbo.use()
    fbo.color_mask = (False, False, False, False)
    ctx.viewport = (0, 0, camera.width, camera.height)
    ctx.disable_direct(0x0B71)  # GL_DEPTH_TEST
    ctx.disable_direct(0x0B44)  # GL_CULL_FACE
    ctx.disable_direct(0x809D)  # GL_MULTISAMPLE
    # Blending on (with colour writes masked): a driver may treat a triangle that covers
    # a whole tile with an opaque, blend-free state as hiding everything drawn there
    # before and drop those earlier triangles, although this fragment shader has side
    # effects. Seen on Mesa 22.3 llvmpipe: the first frame lost whole 64x64 tiles.
    ctx.enable_direct(0x0BE2)  # GL_BLEND
    ctx.enable_direct(GL_DEPTH_CLAMP)
    set_uniforms(program, {**camera_uniforms(camera), "clipFromWorld": mat4_uniform(clip_from_world), **uniforms})
    # A fragment stage that ignores the normal lets the linker drop inNormal: skip its bytes.
    attributes = ("3f 3f", "inPosition", "inNormal") if program.get("inNormal", None) is not None else ("3f 12x", "inPosition")
    for i, leaf in enumerate(gpu.order):
        buffers = gpu.boundary_buffers(i)
        if buffers.triangle_count == 0:
            continue  # e.g. a volume whose TF is transparent everywhere, with empty-space skipping
        set_uniforms(program, {
            "worldFromObject": mat4_uniform(leaf.world_from_object),
            "normalWorldFromObject": mat4_uniform(np.linalg.inv(leaf.world_from_object).T),
            "leafIndex": i,
            "flipWinding": bool(np.linalg.det(leaf.world_from_object[:3, :3]) < 0),
        })
        vao = ctx.vertex_array(program, [(buffers.vbo, *attributes)], index_buffer=buffers.ibo, index_element_size=4)
        vao.render()
        vao.release()


@dataclass
class RenderResult:
    """An image and what it cost.

    ``truncated_pixels`` counts the pixels whose image misses part of its ray: fragments beyond
    the K closest dropped (fragment lists), fragments behind layer ``max_layers`` left unpeeled
    (depth peeling). Such a pixel is off by at most its transmittance left, ``1 - alpha``. Pixels
    whose secondary (shadow) rays lost hits beyond MAX_RAY_HITS are added (an upper bound: a pixel
    cut both ways, or in several depth-peeling layers, counts more than once).
    ``truncation`` says what was cut and how to avoid it (the text of the
    :class:`~glvol.errors.TruncatedImageWarning`); None when nothing was.
    """

    image: np.ndarray  # (H, W, 4) float32 premultiplied RGBA, row 0 = top
    stats: dict = field(default_factory=dict)
    timings_ms: dict = field(default_factory=dict)
    log: list = field(default_factory=list)
    truncated_pixels: int = 0
    truncation: str = None


def report_truncation(result: RenderResult, options: RenderOptions) -> None:
    """Make a truncated frame loud: a :class:`~glvol.errors.TruncatedImageWarning` (the CLI prints it
    as one ``glvol: warning:`` line), or :class:`~glvol.errors.TruncatedImageError` when
    ``options.truncation`` is "error". A medical image must not lose part of a ray without a word."""
    if not result.truncated_pixels:
        return
    if options.truncation == "error":
        raise TruncatedImageError(f"{result.truncation} [truncation='error']")
    # stacklevel 3: the caller of the renderer's render().
    warnings.warn(result.truncation, TruncatedImageWarning, stacklevel=3)


def secondary_ray_truncation(gpu: GpuScene, traced: int) -> tuple:
    """(pixels, message or None) of the frame's secondary rays (glsl/lib/ray_hits.glsl) that lost
    hits: beyond MAX_RAY_HITS (their farthest hits), or beyond the traversal stack."""
    if gpu.bvh is None:
        return 0, None
    s = gpu.bvh.read_stats()
    cut = s["hit_overflow_invocations"] + s["stack_overflow_invocations"]
    if not cut:
        return 0, None
    return cut, (f"{s['hit_overflow_invocations']} of {traced} pixels cast a shadow ray with more than "
                 f"{layout.CONSTANTS['MAX_RAY_HITS']} boundary hits (the most {s['max_hits']}) and "
                 f"{s['stack_overflow_invocations']} one beyond the BVH stack; their farthest hits were dropped, "
                 "so those shadow rays miss the leaves behind them (shadow_geometry='boxes' has no such limit)")


class SceneRenderer:
    """What every renderer of a scene holds: its GL context, options and the scene's GPU
    resources (built once on construction, reused by every frame)."""

    def __init__(self, scene: Scene, options: RenderOptions = None, glctx: GLContext = None, backend: str = None):
        self.glctx = glctx or shared_context(backend)
        self.options = options or RenderOptions()
        self.scene = scene
        self.glctx.make_current()
        self.gpu = GpuScene.build(self.glctx, scene, self.options, self.frame_memory())

    def frame_memory(self) -> dict:
        """Storage buffers (name -> bytes) a frame allocates besides the per-viewport ones, counted in
        the scene's memory estimate (:meth:`GpuScene.estimate_memory`); none here."""
        return {}
