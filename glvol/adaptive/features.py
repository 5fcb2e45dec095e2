"""The feature buffer: object-space feature lines rendered with GL (thesis 4.3.1, 4.5, 4.6.2).

Pass order per frame (:meth:`FeatureBuffer.render`), into an offscreen RGBA8 + depth framebuffer
of the camera's viewport:

1. Clear to red (background).
2. Coverage: every leaf boundary of the renderer's scene in white, depth test off, with the
   projection and vertex expression of the fragment-list build, so "not red" is exactly the
   set of pixels whose rays meet the scene.
3. Base meshes (the feature meshes) opaque white with depth test and a small polygon offset
   (``DEPTH_OFFSET``) that pushes them behind the lines lying on them: hidden lines are removed.
4. Feature lines as GL lines (and their endpoints as one-pixel points, since the line rule
   leaves out pixels that short segments only touch), lowest priority first, in grey ``1 - priority``
   (the kind's priority times the mesh's ``weight``; black for a primary feature of priority 1),
   depth-tested against the base meshes, no depth writes.
5. Compute passes (:class:`.passes.FeatureFalloffPass`): decode the colours to a line priority
   (-1 background, 0 featureless, else ``1 - luminance``) and spread the nearest feature's
   priority with a linear falloff ``p * max(0, 1 - d / falloff_radius)`` around it: ``p_feat``.

Feature meshes: the boundary of every material leaf whose surface or interior is visible
(mesh scenes), and for volume leaves an iso-surface (:func:`glvol.features.iso_surface`:
marching cubes from scikit-image) at a given level or at :func:`default_iso_level`, optionally
Taubin-smoothed and simplified with pymeshlab (thesis 4.6.2), its lines weighted by the opacity
of the material it encloses (:func:`surface_opacity`). Curvature, ridges and valleys are
computed once per feature mesh.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import moderngl
import numpy as np

from ..errors import GlvolError, GlvolWarning, SceneError
from ..features import FEATURE_KINDS, FeatureMesh, iso_surface
from ..features.gpu_lines import GPU_KINDS, GpuFeatureLines
from ..gl.context import GL_DEPTH_CLAMP, GLContext
from ..gl.uniforms import mat4_uniform, set_uniforms
from ..render.scene_renderer import clip_planes
from ..scene.camera import Camera
from .passes import FeatureFalloffPass

#: Feature priorities by kind (thesis 4.5: contours strong; ridges and the exterior silhouette
#: medium; valleys, suggestive contours and highlights lower, "users tend to fully disable" them).
#: 1.0 draws black (a primary feature, always traced in threshold mode); 0 disables a kind.
DEFAULT_PRIORITIES = {
    "contours": 1.0,
    "exterior_silhouette": 0.7,
    "ridges": 0.7,
    "valleys": 0.4,
    "suggestive_contours": 0.4,
    "suggestive_highlights": 0.3,
}
#: Radius of the linear priority falloff around feature pixels, pixels.
DEFAULT_FALLOFF_RADIUS = 6.0
#: Depth (voxels of the volume's smallest spacing) over which the material an iso-surface encloses
#: must turn opaque for the surface to read as an edge in the image (:func:`surface_opacity`).
EDGE_DEPTH_VOXELS = 4.0
#: glPolygonOffset(factor, units) of the base mesh: behind its own lines, in front of what it hides.
DEPTH_OFFSET = (1.0, 1.0)

GL_DEPTH_TEST, GL_CULL_FACE, GL_BLEND = 0x0B71, 0x0B44, 0x0BE2


def check_priorities(priorities) -> dict:
    """The priority table: defaults updated by ``priorities`` (kind -> value in [0, 1])."""
    table = dict(DEFAULT_PRIORITIES)
    for kind, value in dict(priorities or {}).items():
        if kind not in table:
            raise GlvolError(f"unknown feature kind {kind!r}; known: {', '.join(FEATURE_KINDS)}")
        v = float(value)
        if not 0.0 <= v <= 1.0:
            raise GlvolError(f"feature priority of {kind!r} must lie in [0, 1], got {value!r}")
        table[kind] = v
    return table


# ---- feature meshes ---------------------------------------------------------------------------


def _value_sample(volume) -> np.ndarray:
    """At most ~2 M of the volume's values (every k-th), float64: enough for histograms and means."""
    return volume.data.ravel()[:: max(1, volume.data.size // 2_000_000)].astype(np.float64)


def _relative_to_data(tf, volume, values):
    if not tf.relative:
        return values
    lo, hi = volume.value_range
    return (np.asarray(values) - lo) / max(hi - lo, 1e-30)


def default_iso_level(volume, transfer_function, bins: int = 128) -> float:
    """Iso-value for a volume's feature mesh (thesis 4.6.2, approximated).

    The thesis takes the highest histogram peak where the TF is non-zero. A surface *at* a
    peak runs through the noise of that tissue, so the level used here lies halfway between
    the lowest value where the TF becomes non-zero and that peak.
    """
    lo, hi = volume.value_range
    if not hi > lo:
        raise SceneError(f"volume {volume.name!r} is constant ({lo}); it has no iso-surface")
    sample = _value_sample(volume)
    counts, edges = np.histogram(sample, bins=bins, range=(lo, hi))
    centres = 0.5 * (edges[:-1] + edges[1:])
    alpha = transfer_function.rgba(_relative_to_data(transfer_function, volume, centres))[:, 3]
    visible = alpha > 0
    if not visible.any():
        raise SceneError(f"transfer function {transfer_function.name!r} is transparent over the range of volume "
                         f"{volume.name!r} [{lo}, {hi}]; no iso-surface can be chosen (pass iso_levels)")
    first = int(np.argmax(visible))
    peak = int(np.flatnonzero(visible)[np.argmax(counts[visible])])
    return float(0.5 * (edges[first] + centres[peak]))


def surface_opacity(volume, transfer_function, level: float, depth_voxels: float = EDGE_DEPTH_VOXELS) -> float:
    """Opacity of ``depth_voxels`` of the material an iso-surface at ``level`` encloses, in [0, 1].

    Lines of an iso-surface predict image edges only as far as the surface is opaque: behind
    the skin of a translucent soft-tissue TF the image is a soft haze that regular samples
    interpolate well, and feature rays spent on it are missing elsewhere (at 10 % of the
    rays a chest CT lost 0.027 SSIM against regular subsampling with full-weight lines, and
    won with lines at a tenth of their priority). The weight is the opacity of a slab of
    ``depth_voxels`` smallest voxel edges of the typical enclosed voxel: with ``a`` the mean TF
    alpha of the voxels above ``level`` (per ``unit_distance``, :mod:`glvol.scene.transfer`),
    ``1 - (1 - a)^(depth / unit_distance)``. (Beyond the thesis, whose 4.6.2 draws every
    iso-surface's lines at full priority.)
    """
    if not depth_voxels > 0:
        raise GlvolError(f"depth_voxels must be > 0, got {depth_voxels!r}")
    values = _value_sample(volume)
    inside = values[values > level]
    if not len(inside):
        return 0.0
    alpha = float(transfer_function.rgba(_relative_to_data(transfer_function, volume, inside))[:, 3].mean())
    voxel = float(min(volume.spacing))
    unit = transfer_function.unit_distance or voxel
    return float(1.0 - (1.0 - min(alpha, 1.0)) ** (depth_voxels * voxel / unit))


def scene_feature_meshes(scene, iso_levels=None, simplify_faces: int = 20000) -> list:
    """Feature meshes of a scene: visible material leaves' boundaries and volume iso-surfaces.

    ``iso_levels``: one level (all volume leaves), a dict leaf name -> level, or None
    (:func:`default_iso_level` per leaf). An iso-surface's lines are weighted by its
    :func:`surface_opacity` under the leaf's TF.
    """
    meshes = []
    for leaf in scene.leaves():
        if leaf.is_volume:
            level = iso_levels.get(leaf.name) if isinstance(iso_levels, dict) else iso_levels
            if level is None:
                level = default_iso_level(leaf.volume, leaf.transfer_function)
            meshes.append(iso_surface(leaf.volume, level, leaf.world_from_voxel, simplify_faces,
                                      name=f"{leaf.name} iso {level:g}",
                                      weight=surface_opacity(leaf.volume, leaf.transfer_function, level)))
        elif leaf.material.surface.visible or leaf.material.extinction > 0:
            meshes.append(FeatureMesh(leaf.boundary.vertices, leaf.boundary.faces.astype(np.int64),
                                      leaf.world_from_object, leaf.name))
    if not meshes:
        raise SceneError(f"scene {scene.name!r} has no visible surface or volume to take feature lines from")
    return meshes


# ---- the GL pass ------------------------------------------------------------------------------


@dataclass
class FeatureFrame:
    """One feature buffer; arrays in image orientation (row 0 = top).

    Attributes
    ----------
    color : (H, W, 3) uint8
        The encoded buffer (red background, white object, grey/black features).
    p_line : (H, W) float32
        Decoded line priority: -1 background, 0 featureless, else the feature's priority.
    p_feat : (H, W) float32
        ``p_line`` with the falloff around features (the ``p_feat`` of Eq. 4.2); -1 background.
    segments : dict
        Segments drawn per kind.
    timings_ms : dict
        ``lines`` (extraction: on the host, or the GPU passes' dispatch), ``draw`` (GL; with GPU lines
        it waits for their extraction), ``falloff`` (decode + falloff passes).
    overflow : dict
        GPU lines: segments per kind found past the buffer's capacity and not drawn (the capacity
        grows for the next frame); empty or zero when none.
    """

    color: np.ndarray
    p_line: np.ndarray
    p_feat: np.ndarray
    segments: dict
    timings_ms: dict
    overflow: dict = None


class FeatureBuffer:
    """Renders :class:`FeatureFrame` s of one scene (see the module docstring for the passes).

    Parameters
    ----------
    glctx : GLContext
    feature_meshes : list of FeatureMesh
    coverage : GpuScene, optional
        The renderer's GPU scene; its leaf boundaries define background (default: the feature
        meshes alone).
    priorities : dict, optional
        Kind -> priority in [0, 1], over :data:`DEFAULT_PRIORITIES`.
    falloff_radius : float, pixels
    gpu_lines : bool
        Extract the contours, suggestive contours and highlights on the GPU and draw them without a
        read-back (:class:`glvol.features.gpu_lines.GpuFeatureLines`, thesis 4.6; default) instead of
        on the host. Ridges, valleys (cached) and the exterior silhouette stay on the host.
    """

    VERTEX = "adaptive/feature_mesh.vert"
    FRAGMENT = "adaptive/feature_color.frag"

    def __init__(self, glctx: GLContext, feature_meshes: list, coverage=None, priorities=None,
                 falloff_radius: float = DEFAULT_FALLOFF_RADIUS, gpu_lines: bool = True):
        self.glctx = glctx
        self.gpu_lines = bool(gpu_lines)
        if self.gpu_lines and int(glctx.ctx.info.get("GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS") or 0) < 1:
            # GpuFeatureLines draws its segments from a storage buffer read in the vertex shader; a
            # driver without vertex-shader storage blocks gets the host's lines (the same segments, slower).
            warnings.warn(GlvolWarning("feature lines: this OpenGL driver has no vertex-shader storage blocks "
                                       "(GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS = 0); extracting them on the host"),
                          stacklevel=2)
            self.gpu_lines = False
        self._gpu = [None] * len(feature_meshes)
        self.feature_meshes = list(feature_meshes)
        self.coverage = coverage
        self.priorities = check_priorities(priorities)
        if not (np.isfinite(falloff_radius) and falloff_radius >= 0):
            raise GlvolError(f"falloff_radius must be >= 0 pixels, got {falloff_radius!r}")
        self.falloff_radius = float(falloff_radius)
        self.falloff = FeatureFalloffPass(glctx)
        self._size = None
        self._targets = None
        glctx.make_current()
        ctx = glctx.ctx
        self._mesh_buffers = [(ctx.buffer(np.asarray(m.vertices, np.float32).tobytes()),
                               ctx.buffer(np.asarray(m.faces, np.uint32).tobytes())) for m in self.feature_meshes]

    def _ensure(self, size):
        if self._size == size:
            return
        self._release_targets()
        ctx = self.glctx.ctx
        color = ctx.texture(size, 4, dtype="f1")
        depth = ctx.depth_renderbuffer(size)
        self._targets = {"color": color, "depth": depth,
                         "fbo": ctx.framebuffer(color_attachments=[color], depth_attachment=depth),
                         "p_line": ctx.texture(size, 1, dtype="f4"), "p_feat": ctx.texture(size, 1, dtype="f4")}
        self._size = size

    def _bounds(self) -> np.ndarray:
        if self.coverage is not None:
            return self.coverage.scene.bounds()
        pts = np.concatenate([m.vertices @ m.world_from_object[:3, :3].T + m.world_from_object[:3, 3]
                              for m in self.feature_meshes])
        return np.stack([pts.min(0), pts.max(0)])

    def _hidden(self, kind: str) -> bool:
        """True for the exterior silhouette when contours are drawn at a priority at least as high:
        its segments are a subset of the contour segments, drawn over it, and its visibility
        test is the most expensive step of a frame (27 of 40 ms for a 20k-face mesh here)."""
        return kind == "exterior_silhouette" and self.priorities.get("contours", 0) >= self.priorities[kind]

    def render(self, camera: Camera) -> FeatureFrame:
        glctx = self.glctx
        glctx.make_current()
        ctx = glctx.ctx
        size = (camera.width, camera.height)
        self._ensure(size)
        t0 = time.perf_counter()
        active = sorted((p, kind) for kind, p in self.priorities.items() if p > 0 and not self._hidden(kind))
        # A line below half a grey level would draw white (featureless): not extracted at all.
        drawn = lambda p, mesh: p * mesh.weight >= 0.5 / 255.0
        none = np.zeros((0, 2, 3))
        on_gpu = lambda kind: self.gpu_lines and kind in GPU_KINDS
        lines = {kind: [None if on_gpu(kind) and drawn(p, m) else m.segments(kind, camera) if drawn(p, m) else none
                        for m in self.feature_meshes] for p, kind in active}
        gpu_runs = []
        for i, mesh in enumerate(self.feature_meshes):
            kinds = [kind for _, kind in active if lines[kind][i] is None]
            if kinds:
                gpu_runs.append(i)
                self._gpu_lines(i).run(mesh.object_camera(camera), kinds)
        t1 = time.perf_counter()

        program, _ = glctx.programs.graphics(self.VERTEX, self.FRAGMENT)
        near, far = clip_planes(self._bounds(), camera)
        clip_from_world = camera.clip_from_view(near, far) @ camera.view_from_world()
        fbo = self._targets["fbo"]
        fbo.use()
        ctx.viewport = (0, 0, *size)
        fbo.color_mask = (True, True, True, True)
        fbo.depth_mask = True
        fbo.clear(1.0, 0.0, 0.0, 1.0, depth=1.0)
        ctx.disable_direct(GL_BLEND)
        ctx.disable_direct(GL_CULL_FACE)
        ctx.enable_direct(GL_DEPTH_CLAMP)
        set_uniforms(program, {"clipFromWorld": mat4_uniform(clip_from_world), "fillColor": (1.0, 1.0, 1.0, 1.0)})

        def draw(vbo, ibo, fmt, world_from_object, mode=None):
            set_uniforms(program, {"worldFromObject": mat4_uniform(world_from_object)})
            vao = ctx.vertex_array(program, [(vbo, fmt, "inPosition")], index_buffer=ibo, index_element_size=4)
            vao.render(mode) if mode is not None else vao.render()
            vao.release()

        # Coverage: where rays meet the scene (depth test off, so nothing is written to depth).
        ctx.disable_direct(GL_DEPTH_TEST)
        if self.coverage is not None:
            gpu = self.coverage
            for i, leaf in enumerate(gpu.order):
                buffers = gpu.boundary_buffers(i)
                if buffers.triangle_count:
                    draw(buffers.vbo, buffers.ibo, "3f 12x", leaf.world_from_object)
        # Base meshes: opaque white, pushed back a little behind their own lines.
        ctx.enable_direct(GL_DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.polygon_offset = DEPTH_OFFSET
        for mesh, (vbo, ibo) in zip(self.feature_meshes, self._mesh_buffers):
            draw(vbo, ibo, "3f", mesh.world_from_object)
        ctx.polygon_offset = (0.0, 0.0)
        # Lines, lowest priority (kind's priority x mesh weight) first, so the higher priority
        # wins where they overlap.
        fbo.depth_mask = False
        ctx.depth_func = "<="
        counts = {kind: 0 for _, kind in active}
        draws = sorted((p * mesh.weight, k, i) for k, (p, kind) in enumerate(active)
                       for i, mesh in enumerate(self.feature_meshes)
                       if lines[kind][i] is None or len(lines[kind][i]))
        for p, k, i in draws:
            kind, mesh, segments = active[k][1], self.feature_meshes[i], lines[active[k][1]][i]
            uniforms = {"fillColor": (1.0 - p, 1.0 - p, 1.0 - p, 1.0),
                        "worldFromObject": mat4_uniform(mesh.world_from_object)}
            if segments is None:  # GPU lines: drawn from their storage buffer, the count from its command
                segment_program, _ = glctx.programs.graphics(GpuFeatureLines.VERTEX, self.FRAGMENT)
                set_uniforms(segment_program, {"clipFromWorld": mat4_uniform(clip_from_world), **uniforms})
                self._gpu[i].draw(segment_program, kind)
                self._gpu[i].draw(segment_program, kind, points=True)
                continue
            counts[kind] += len(segments)
            set_uniforms(program, uniforms)
            vbo = ctx.buffer(np.ascontiguousarray(segments, np.float32).tobytes())
            vao = ctx.vertex_array(program, [(vbo, "3f", "inPosition")])
            vao.render(moderngl.LINES)
            vao.render(moderngl.POINTS)  # endpoints too: a rasterized line skips sub-pixel segments
            vao.release()
            vbo.release()
        fbo.depth_mask = True
        ctx.disable_direct(GL_DEPTH_TEST)
        ctx.finish()
        t2 = time.perf_counter()

        p_line, p_feat = self._targets["p_line"], self._targets["p_feat"]
        self.falloff.run(self._targets["color"], p_line, p_feat, self.falloff_radius)
        ctx.finish()
        t3 = time.perf_counter()
        w, h = size
        color = np.frombuffer(self._targets["color"].read(), np.uint8).reshape(h, w, 4)[::-1, :, :3].copy()
        read = lambda tex: np.frombuffer(tex.read(), np.float32).reshape(h, w)[::-1].copy()
        # GPU lines' counters, read after the frame's passes (the draws did not wait on them).
        overflow = {}
        for i in gpu_runs:
            line_counts = self._gpu[i].counts()
            for kind, n in line_counts.kept.items():
                if kind in counts:
                    counts[kind] += n
                    overflow[kind] = overflow.get(kind, 0) + line_counts.overflow[kind]
        return FeatureFrame(color, read(p_line), read(p_feat), counts,
                            {"lines": (t1 - t0) * 1e3, "draw": (t2 - t1) * 1e3, "falloff": (t3 - t2) * 1e3},
                            overflow)

    def _gpu_lines(self, i: int) -> GpuFeatureLines:
        """The GPU line extractor of feature mesh ``i`` (its curvature uploaded on first use)."""
        if self._gpu[i] is None:
            self._gpu[i] = GpuFeatureLines(self.glctx, self.feature_meshes[i].lines)
        return self._gpu[i]

    def _release_targets(self):
        if self._targets is not None:
            for obj in self._targets.values():
                obj.release()
            self._targets = None
            self._size = None

    def release(self):
        self.glctx.make_current()
        self._release_targets()
        self.falloff.release()
        for gpu in self._gpu:
            if gpu is not None:
                gpu.release()
        for vbo, ibo in self._mesh_buffers:
            vbo.release()
            ibo.release()
