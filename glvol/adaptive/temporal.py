"""Baselines that reuse the previous frame: frame blending and warping (thesis 4.8, ch. 4 summary).

Both spend a fixed number of rays per frame, like the adaptive schedulers they are compared
with (:mod:`.schedule`):

``method="blend"``
    Regular subsampling of the new view (a lower-resolution render with ``rays`` pixels,
    bilinearly upscaled, :func:`.sampler.render_regular`) blended with the previous output:
    ``I_t = w R_t + (1 - w) I_{t-1}`` (an exponential moving average; the first frame is ``R_0``).
``method="warp"``
    The previous output is forward-warped to the new view with its depth (every pixel's world
    point ``o + t d``, projected into the new camera, nearest point per pixel wins); ``rays`` new
    rays are traced, the next ones of the square/diamond pattern order each frame (a cursor that
    wraps, so a still view is refreshed everywhere in turn); new rays overwrite warped pixels,
    and holes (disocclusions, cracks) are filled by diamond-square reconstruction. Depth is the
    first fragment of each pixel's fragment list (:func:`first_hit_depth`): exact for opaque
    surfaces, the bounding surface for volumes and translucent leaves.
"""
from __future__ import annotations

import time

import numpy as np

from ..errors import GlvolError
from ..gl import layout
from ..render.fraglist import FragmentLists, pixels_from_image_coordinates
from ..scene.camera import Camera
from .passes import ReconstructPass, reconstruction_state
from .pattern import COARSE_SPACING, pattern_levels
from .sampler import render_regular

METHODS = ("blend", "warp")


def first_hit_depth(lists: FragmentLists) -> np.ndarray:
    """(H, W) float32: ray parameter (mm along the unit ray) of each pixel's nearest fragment; inf where none.

    The parameter is ``cameraRayParameter`` of the build pass: the distance from the eye
    (perspective) or from the eye plane (orthographic).
    """
    heads, raw = lists.read()
    t = raw[:, 0].view(np.float32) if len(raw) else np.zeros(0, np.float32)
    nxt = raw[:, 3] if len(raw) else np.zeros(0, np.uint32)
    nil = layout.CONSTANTS["FRAGMENT_NIL"]
    cur = heads.reshape(-1).astype(np.int64)
    depth = np.full(cur.shape, np.inf, np.float32)
    alive = cur != nil
    while alive.any():
        idx = cur[alive]
        depth[alive] = np.minimum(depth[alive], t[idx])
        cur[alive] = nxt[idx]
        alive = cur != nil
    return depth.reshape(heads.shape)


def project(points_world: np.ndarray, camera: Camera):
    """Pixel coordinates (row, col as floats, row 0 = top) and ray parameter of world points in ``camera``.

    Points behind a perspective eye get ``t = -inf``.
    """
    p = np.asarray(points_world, np.float64)
    view = camera.view_from_world()
    p_view = p @ view[:3, :3].T + view[:3, 3]
    if camera.projection == "perspective":
        depth = -p_view[:, 2]
        tan = np.tan(np.radians(camera.fov_y) / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_ndc = p_view[:, 0] / (depth * tan * camera.aspect)
            y_ndc = p_view[:, 1] / (depth * tan)
        t = np.where(depth > 0, np.linalg.norm(p - camera.eye, axis=1), -np.inf)
    else:
        h = camera.ortho_height / 2
        x_ndc, y_ndc = p_view[:, 0] / (h * camera.aspect), p_view[:, 1] / h
        t = -p_view[:, 2]
    col = (x_ndc + 1) / 2 * camera.width - 0.5
    row = (1 - y_ndc) / 2 * camera.height - 0.5
    return row, col, t


def warp_frame(image: np.ndarray, depth: np.ndarray, source: Camera, target: Camera):
    """Forward-warp ``image`` (H, W, C) with its ``depth`` (H, W) from ``source`` to ``target``.

    Returns ``(warped (H', W', C) float32, covered (H', W') bool)`` for the target viewport;
    uncovered pixels are 0. Each source pixel lands on the nearest target pixel; where several
    land, the nearest to the target eye wins (a z-buffer).
    """
    image = np.asarray(image, np.float32)
    depth = np.asarray(depth, np.float32)
    if image.shape[:2] != depth.shape or depth.shape != (source.height, source.width):
        raise GlvolError(f"warp needs an image and depth of the source viewport {source.height}x{source.width}; "
                         f"got {image.shape} and {depth.shape}")
    origins, directions = source.rays()
    finite = np.isfinite(depth)
    p_world = origins[finite] + depth[finite, None] * directions[finite]
    row, col, t = project(p_world, target)
    r, c = np.rint(row).astype(np.int64), np.rint(col).astype(np.int64)
    inside = (t > 0) & (r >= 0) & (r < target.height) & (c >= 0) & (c < target.width)
    values = image[finite][inside]
    pixel = r[inside] * target.width + c[inside]
    order = np.lexsort((t[inside], pixel))          # by pixel, nearest first
    pixel, values = pixel[order], values[order]
    first = np.ones(len(pixel), bool)
    first[1:] = pixel[1:] != pixel[:-1]
    warped = np.zeros((target.height * target.width,) + image.shape[2:], np.float32)
    covered = np.zeros(target.height * target.width, bool)
    warped[pixel[first]] = values[first]
    covered[pixel[first]] = True
    return warped.reshape((target.height, target.width) + image.shape[2:]), covered.reshape(target.height, target.width)


def blend_frames(previous: np.ndarray, current: np.ndarray, weight: float) -> np.ndarray:
    """``weight current + (1 - weight) previous`` (float32)."""
    if not 0 < weight <= 1:
        raise GlvolError(f"blend weight must lie in (0, 1], got {weight!r}")
    return (weight * np.asarray(current, np.float32) + (1 - weight) * np.asarray(previous, np.float32)).astype(np.float32)


class TemporalBaseline:
    """Frame blending or warping at ``rays`` rays per frame (see the module docstring).

    Parameters
    ----------
    renderer : FragmentListRenderer
    rays : int
        Rays per frame.
    method : "blend" | "warp"
    blend_weight : float in (0, 1]
        Weight of the new frame (blend).
    coarse_spacing : int
        Pattern of the warp's new rays and of its reconstruction.

    ``frame(camera) -> (image (H, W, 4) float32, stats)``; stats: ``rays``, ``frame_ms``,
    ``covered`` (warp: share of pixels filled by the warp).
    """

    def __init__(self, renderer, rays: int, method: str = "blend", blend_weight: float = 0.5,
                 coarse_spacing: int = COARSE_SPACING):
        if method not in METHODS:
            raise GlvolError(f"temporal baseline method must be one of {METHODS}, got {method!r}")
        if int(rays) < 1:
            raise GlvolError(f"temporal baseline needs at least one ray per frame, got {rays!r}")
        if not 0 < blend_weight <= 1:
            raise GlvolError(f"blend weight must lie in (0, 1], got {blend_weight!r}")
        self.renderer = renderer
        self.rays = int(rays)
        self.method = method
        self.blend_weight = float(blend_weight)
        self.coarse_spacing = coarse_spacing
        self._previous = None          # (camera, image, depth)
        self._order = None
        self._cursor = 0
        self._reconstruct = ReconstructPass(renderer.glctx, coarse_spacing) if method == "warp" else None

    def _pattern_order(self, height, width):
        if self._order is None or self._order[0] != (height, width):
            levels = pattern_levels(height, width, self.coarse_spacing)
            # Level by level, raster order inside a level (stable sort).
            self._order = ((height, width), np.argsort(levels.ravel(), kind="stable"))
            self._cursor = 0
        return self._order[1]

    def frame(self, camera: Camera):
        t0 = time.perf_counter()
        if self.method == "blend":
            current, regular_stats, _ = render_regular(self.renderer, camera, self.rays)
            previous = self._previous[1] if self._previous is not None and \
                self._previous[1].shape == current.shape else None
            image = current if previous is None else blend_frames(previous, current, self.blend_weight)
            self._previous = (camera, image, None)
            return image, {"rays": regular_stats["rays"], "frame_ms": (time.perf_counter() - t0) * 1e3}
        h, w = camera.height, camera.width
        renderer = self.renderer
        lists = renderer.build_fragments(camera)
        depth = first_hit_depth(lists)
        order = self._pattern_order(h, w)
        background = ~np.isfinite(depth)
        # The next ``rays`` pixels of the pattern order that meet something (the others are 0 anyway).
        rolled = np.roll(order, -self._cursor)
        hits = np.flatnonzero(~background.ravel()[rolled])[:self.rays]
        picks = rolled[hits]
        self._cursor = (self._cursor + (int(hits[-1]) + 1 if len(hits) else 0)) % (h * w)
        rows, cols = picks // w, picks % w
        traced = renderer.raycast_pass.run(renderer.gpu, lists, camera, renderer.options,
                                           pixels_from_image_coordinates(rows, cols, h)).image
        if self._previous is not None and self._previous[1].shape[:2] == (h, w):
            prev_camera, prev_image, prev_depth = self._previous
            colors, covered = warp_frame(prev_image, prev_depth, prev_camera, camera)
        else:
            colors, covered = np.zeros((h, w, 4), np.float32), np.zeros((h, w), bool)
        colors[rows, cols] = traced[rows, cols]
        known = covered.copy()
        known[rows, cols] = True
        known &= ~background
        image = self._reconstruct.run(colors, reconstruction_state(known, ~background))
        self._previous = (camera, image, depth)
        return image, {"rays": len(rows), "covered": float(covered.mean()), "frame_ms": (time.perf_counter() - t0) * 1e3}

    def release(self):
        if self._reconstruct is not None:
            self._reconstruct.release()
