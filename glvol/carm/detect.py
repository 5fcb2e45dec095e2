"""Steel beads in an X-ray: background removal, TV-L1 denoising, blobs of the bead's size, sub-pixel centres.

Thesis 7.1: "To segment the spheres, we make use of the fact that they appear in the image at
almost constant size, so they can easily be detected and separated from the background by
variational filtering techniques as proposed by Pock et al. … a ROF-Chambolle model with a L1
norm". The steps, on the attenuation-bright (log) image f, for an expected bead radius r pixels:

1. **Background** b = grey opening of f by a disc of radius ρ = ⌈1.6 r + 1⌉: the opening removes
   every bright structure into which the disc does not fit — the beads, the needle, noise — and
   keeps bone edges, the plate's edge, the probe and the field's rim. The top-hat t = f − b holds
   the beads on a flat zero background.
2. **TV-L1 denoising** (OpenCV's primal–dual ``cv2.denoise_TVL1``, Chambolle–Pock): u = argmin
   ∫|∇u| + λ ∫|u − t|. TV-L1 is a *scale* filter whatever the contrast (Chan & Esedoḡlu 2005):
   a disc of radius R survives intact when R > 2/λ and vanishes when R < 2/λ. With
   λ = 2 / (κ r), κ = ``scale_fraction`` = 0.55, beads (radius r) survive as flat discs of their full
   contrast and every noise speckle narrower than 0.55 r is removed — the parameter follows from
   the bead's projected size, not from the noise level. OpenCV's implementation takes 8-bit
   images: t is scaled so that its 99.9th percentile (about a bead's contrast) maps to 200 and the
   quantization step stays well below the noise. The scale threshold holds at convergence
   (≈ 100 iterations: the tests' disc experiment); ``denoise_iterations`` = 10 stops early — noise
   speckles of a pixel are halved, beads keep their contrast — because detection is as good at 10
   as at 30 or 100 iterations on the simulated images and 3–10× cheaper (docs/carm.md, "Accuracy
   against time"); 0 skips the denoiser and thresholds a Gaussian of σ = r/2 instead.
3. **Blobs.** u above ``threshold_sigmas`` noise σ (the noise of f from neighbour differences, MAD)
   split into 8-connected components; a bead is a component of area (0.3 … 2.6) π r² that fills at
   least 45 % of its bounding circle (the needle's line and merged beads do not) inside the valid
   part of the field.
4. **Sub-pixel centres**: the centroid of max(t − 3σ, 0) over a disc of 1.5 r, re-centred three
   times. The bead's line-integral profile 2 Δμ √(R² − ρ²) is symmetric about its centre, so
   cutting it at a constant level keeps the centre, while the noise around the bead — which
   grows towards a probe's edge and biases a plain centroid — weighs nothing. TV-L1's plateau,
   whose rim follows the noise, is used only to find the blob.

The valid part of the field: pixels that got photons — not the constant value a log image has
where the detector counted nothing (outside the image intensifier's circle, behind the probe's
metal) — shrunk by ρ, so no bead cut by an edge is measured.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import ValidationError

__all__ = ["BeadDetections", "detect_beads", "signal_mask", "bead_mask", "expected_bead_radius_px",
           "TVL1_SCALE_FRACTION"]

#: κ in λ = 2 / (κ r): TV-L1 keeps discs wider than κ r (module docstring).
TVL1_SCALE_FRACTION = 0.55
#: The 8-bit value the 99.9th percentile of the top-hat maps to before TV-L1.
TVL1_QUANTIZATION_LEVEL = 200.0
#: Area of a bead blob, relative to π r².
AREA_RANGE = (0.3, 2.6)
#: Least share of its bounding circle a bead blob fills.
MIN_FILL = 0.45
#: Robust statistics (medians of the noise, the background) use every this-th pixel: ±1 % on 512² images, 4× faster.
ROBUST_STRIDE = 4
#: Radius of the centroid window, in bead radii.
CENTROID_WINDOW = 1.5
#: The centroid weights are the top-hat less this many noise σ (clipped at 0): the noise around a bead weighs
#: nothing, the bead's symmetric profile keeps its centre (median error 0.10 -> 0.065 px on the test views).
CENTROID_FLOOR_SIGMAS = 3.0


@dataclass(frozen=True, eq=False)
class BeadDetections:
    """Bead centres found in an image.

    Attributes
    ----------
    points_px : (n, 2) float64
        Centres in the image's detector coordinates (CArm convention: pixel (i, j) centred at
        (i + ½, j + ½)); distorted when the image is.
    radius_px : (n,) float64
        Radius of each blob (from its area).
    contrast : (n,) float64
        Peak of the top-hat at each bead, image units.
    noise_sigma : float
        Noise σ of the image, image units.
    valid : (rows, columns) bool
        Where beads were looked for (the field, shrunk by the opening's radius).
    clutter : (rows, columns) bool
        Bright structures that are not beads (a needle, merged beads), grown by a bead radius:
        a bead may hide there.
    times_s : dict
        Seconds per step: ``background``, ``denoise``, ``blobs``, ``centroids``.
    """

    points_px: np.ndarray
    radius_px: np.ndarray
    contrast: np.ndarray
    noise_sigma: float
    valid: np.ndarray
    clutter: np.ndarray
    times_s: dict

    @property
    def count(self) -> int:
        return int(len(self.points_px))


def expected_bead_radius_px(carm, target, source_to_target_mm: float = 640.0) -> float:
    """r = R · SDD / (d · du): a bead's projected radius when the plate is ``source_to_target_mm`` from the source.

    At 640 mm (a plate 20 mm below a patient whose prostate is at the isocentre of an SID 750 mm
    C-arm) a 1 mm ball on 0.45 mm pixels is 3.5 px; ±100 mm change it by ±16 %, which the blob
    test's area range covers.
    """
    d = validation.number(source_to_target_mm, "expected_bead_radius_px source_to_target_mm", lo=0.0, lo_open=True,
                          unit="mm")
    return float(target.bead_radius_mm * carm.source_to_detector_mm / (d * carm.pixel_spacing_mm[0]))


def signal_mask(image) -> np.ndarray:
    """Pixels that got photons: (rows, columns) bool.

    A log-converted image holds one constant value, its maximum, where the detector counted
    nothing (clamped before the logarithm); when more than 0.2 % of the pixels hold it, those are
    outside. Otherwise every finite pixel is inside.
    """
    f = np.asarray(image, dtype=np.float64)
    finite = np.isfinite(f)
    if not finite.any():
        return finite
    top = float(f[finite].max())
    span = top - float(f[finite].min())
    at_top = finite & (f >= top - 1e-9 * max(span, 1.0))
    if np.count_nonzero(at_top) > 0.002 * f.size:
        return finite & ~at_top
    return finite


def _noise_sigma(f, valid) -> float:
    """σ of white noise from horizontal and vertical neighbour differences (MAD), over ``valid`` pairs."""
    parts = []
    for a, b, ok in ((f[:, 1:], f[:, :-1], valid[:, 1:] & valid[:, :-1]), (f[1:], f[:-1], valid[1:] & valid[:-1])):
        parts.append((a - b)[ok])
    d = np.concatenate(parts)[::ROBUST_STRIDE]
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def _disc(radius: int):
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def detect_beads(image, bead_radius_px: float, field_mask=None, denoise_iterations: int = 10,
                 scale_fraction: float = TVL1_SCALE_FRACTION, threshold_sigmas: float = 4.0) -> BeadDetections:
    """Bead centres in an attenuation-bright X-ray (module docstring).

    Parameters
    ----------
    image : (rows, columns) float
        Log-converted X-ray (beads bright).
    bead_radius_px : float
        Expected projected bead radius r, pixels (:func:`expected_bead_radius_px`).
    field_mask : (rows, columns) bool, optional
        Pixels inside the field of view; default :func:`signal_mask`.
    denoise_iterations : int, default 10
        TV-L1 iterations; 0: a Gaussian of σ = r/2 instead.
    scale_fraction : float, default 0.55
        κ of λ = 2 / (κ r).
    threshold_sigmas : float, default 4
        Blob threshold in noise σ.

    Returns
    -------
    BeadDetections
    """
    import cv2

    f = validation.real_array(image, "detect_beads image", "a (rows, columns) log-converted X-ray")
    if f.ndim != 2 or min(f.shape) < 8:
        raise ValidationError(f"detect_beads image must be a (rows, columns) array of at least 8 x 8, got {f.shape}")
    r = validation.number(bead_radius_px, "detect_beads bead_radius_px", lo=0.5, hi=min(f.shape) / 4.0, unit="px")
    iterations = validation.integer(denoise_iterations, "detect_beads denoise_iterations", lo=0, hi=10000)
    kappa = validation.number(scale_fraction, "detect_beads scale_fraction", lo=0.1, hi=1.0)
    k_sigma = validation.number(threshold_sigmas, "detect_beads threshold_sigmas", lo=0.0, lo_open=True)
    if field_mask is None:
        field = signal_mask(f)
    else:
        field = np.asarray(field_mask, dtype=bool)
        if field.shape != f.shape:
            raise ValidationError(f"detect_beads field_mask must have the image's shape {f.shape}, got {field.shape}")
        field = field & np.isfinite(f)
    times = {}

    t0 = time.perf_counter()
    rho = int(np.ceil(1.6 * r + 1.0))
    fill = float(np.median(f[field][::ROBUST_STRIDE])) if field.any() else 0.0
    f32 = np.where(field, f, fill).astype(np.float32)  # no step at the field's rim
    top_hat = f32 - cv2.morphologyEx(f32, cv2.MORPH_OPEN, _disc(rho))
    valid = cv2.erode(field.astype(np.uint8), _disc(rho)).astype(bool)
    sigma = _noise_sigma(f32, valid)
    times["background"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rows, cols = np.nonzero(valid)
    u = np.zeros_like(top_hat)
    if rows.size:  # only the valid part's bounding box is filtered (a collimated field is smaller)
        box = (slice(max(rows.min() - rho, 0), rows.max() + rho + 1), slice(max(cols.min() - rho, 0), cols.max() + rho + 1))
        t_box = top_hat[box]
        scale = max(float(np.percentile(top_hat[valid], 99.9)), 6.0 * sigma, 1e-12)
        if iterations > 0:
            q = np.clip(np.round(t_box * (TVL1_QUANTIZATION_LEVEL / scale)), 0, 255).astype(np.uint8)
            u8 = np.zeros_like(q)
            cv2.denoise_TVL1([q], u8, 2.0 / (kappa * r), iterations)
            u[box] = u8.astype(np.float32) * (scale / TVL1_QUANTIZATION_LEVEL)
        else:
            u[box] = cv2.GaussianBlur(t_box, (0, 0), max(r / 2.0, 0.5))
    times["denoise"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # threshold: k noise σ above the filtered background; TV-L1 leaves the noise σ of f at most, a Gaussian
    # the robust spread of its own output
    inside = u[valid][::ROBUST_STRIDE]
    level = float(np.median(inside)) if inside.size else 0.0
    spread = sigma if iterations > 0 else (1.4826 * float(np.median(np.abs(inside - level))) if inside.size else 0.0)
    binary = ((u > level + k_sigma * spread) & valid).astype(np.uint8)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
    extent = np.maximum(stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]).astype(np.float64)
    disc_area = np.pi * r * r
    keep = (area >= AREA_RANGE[0] * disc_area) & (area <= AREA_RANGE[1] * disc_area)
    keep &= area >= MIN_FILL * np.pi * (extent / 2.0) ** 2
    seeds = centroids[1:][keep]
    radius = np.sqrt(area[keep] / np.pi)
    other = np.flatnonzero(~keep & (area >= AREA_RANGE[0] * disc_area)) + 1  # not noise, not a bead
    clutter = np.isin(labels, other) if other.size else np.zeros(f.shape, dtype=bool)
    if clutter.any():
        clutter = cv2.dilate(clutter.astype(np.uint8), _disc(int(np.ceil(r)))).astype(bool)
    times["blobs"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    floor = CENTROID_FLOOR_SIGMAS * sigma
    points, peak = _centroids(np.maximum(top_hat - floor, 0.0), seeds, r)
    contrast = peak + floor
    times["centroids"] = time.perf_counter() - t0
    ok = np.all(np.isfinite(points), axis=1)
    return BeadDetections(points_px=points[ok] + 0.5, radius_px=radius[ok], contrast=contrast[ok],
                          noise_sigma=sigma, valid=valid, clutter=clutter, times_s=times)


def _centroids(weights: np.ndarray, seeds: np.ndarray, r: float, rounds: int = 3) -> tuple:
    """t-weighted centroids (array coordinates) over discs of CENTROID_WINDOW r around ``seeds`` (n, 2),
    re-centred ``rounds`` times; NaN where a window holds no weight. Returns (centres (n, 2), peaks (n,))."""
    h, w = weights.shape
    reach = CENTROID_WINDOW * r
    half = int(np.ceil(reach)) + 1
    dy, dx = np.mgrid[-half:half + 1, -half:half + 1]
    c = seeds.astype(np.float64).reshape(-1, 2).copy()
    lost = np.zeros(len(c), dtype=bool)
    peak = np.zeros(len(c))
    for _ in range(rounds):
        ix = np.round(np.where(lost, 0.0, c[:, 0])).astype(np.int64)
        iy = np.round(np.where(lost, 0.0, c[:, 1])).astype(np.int64)
        xx = np.clip(ix[:, None, None] + dx[None], 0, w - 1)
        yy = np.clip(iy[:, None, None] + dy[None], 0, h - 1)
        inside = (xx - c[:, 0, None, None]) ** 2 + (yy - c[:, 1, None, None]) ** 2 <= reach * reach
        wgt = np.maximum(weights[yy, xx], 0.0) * inside
        total = wgt.sum(axis=(1, 2))
        lost |= ~(total > 0.0)
        safe = np.where(lost, 1.0, total)
        c = np.stack([(wgt * xx).sum(axis=(1, 2)) / safe, (wgt * yy).sum(axis=(1, 2)) / safe], axis=1)
        peak = wgt.max(axis=(1, 2)) if len(c) else peak
    c[lost] = np.nan
    return c, peak


def bead_mask(shape, points_px, radius_px, margin_px: float = 1.5) -> np.ndarray:
    """(rows, columns) bool: pixels within radius + ``margin_px`` of any bead centre (CArm coordinates).

    For the registration that follows (thesis 7.2: "Visible beads are masked out for subsequent
    registration"): the DRR of the CT has no beads, so their pixels are left out of its NCC.
    """
    h, w = (validation.integer(s, "bead_mask shape", lo=1) for s in shape)
    uv = validation.real_array(points_px, "bead_mask points_px", "an (n, 2) array").reshape(-1, 2)
    radius = np.broadcast_to(validation.real_array(radius_px, "bead_mask radius_px", "(n,) radii"), (len(uv),))
    margin = validation.number(margin_px, "bead_mask margin_px", lo=0.0, unit="px")
    mask = np.zeros((h, w), dtype=bool)
    for (u, v), rr in zip(uv, radius):
        reach = rr + margin
        i0, i1 = int(max(np.floor(u - reach), 0)), int(min(np.ceil(u + reach), w))
        j0, j1 = int(max(np.floor(v - reach), 0)), int(min(np.ceil(v + reach), h))
        if i1 <= i0 or j1 <= j0:
            continue
        jj, ii = np.mgrid[j0:j1, i0:i1]
        mask[j0:j1, i0:i1] |= (ii + 0.5 - u) ** 2 + (jj + 0.5 - v) ** 2 <= reach ** 2
    return mask
