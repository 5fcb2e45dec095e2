"""The fast path-safety method (beyond the thesis): clustered target elements, empty-space skipping,
optional coarse-to-fine output, and an exact pass where the class could change.

Algorithm 4 (glvol.access.gpu) casts one ray per (output voxel, surface element) and reads every
sample of it: O(n³ · m · L). This method cuts the m and the L, and keeps the result where the issue
measures it (the safe / medium / unsafe class) equal to the brute force's:

1. **Clustered elements** (:func:`cluster_elements`; "hierarchical target clustering" of the issue, one
   level). The surface integrals of Eq. 6.3, 6.7, 6.10 and 6.15 are sums over the marching-cubes
   elements of the target (about 0.8 mm apart on the chest case's 2 cm lesion, 2,000 of them), far
   finer than an output voxel sees: from x₁ at distance D two elements c apart subtend c / D. The
   elements are merged per cube of side ``cluster_mm`` (default twice the output spacing) and normal
   class (the dominant axis and sign of n, so that a cluster never mixes facing and turned-away
   surface): the merged element sits at the area-weighted mean point, its normal is the direction of
   the vector area Σ n dS, its area Σ dS. The same kernel casts to these, a coarser quadrature of
   the same integrals. A target smaller than one cluster (bounding radius < ``cluster_mm``), or one
   whose clustering would leave more than half of its elements or fewer than :data:`MIN_CLUSTERS`,
   keeps its own elements (reported).
2. **Empty-space skipping** (glvol.access.empty, glsl/access/skip.glsl): the rays jump over samples
   where b, or o in the target loop, read 0 for certain. The sums are Algorithm 4's to the bit.
3. **Coarse-to-fine output** (glvol.access.refine, ``coarse_stride`` > 1; off by default, measured in
   ``glvol bench access``): exact values on a coarse lattice, refined where corners disagree.
4. **Exact pass**: the ROI voxels whose approximate SVV lies within ``svv_band`` points of a class
   threshold (50 %, 90 %, glvol.access.classes), and optionally those within ``near_mm`` of the
   target's surface (where a cluster subtends most; off by default), are computed again with the
   target's own elements (step 2 still on): their values are the brute force's. A voxel changes class
   only when the clustering moved its SVV by more than ``svv_band`` (default 10 points). The band
   is a measured choice, not a bound: a merged element's visibility stands for its whole cluster,
   so where a shadow edge crosses the facing surface (about k / 2 of k clusters) each of the
   ~sqrt(k / 2) clusters it cuts may count wholly in or out, up to about 100 / sqrt(k / 2) points
   (12.5 at the :data:`MIN_CLUSTERS` = 128 a clustering must keep), while the errors of the clusters
   it cuts partly cancel; on the chest case (180 clusters of 4 mm) the largest move measured was 7.6
   points (docs/access.md). Without SVV among the kinds there is no class to guard: the blocking
   kinds then carry the clustering's quadrature error (reported).

Which kinds: all four (SVV, ISBV, IVBV, BVV) in every step; nothing is computed by another formula,
only with fewer elements (1), fewer samples read (2, exact) and fewer voxels (3). What falls back:
clustering as in 1; skipping where no voxel of either field is empty (nothing to skip); the exact pass
without SVV. Each is a line in :attr:`RefinementReport.fallbacks` and a :class:`FastMethodWarning`.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from .. import validation
from ..errors import GlvolWarning
from ..gl import layout
from .case import AccessCase
from .chunks import CHUNK_SECONDS
from .classes import SVV_SAFE, SVV_UNSAFE
from .gpu import PathSafetyKernel, RunStats, finished
from .kinds import kinds_of
from .reference import finish
from .refine import RELATIVE_SPREAD, SVV_SPREAD, RefinementReport, check_stride, coarse_to_fine
from .target import SurfaceElements

#: Default cluster cell, in output spacings (the smallest axis of the output grid).
CLUSTER_SPACINGS = 2.0

#: Default half-width of the band around each SVV class threshold that is recomputed exactly, points
#: (strict: a voxel at exactly 100 % or 0 % lies outside it).
SVV_BAND = 10.0

#: Clustering is kept only if it leaves at least this many elements (module docstring, step 4).
MIN_CLUSTERS = 128

#: Default distance to the target's surface within which voxels are recomputed exactly, mm (0: none;
#: the class band already guards the classes, and within a few mm of a 2 cm lesion lies a third of a
#: 20 mm ROI, the target's inside included).
NEAR_MM = 0.0

#: Clustering is kept only if it leaves at most this share of the elements.
MIN_REDUCTION = 0.5

_SUMS = layout.ACCESS_SUMS.names


class FastMethodWarning(GlvolWarning):
    """A part of the fast path-safety method was not applied (the report's ``fallbacks`` say which and why)."""


def cluster_elements(surface: SurfaceElements, cell_mm: float) -> SurfaceElements:
    """Surface elements merged per cube of side ``cell_mm`` and normal class (module docstring, step 1).

    Parameters
    ----------
    surface : SurfaceElements
    cell_mm : float
        > 0.

    Returns
    -------
    SurfaceElements
        Σ dS is kept (to round-off), and so is Σ n dS of each cluster's direction.
    """
    cell = validation.number(cell_mm, "cluster_mm", lo=0.0, lo_open=True, unit="mm")
    p, n, a = surface.points_world, surface.normals_world, surface.areas_mm2
    if surface.count == 0:
        return surface
    cube = np.floor((p - p.min(axis=0)) / cell).astype(np.int64)
    axis = np.argmax(np.abs(n), axis=1)
    sign = n[np.arange(len(n)), axis] > 0
    key = np.concatenate([cube, (2 * axis + sign)[:, None]], axis=1)
    _, which = np.unique(key, axis=0, return_inverse=True)
    which = which.reshape(-1)
    k = int(which.max()) + 1
    area = np.bincount(which, weights=a, minlength=k)
    points = np.stack([np.bincount(which, weights=a * p[:, i], minlength=k) for i in range(3)], axis=1)
    vector = np.stack([np.bincount(which, weights=a * n[:, i], minlength=k) for i in range(3)], axis=1)
    length = np.linalg.norm(vector, axis=1)
    keep = (area > 0) & (length > 0)  # a cluster whose normals cancel has no direction: dropped (area ~ 0)
    return SurfaceElements(points[keep] / area[keep, None], vector[keep] / length[keep, None], area[keep])


def _class_band(svv: np.ndarray, band: float) -> np.ndarray:
    """Voxels whose SVV lies within ``band`` points of a class threshold."""
    return (np.abs(svv - SVV_UNSAFE) < band) | (np.abs(svv - SVV_SAFE) < band)


def path_safety_fast(case: AccessCase, kinds=None, *, cluster_mm: float = None, skip_empty: bool = True,
                     svv_band: float = SVV_BAND, near_mm: float = NEAR_MM, coarse_stride: int = 1,
                     svv_spread: float = SVV_SPREAD, relative_spread: float = RELATIVE_SPREAD, glctx=None,
                     chunk_seconds: float = CHUNK_SECONDS, progress=None, on_chunk=None, stats: RunStats = None,
                     report: RefinementReport = None) -> dict:
    """Path safety by the fast method (module docstring).

    Parameters
    ----------
    case : AccessCase
    kinds : str or sequence of str, optional
        Default all four.
    cluster_mm : float, optional
        Cluster cell, mm (default :data:`CLUSTER_SPACINGS` output spacings; 0: no clustering).
    skip_empty : bool, default True
    svv_band : float, default 10
        Points around 50 % and 90 % recomputed exactly (0: none).
    near_mm : float, default 0
        Voxels this close to a surface element are recomputed exactly too (0: none).
    coarse_stride : int, default 1
        Coarse-to-fine output (glvol.access.refine) with this stride, a power of two (1: every voxel).
    svv_spread, relative_spread : float
        The refinement's criteria (glvol.access.refine).
    glctx, chunk_seconds, progress, on_chunk, stats
        As :func:`glvol.access.gpu.path_safety` (``stats`` sums both passes).
    report : RefinementReport, optional
        Filled with what ran: elements and clusters, the refinement, the exact pass, the fallbacks,
        the time of each pass.

    Returns
    -------
    dict str -> PathSafety
        On the case's grid, NaN outside the ROI sphere.
    """
    validation.instance(case, "case", AccessCase, "build one with glvol.access.prepare")
    stride = check_stride(coarse_stride)
    svv_spread = validation.number(svv_spread, "svv_spread", lo=0.0, unit="%")
    relative_spread = validation.number(relative_spread, "relative_spread", lo=0.0)
    svv_band = validation.number(svv_band, "svv_band", lo=0.0, hi=100.0, unit="%")
    cell = (CLUSTER_SPACINGS * float(np.min(case.grid.spacing)) if cluster_mm is None
            else validation.number(cluster_mm, "cluster_mm", lo=0.0, unit="mm"))
    near = validation.number(near_mm, "near_mm", lo=0.0, unit="mm")
    names = [k.name for k in kinds_of(kinds)]
    report = RefinementReport() if report is None else report
    surface = case.target.surface
    report.elements = surface.count
    report.skip_empty = bool(skip_empty)
    fallbacks = []

    clustered = None
    if cell > 0:
        radius = case.target.radius_mm()
        if radius < cell:
            fallbacks.append(f"clustering: the target's bounding radius {radius:.3g} mm is below the cluster cell "
                             f"{cell:.3g} mm; its own {surface.count} elements are used")
        else:
            merged = cluster_elements(surface, cell)
            if merged.count > MIN_REDUCTION * surface.count:
                fallbacks.append(f"clustering: {cell:.3g} mm cells merge {surface.count} elements into only "
                                 f"{merged.count}; its own elements are used")
            elif merged.count < MIN_CLUSTERS:
                fallbacks.append(f"clustering: {cell:.3g} mm cells leave {merged.count} of {surface.count} elements, "
                                 f"fewer than {MIN_CLUSTERS}; its own elements are used")
            else:
                clustered = merged
    report.cluster_mm = cell if clustered is not None else 0.0
    report.cluster_elements = clustered.count if clustered is not None else surface.count
    report.svv_band = svv_band

    run_options = dict(chunk_seconds=chunk_seconds, progress=progress, on_chunk=on_chunk, stats=stats,
                       skip_empty=bool(skip_empty))
    roi = case.grid.in_roi()
    start = time.perf_counter()
    with PathSafetyKernel(case, glctx, elements=clustered) as kernel:
        if stride == 1:
            report.roi_voxels = int(roi.sum())
            sums = kernel.grid_sums(case.grid, names, **run_options)
            report.exact_voxels = report.roi_voxels
        else:
            sums = coarse_to_fine(case, kernel, names, stride, svv_spread, relative_spread, run_options, report)
        if skip_empty and kernel.free_shares is not None and max(kernel.free_shares) <= 0.0:
            fallbacks.append("empty-space skipping: no voxel of b or of the target occupancy is farther than a "
                             "voxel diagonal from a nonzero one; every sample is read")
    report.seconds["approximate"] = time.perf_counter() - start

    start = time.perf_counter()
    redo = np.zeros(case.grid.shape, dtype=bool)
    if clustered is not None:
        if "svv" in names and svv_band > 0:
            svv = finish({name: sums[name][roi] for name in _SUMS}, ["svv"])["svv"]
            band = np.zeros(case.grid.shape, dtype=bool)
            band[roi] = _class_band(svv, svv_band)
            report.band_voxels = int(band.sum())
            redo |= band
        elif "svv" not in names:
            fallbacks.append("exact pass: no SVV among the kinds, so no class band is recomputed; ISBV, IVBV and "
                             "BVV carry the clustering's quadrature error")
        if near > 0:
            from scipy.spatial import cKDTree

            points = case.grid.points_world()[roi.reshape(-1)]
            close = np.zeros(case.grid.shape, dtype=bool)
            close[roi] = cKDTree(surface.points_world).query(points)[0] < near
            report.near_voxels = int(close.sum())
            redo |= close
    if redo.any():
        flat = np.flatnonzero(redo.reshape(-1))
        with PathSafetyKernel(case, glctx) as kernel:
            exact = kernel.list_sums(case.grid, flat, names, **run_options)
        for name in _SUMS:
            sums[name].reshape(-1)[flat] = exact[name]
    report.seconds["exact"] = time.perf_counter() - start
    report.fallbacks = fallbacks
    for line in fallbacks:
        warnings.warn(f"fast path safety: {line}", FastMethodWarning, stacklevel=2)
    return finished(sums, names, roi, case.grid)
