"""Feature-guided adaptive rendering: feature buffer -> ray priorities -> pixel list -> reconstruction.

:func:`render_adaptive` is the entry point (thesis 4.2, Fig. 4.2: a two-pass ray setup);
:func:`render_regular` is the baseline the thesis compares against (regular subsampling at a
lower resolution with bilinear upscaling, the same number of rays); :func:`image_errors` the
quality measures of thesis 4.5 (AAPD, SSIM) plus RMSE.
"""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import GlvolError
from ..render.fraglist import FragmentListRenderer, pixels_from_image_coordinates
from ..scene.camera import Camera
from .features import DEFAULT_FALLOFF_RADIUS, FeatureBuffer, scene_feature_meshes
from .passes import ReconstructPass, reconstruction_state, upscale_bilinear
from .pattern import (COARSE_SPACING, PRIORITY_BUCKETS, PRIMARY_PRIORITY, RayPriority, finest_level,
                      pattern_levels, pattern_priority, select_sorted, select_threshold)


@dataclass
class AdaptiveResult:
    """An adaptively sampled frame.

    Attributes
    ----------
    image : (H, W, 4) float32
        Reconstructed premultiplied RGBA (row 0 = top), like ``RenderResult.image``.
    mask : (H, W) bool
        Pixels whose ray was traced.
    stats : dict
        ``rays``, ``ray_fraction`` (of H W), ``object_pixels``, ``feature_pixels``,
        ``primary_pixels``, ``rays_per_level``, ``segments`` per feature kind, ``mode``.
    timings_ms : dict
        ``features`` (lines + draw + falloff), ``priority``, ``fragments``, ``raycast``,
        ``reconstruct``, ``total``.
    p_feat, p_ray : (H, W) float32
        Feature priority (-1 background) and ray priority (Eq. 4.2).
    """

    image: np.ndarray
    mask: np.ndarray
    stats: dict = field(default_factory=dict)
    timings_ms: dict = field(default_factory=dict)
    p_feat: np.ndarray = None
    p_ray: np.ndarray = None


class AdaptiveSampler:
    """Feature-guided adaptive sampling for one :class:`FragmentListRenderer` (thesis 4.2-4.4).

    Parameters
    ----------
    renderer : FragmentListRenderer
    priorities : dict, optional
        Feature kind -> priority in [0, 1] over ``features.DEFAULT_PRIORITIES``.
    ray_priority : RayPriority, optional
        ``alpha_ij`` of Eq. 4.2 (default ``alpha_20 = alpha_02 = 0``, others 0.5).
    falloff_radius : float, pixels (default 6)
    coarse_spacing : int, pixels (default 8)
    iso_levels : float or dict, optional
        Iso-values of the volume leaves' feature meshes (default: ``default_iso_level``).
    simplify_faces : int, optional
        Target face count of simplified iso-surfaces (default 20000; None keeps marching cubes').
    sample_background : bool
        Also trace pixels the feature buffer marks as background (default False: their rays
        meet nothing, so they are 0 without tracing).
    buckets : int
        Priority buckets of the sorted mode.
    coarse_first : bool
        Sorted mode: trace the coarsest pattern level before the priority order (default True,
        :func:`.pattern.coarse_first`).
    feature_meshes : list of FeatureMesh, optional
        Replace the meshes taken from the scene.
    gpu_lines : bool
        View-dependent feature lines on the GPU (default True; :class:`.features.FeatureBuffer`).
    """

    def __init__(self, renderer: FragmentListRenderer, priorities=None, ray_priority: RayPriority = None,
                 falloff_radius: float = DEFAULT_FALLOFF_RADIUS, coarse_spacing: int = COARSE_SPACING,
                 iso_levels=None, simplify_faces: int = 20000, sample_background: bool = False,
                 buckets: int = PRIORITY_BUCKETS, coarse_first: bool = True, feature_meshes=None, seed: int = 0,
                 gpu_lines: bool = True):
        self.renderer = renderer
        self.glctx = renderer.glctx
        self.ray_priority = ray_priority or RayPriority()
        self.coarse_spacing = coarse_spacing
        finest_level(coarse_spacing)  # validates
        if feature_meshes is None:
            feature_meshes = scene_feature_meshes(renderer.scene, iso_levels, simplify_faces)
        self.feature_buffer = FeatureBuffer(self.glctx, feature_meshes, renderer.gpu, priorities, falloff_radius,
                                            gpu_lines)
        self.reconstruct_pass = ReconstructPass(self.glctx, coarse_spacing)
        self.sample_background = bool(sample_background)
        self.buckets = int(buckets)
        self.coarse_first = bool(coarse_first)
        self.seed = int(seed)
        self._pattern = {}

    def pattern(self, height: int, width: int):
        """(levels, p_patt) for a viewport, cached."""
        key = (height, width)
        if key not in self._pattern:
            levels = pattern_levels(height, width, self.coarse_spacing)
            self._pattern = {key: (levels, pattern_priority(levels, self.coarse_spacing))}
        return self._pattern[key]

    def eligible(self, p_feat: np.ndarray) -> np.ndarray:
        """(H, W) bool: pixels that may be traced, the object pixels of ``p_feat`` (-1 background),
        or every pixel with ``sample_background``."""
        return np.ones(p_feat.shape, bool) if self.sample_background else p_feat >= 0

    def render(self, camera: Camera, budget_rays: int = None, threshold: float = None) -> AdaptiveResult:
        """Render ``camera`` with ``budget_rays`` rays (sorted mode) or above ``threshold`` (threshold mode)."""
        if (budget_rays is None) == (threshold is None):
            raise GlvolError(f"give exactly one of budget_rays (sorted mode) and threshold (threshold mode); "
                             f"got budget_rays={budget_rays!r}, threshold={threshold!r}")
        t0 = time.perf_counter()
        frame = self.feature_buffer.render(camera)
        t1 = time.perf_counter()
        levels, p_patt = self.pattern(camera.height, camera.width)
        p_feat = frame.p_feat
        background = p_feat < 0
        eligible = self.eligible(p_feat)
        feature = np.clip(p_feat, 0.0, 1.0)
        if threshold is not None:
            p_ray = self.ray_priority.with_threshold(threshold)(feature, p_patt)
            mask = select_threshold(p_ray, feature, eligible)
            mode = f"threshold {threshold:g}"
        else:
            p_ray = self.ray_priority(feature, p_patt)
            mask = select_sorted(p_ray, eligible, budget_rays, self.buckets, self.seed,
                                 levels if self.coarse_first else None)
            mode = f"sorted {int(budget_rays)}"
        rows, cols = np.nonzero(mask)
        t2 = time.perf_counter()
        result = self.renderer.render(camera, pixels=pixels_from_image_coordinates(rows, cols, camera.height))
        t3 = time.perf_counter()
        image = self.reconstruct_pass.run(result.image, reconstruction_state(mask, eligible))
        t4 = time.perf_counter()
        rays = int(mask.sum())
        stats = {
            "mode": mode, "rays": rays, "ray_fraction": rays / mask.size,
            "object_pixels": int((~background).sum()), "feature_pixels": int((frame.p_line > 0).sum()),
            "primary_pixels": int((frame.p_line >= PRIMARY_PRIORITY).sum()),
            "rays_per_level": np.bincount(levels[mask], minlength=finest_level(self.coarse_spacing) + 1).tolist(),
            "segments": frame.segments, "line_overflow": frame.overflow or {}, "samples": result.stats.get("samples"),
        }
        timings = {"features": (t1 - t0) * 1e3, **{f"features_{k}": v for k, v in frame.timings_ms.items()},
                   "priority": (t2 - t1) * 1e3, "fragments": result.timings_ms["fragments"],
                   "raycast": result.timings_ms["raycast"], "reconstruct": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3}
        return AdaptiveResult(image, mask, stats, timings, p_feat, p_ray)

    def release(self):
        self.feature_buffer.release()
        self.reconstruct_pass.release()


_samplers = weakref.WeakKeyDictionary()


def render_adaptive(renderer: FragmentListRenderer, camera: Camera, budget_rays: int = None, threshold: float = None,
                    **sampler_options) -> AdaptiveResult:
    """Feature-guided adaptive render of one frame (thesis Ch. 4); the full image, the ray mask, stats.

    Exactly one of ``budget_rays`` (sorted mode: the highest-priority rays, thesis 4.4) and
    ``threshold`` (threshold mode: ``-alpha_00``, rays with ``p_ray > 0`` and every primary feature
    pixel, thesis 4.3.2). ``sampler_options`` are :class:`AdaptiveSampler` parameters; the sampler
    (feature meshes, curvature, GPU buffers) is kept per renderer and options and reused by later
    calls with the same options.
    """
    key = repr(sorted(sampler_options.items()))
    per_renderer = _samplers.setdefault(renderer, {})
    if key not in per_renderer:
        # A proxy, so the cached sampler does not keep its renderer (the dictionary's key) alive.
        per_renderer[key] = AdaptiveSampler(weakref.proxy(renderer), **sampler_options)
    return per_renderer[key].render(camera, budget_rays=budget_rays, threshold=threshold)


def regular_viewport(width: int, height: int, rays: int) -> tuple:
    """Viewport (w, h) with ``w h`` close to ``rays`` and the aspect of ``width x height``."""
    if rays < 1:
        raise GlvolError(f"regular subsampling needs at least one ray, got {rays}")
    scale = min(1.0, np.sqrt(rays / (width * height)))
    return max(1, int(round(width * scale))), max(1, int(round(height * scale)))


def render_regular(renderer: FragmentListRenderer, camera: Camera, rays: int):
    """Baseline: render at a lower resolution with about ``rays`` pixels, upscale bilinearly (thesis 4.7).

    Returns ``(image (H, W, 4) float32, stats, timings_ms)``.
    """
    w, h = regular_viewport(camera.width, camera.height, int(rays))
    t0 = time.perf_counter()
    low = renderer.render(camera.with_viewport(w, h))
    t1 = time.perf_counter()
    image = upscale_bilinear(low.image, camera.height, camera.width) if (w, h) != (camera.width, camera.height) \
        else low.image
    t2 = time.perf_counter()
    stats = {"rays": w * h, "ray_fraction": w * h / (camera.width * camera.height), "viewport": f"{w}x{h}"}
    timings = {"fragments": low.timings_ms["fragments"], "raycast": low.timings_ms["raycast"],
               "reconstruct": (t2 - t1) * 1e3, "total": (t2 - t0) * 1e3}
    return image, stats, timings


def image_errors(image: np.ndarray, reference: np.ndarray) -> dict:
    """Error of ``image`` against ``reference`` ((H, W, 4) premultiplied RGBA, thesis 4.5).

    ``aapd``: average absolute pixel difference over the RGBA channels (values clipped to
    [0, 1]); ``rmse``; ``ssim``: mean structural similarity of the RGB channels
    (scikit-image, data range 1); ``flip``: mean FLIP error of the RGB channels as an LDR
    display image (NVIDIA's ``flip-evaluator``, 67 pixels per degree; None when it is not
    installed: ``pip install 'glvol[bench]'``).
    """
    from skimage.metrics import structural_similarity

    a = np.clip(np.asarray(image, np.float64), 0, 1)
    b = np.clip(np.asarray(reference, np.float64), 0, 1)
    if a.shape != b.shape:
        raise GlvolError(f"image {a.shape} and reference {b.shape} differ in shape")
    ssim = structural_similarity(a[..., :3], b[..., :3], channel_axis=-1, data_range=1.0) \
        if min(a.shape[:2]) >= 7 else float("nan")
    return {"aapd": float(np.abs(a - b).mean()), "rmse": float(np.sqrt(((a - b) ** 2).mean())), "ssim": float(ssim),
            "flip": flip_error(a[..., :3], b[..., :3])}


def flip_error(image: np.ndarray, reference: np.ndarray):
    """Mean FLIP error of two (H, W, 3) LDR images in [0, 1], or None without flip-evaluator."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    _, mean, _ = flip_evaluator.evaluate(np.ascontiguousarray(reference, np.float32), np.ascontiguousarray(image, np.float32),
                                         "LDR", applyMagma=False)
    return float(mean)
