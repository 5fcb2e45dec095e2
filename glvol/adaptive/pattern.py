"""The square/diamond sampling pattern and the ray priority polynomial (thesis 4.3.2-4.3.3).

Pattern (Fig. 4.3): level 0 is every ``coarse_spacing``-th pixel in both directions (a square
lattice, 8 x 8 by default); level ``2i + 1`` adds the centres of the squares of spacing
``s_i = coarse_spacing >> i`` (a diamond lattice results), level ``2i + 2`` the centres of those
diamonds (the square lattice of spacing ``s_i / 2``). The finest level ``2 log2(coarse_spacing)``
completes every pixel. Per ``coarse_spacing``^2 block level 0 and 1 hold one pixel each and
level ``l >= 2`` holds ``2^(l - 1)``. The pattern priority falls linearly with the level,
``p_patt = 1 - level / finest`` (1 for the initial rays, 0 for the last ones).
``glsl/adaptive/pattern.glsl`` is the GPU twin (used by the reconstruction).

Ray priority (Eq. 4.2)::

    p_ray = sum_{i + j <= 2} alpha_ij p_feat^i p_patt^j

with ``alpha_20 = alpha_02 = 0`` and the other four 0.5 by default (the thesis: "0.5 +- 0.2").
Rays are chosen either by threshold (``-alpha_00`` is the threshold: a ray is traced when
``p_ray > 0``; black, primary feature pixels always) or sorted (the ``N`` highest priorities, by
priority buckets with a random order inside each bucket, thesis 4.4).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GlvolError

#: Default spacing of the coarsest (level 0) square lattice, pixels (thesis 4.3.3: "every 8x8 square").
COARSE_SPACING = 8
#: Default number of priority buckets of the sorted mode (thesis 4.4).
PRIORITY_BUCKETS = 64
#: Feature priorities at or above this are primary features (black in the 8-bit feature buffer).
PRIMARY_PRIORITY = 1.0 - 0.5 / 255.0


def _check_spacing(coarse_spacing: int) -> int:
    s = int(coarse_spacing)
    if s < 1 or s & (s - 1) or s != coarse_spacing:
        raise GlvolError(f"coarse_spacing must be a power of two (1, 2, 4, 8, ...), got {coarse_spacing!r}")
    return s


def finest_level(coarse_spacing: int = COARSE_SPACING) -> int:
    """Index of the last level, ``2 log2(coarse_spacing)`` (6 for 8 x 8)."""
    return 2 * (_check_spacing(coarse_spacing).bit_length() - 1)


def pattern_levels(height: int, width: int, coarse_spacing: int = COARSE_SPACING) -> np.ndarray:
    """(height, width) int8: the pattern level of every pixel (row 0 = top of the image)."""
    s = _check_spacing(coarse_spacing)
    if height < 1 or width < 1:
        raise GlvolError(f"pattern size must be at least 1 x 1, got {height} x {width}")
    y, x = np.mgrid[0:height, 0:width]
    levels = np.full((height, width), -1, np.int8)
    levels[(x % s == 0) & (y % s == 0)] = 0
    level, h = 1, s // 2
    while h >= 1:
        mx, my = x % (2 * h), y % (2 * h)
        free = levels < 0
        levels[free & (mx == h) & (my == h)] = level
        levels[free & (((mx == h) & (my == 0)) | ((mx == 0) & (my == h)))] = level + 1
        level, h = level + 2, h // 2
    return levels


def pattern_priority(levels: np.ndarray, coarse_spacing: int = COARSE_SPACING) -> np.ndarray:
    """``p_patt = 1 - level / finest``, float32 in [0, 1] (Fig. 4.3: 1.0 for the initial rays)."""
    finest = finest_level(coarse_spacing)
    if finest == 0:
        return np.ones(levels.shape, np.float32)
    return (1.0 - levels.astype(np.float32) / finest).astype(np.float32)


@dataclass(frozen=True)
class RayPriority:
    """The coefficients ``alpha_ij`` of Eq. 4.2 (thesis 4.3.2).

    ==========  =======  ==========================================
    field       default  term
    ==========  =======  ==========================================
    a00         0.5      constant (``-a00`` is the threshold)
    a10         0.5      ``p_feat``
    a01         0.5      ``p_patt``
    a11         0.5      ``p_feat p_patt``
    a20         0.0      ``p_feat^2``
    a02         0.0      ``p_patt^2``
    ==========  =======  ==========================================
    """

    a00: float = 0.5
    a10: float = 0.5
    a01: float = 0.5
    a11: float = 0.5
    a20: float = 0.0
    a02: float = 0.0

    def __post_init__(self):
        for name in ("a00", "a10", "a01", "a11", "a20", "a02"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise GlvolError(f"RayPriority.{name} must be finite, got {v!r}")

    def __call__(self, p_feat, p_patt) -> np.ndarray:
        """``p_ray`` (Eq. 4.2) for arrays of ``p_feat`` and ``p_patt`` (broadcast), float32."""
        f = np.asarray(p_feat, np.float32)
        p = np.asarray(p_patt, np.float32)
        return (self.a00 + self.a10 * f + self.a01 * p + self.a11 * f * p + self.a20 * f * f
                + self.a02 * p * p).astype(np.float32)

    def with_threshold(self, threshold: float) -> "RayPriority":
        """The same polynomial with ``a00 = -threshold`` (threshold mode)."""
        from dataclasses import replace

        return replace(self, a00=-float(threshold))


def select_threshold(p_ray: np.ndarray, p_feat: np.ndarray, eligible: np.ndarray) -> np.ndarray:
    """(H, W) bool: eligible pixels with ``p_ray > 0``, and every primary feature pixel (thesis 4.3.2)."""
    return eligible & ((p_ray > 0) | (p_feat >= PRIMARY_PRIORITY))


def priority_order(p_ray: np.ndarray, eligible: np.ndarray, buckets: int = PRIORITY_BUCKETS, seed: int = 0) -> np.ndarray:
    """Flat indices of the eligible pixels in tracing order: the priority queue of thesis 4.4.

    Priorities are quantized into ``buckets`` equal bins over their range; bins come from the
    highest down, and inside a bin the order is random (fixed ``seed``), so a partly traced bin
    thins out evenly instead of in insertion order.

    Parameters
    ----------
    p_ray : (H, W) float
    eligible : (H, W) bool
    buckets : int
    seed : int

    Returns
    -------
    (n,) int64 indices into ``p_ray.ravel()``, ``n = eligible.sum()``.
    """
    if buckets < 1:
        raise GlvolError(f"priority buckets must be >= 1, got {buckets}")
    index = np.flatnonzero(np.asarray(eligible).ravel())
    if not len(index):
        return index
    p = np.asarray(p_ray).ravel()[index].astype(np.float64)
    lo, hi = p.min(), p.max()
    bucket = np.zeros(len(p), np.int64) if hi <= lo else np.minimum(((p - lo) / (hi - lo) * buckets).astype(np.int64),
                                                                      buckets - 1)
    # A seeded shuffle, then a stable sort by bucket (highest first; a radix sort on 16-bit keys).
    shuffled = np.random.default_rng(seed).permutation(len(p))
    key = (buckets - 1 - bucket[shuffled]).astype(np.uint16 if buckets <= 1 << 16 else np.int64)
    return index[shuffled[np.argsort(key, kind="stable")]]


def coarse_first(order: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """``order`` (flat pixel indices) with the coarsest pattern level moved to the front, each
    part in its own order.

    The reconstruction (4.3.4) interpolates every cell from its corners on the coarsest lattice;
    where feature rays crowd out some of them, whole cells fall back to the nearest traced
    pixel (blocks of 8 x 8). With the coarsest level first, feature rays refine a complete
    lattice instead (its rays are ~1.6 % of the pixels at 8 x 8).
    """
    coarse = np.asarray(levels).ravel()[order] == 0
    return np.concatenate([order[coarse], order[~coarse]])


def select_sorted(p_ray: np.ndarray, eligible: np.ndarray, budget: int, buckets: int = PRIORITY_BUCKETS,
                  seed: int = 0, levels: np.ndarray = None) -> np.ndarray:
    """(H, W) bool: the ``budget`` eligible pixels of highest priority (thesis 4.4).

    The first ``budget`` entries of :func:`priority_order` (buckets, random order inside each),
    after the coarsest pattern level when ``levels`` (:func:`pattern_levels`) is given
    (:func:`coarse_first`).
    """
    budget = int(budget)
    if budget < 0:
        raise GlvolError(f"ray budget must be >= 0, got {budget}")
    if buckets < 1:
        raise GlvolError(f"priority buckets must be >= 1, got {buckets}")
    mask = np.zeros(p_ray.size, bool)
    if budget >= int(np.count_nonzero(eligible)):
        mask[np.flatnonzero(eligible.ravel())] = True
        return mask.reshape(p_ray.shape)
    order = priority_order(p_ray, eligible, buckets, seed)
    if levels is not None:
        order = coarse_first(order, levels)
    mask[order[:budget]] = True
    return mask.reshape(p_ray.shape)
