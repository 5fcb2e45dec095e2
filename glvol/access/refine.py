"""Coarse-to-fine output, exact only near class boundaries: the first fast path-safety method, now an
option (``coarse_stride``) of the fast method of glvol.access.fast, which calls :func:`coarse_to_fine`
with its own kernel (clustered elements, empty-space skipping).

The brute force (Algorithm 4, glvol.access.gpu) spends the same rays on every output voxel, yet a
path-safety volume is smooth almost everywhere: its values change quickly only across the shadow
boundaries of blockers (the tangent cones of Fig. 6.4) and next to the target. This method computes
the exact values (the same kernel, in voxel-list mode) on a coarse lattice and then, cell by cell,
only where the cell's corners disagree:

1. **Coarse lattice.** Every ``coarse_stride``-th output voxel along each axis (the lattice
   extended by at most ``coarse_stride − 1`` voxels past the grid's last index, so that every cell
   is whole), wherever its cells meet the ROI sphere: exact.
2. **Refine or interpolate**, stride s = ``coarse_stride``, s/2, …, 2. A cell of side s (its 8
   corners exact) is **refined** when
   * its corners' SVV classes (safe / medium / unsafe, glvol.access.classes) differ, or
   * a corner's SVV differs from another's by more than ``svv_spread`` percentage points, or
   * for ISBV, IVBV, BVV, the corners' values spread by more than ``relative_spread`` times the
     kind's largest value on the coarse lattice;

   then the 19 lattice points of stride s/2 inside it (edge, face and cell midpoints) are computed
   exactly and its 8 children go on to the next stride. Otherwise its voxels are filled by trilinear
   interpolation of the corners' sums (the kernel's AccessSums; SVV is their ratio, as for exact
   voxels). Exact values always win over interpolated ones on shared faces.

Why this one (docs/access.md, "The fast method"): the output, not the target, is where the work
scales (n³ against m), shadow boundaries are surfaces (the refined share falls as 1/n), the class
boundaries the issue measures are what it refines, every value it does compute is the brute force's
own, and it needs nothing from the kernel beyond a list of voxels. What it can miss: a shadow smaller
than a coarse cell that touches none of its corners (a thin vessel far from the target casts a thin
shadow only near itself), and a class boundary that enters and leaves a cell between two corners.
Both shrink with ``coarse_stride``; the measured class changes are in docs/access.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation
from ..errors import ValidationError
from ..gl import layout
from .case import AccessCase
from .classes import svv_classes
from .gpu import PathSafetyKernel
from .grid import OutputGrid
from .reference import finish

#: Default side of the coarse cells, output voxels (a power of two).
COARSE_STRIDE = 4

#: Default largest SVV difference (percentage points) between a cell's corners that is interpolated.
SVV_SPREAD = 25.0

#: Default largest spread of a blocking kind's corner values, relative to its largest coarse value.
RELATIVE_SPREAD = 0.25

#: Interpolated cells filled per batch (memory: (stride + 1)³ points × 5 sums each).
FILL_BATCH = 4096

_SUMS = layout.ACCESS_SUMS.names


@dataclass
class RefinementReport:
    """What the fast method computed.

    Attributes
    ----------
    exact_voxels : int
        Lattice points computed by the kernel (including those of the extended lattice outside the
        grid).
    roi_voxels : int
        Output voxels in the ROI.
    levels : list of dict
        Per stride: ``stride``, ``cells``, ``refined`` (cells), ``exact`` (points computed).
    elements, cluster_elements : int
        The target's surface elements, and the clustered elements the approximate pass cast to
        (glvol.access.fast; equal when it did not cluster).
    cluster_mm : float
        The cluster cell used (0: none).
    svv_band : float
        The SVV band around the class thresholds that was recomputed exactly, points.
    skip_empty : bool
        Whether the rays skipped empty space.
    band_voxels, near_voxels : int
        ROI voxels recomputed with the target's own elements: SVV within ``svv_band`` of a class
        threshold, and within ``near_mm`` of the target's surface.
    fallbacks : list of str
        Every part of the method that was not applied, and why (also issued as
        :class:`glvol.access.fast.FastMethodWarning`).
    seconds : dict
        Time per stage (``approximate``, ``exact``), s.
    """

    exact_voxels: int = 0
    roi_voxels: int = 0
    levels: list = field(default_factory=list)
    elements: int = 0
    cluster_elements: int = 0
    cluster_mm: float = 0.0
    svv_band: float = 0.0
    skip_empty: bool = False
    band_voxels: int = 0
    near_voxels: int = 0
    fallbacks: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)

    @property
    def exact_share(self) -> float:
        """Exact points per ROI voxel (the brute force's work is 1)."""
        return self.exact_voxels / max(self.roi_voxels, 1)


def _cube_offsets(side: int, step: int) -> np.ndarray:
    """(k, 3) int offsets 0, step, …, side along each axis."""
    r = np.arange(0, side + 1, step)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)


_CORNERS = _cube_offsets(1, 1)  # (8, 3) in {0, 1}


class _Lattice:
    """The extended output lattice: exact and filled sums, and the kernel that computes points."""

    def __init__(self, case: AccessCase, kernel: PathSafetyKernel, kinds, stride: int, run_options: dict):
        grid = case.grid
        self.n = np.asarray(grid.shape)
        self.shape = tuple(int(v) for v in np.ceil((self.n - 1) / stride).astype(int) * stride + 1)
        self.grid = OutputGrid(self.shape, grid.world_from_voxel, grid.centre_world, grid.radius_mm)
        self.kernel, self.kinds, self.run_options = kernel, kinds, run_options
        self.sums = {name: np.zeros(self.shape) for name in _SUMS}
        self.exact = np.zeros(self.shape, dtype=bool)
        self.filled = np.zeros(self.shape, dtype=bool)
        self.m = grid.world_from_voxel
        self.centre, self.radius = grid.centre_world, grid.radius_mm
        self.spacing_norm = float(np.linalg.norm(grid.spacing))

    def flat(self, idx: np.ndarray) -> np.ndarray:
        return np.ravel_multi_index(tuple(idx.T), self.shape)

    def meets_roi(self, cells: np.ndarray, side: int) -> np.ndarray:
        """Which cells (min corners, (m, 3)) of ``side`` voxels may hold a voxel of the ROI sphere."""
        centre = (cells + 0.5 * side) @ self.m[:3, :3].T + self.m[:3, 3]
        return np.linalg.norm(centre - self.centre, axis=1) <= self.radius + 0.5 * side * self.spacing_norm + 1e-9

    def compute(self, idx: np.ndarray) -> int:
        """Exact sums at lattice points (m, 3) not computed yet; returns how many were computed."""
        flat = np.unique(self.flat(idx))
        flat = flat[~self.exact.reshape(-1)[flat]]
        if len(flat):
            got = self.kernel.list_sums(self.grid, flat, self.kinds, **self.run_options)
            for name in _SUMS:
                self.sums[name].reshape(-1)[flat] = got[name]
            self.exact.reshape(-1)[flat] = True
            self.filled.reshape(-1)[flat] = True
        return len(flat)

    def corner_values(self, cells: np.ndarray, side: int) -> dict:
        """Kind values at the 8 corners of every cell: kind -> (m, 8)."""
        flat = self.flat((cells[:, None, :] + side * _CORNERS[None]).reshape(-1, 3))
        values = finish({name: self.sums[name].reshape(-1)[flat] for name in _SUMS}, self.kinds)
        return {name: v.reshape(len(cells), 8) for name, v in values.items()}

    def fill(self, cells: np.ndarray, side: int) -> None:
        """Trilinear interpolation of the corners' sums over every voxel of the cells that is not exact."""
        offsets = _cube_offsets(side, 1)  # (k, 3)
        t = offsets / side
        weights = np.prod(np.where(_CORNERS[None, :, :] == 1, t[:, None, :], 1.0 - t[:, None, :]), axis=2)  # (k, 8)
        for b in range(0, len(cells), FILL_BATCH):
            batch = cells[b:b + FILL_BATCH]
            corners = self.flat((batch[:, None, :] + side * _CORNERS[None]).reshape(-1, 3)).reshape(len(batch), 8)
            points = self.flat((batch[:, None, :] + offsets[None]).reshape(-1, 3))
            keep = ~self.exact.reshape(-1)[points]
            for name in _SUMS:
                values = (self.sums[name].reshape(-1)[corners] @ weights.T).reshape(-1)  # (cells · k,)
                self.sums[name].reshape(-1)[points[keep]] = values[keep]
            self.filled.reshape(-1)[points] = True


def _refine_mask(values: dict, scales: dict, svv_spread: float, relative_spread: float) -> np.ndarray:
    """Which cells to refine (module docstring, step 2) from their corner values."""
    refine = None
    for name, v in values.items():
        spread = v.max(axis=1) - v.min(axis=1)
        if name == "svv":
            classes = svv_classes(v)
            this = (classes.min(axis=1) != classes.max(axis=1)) | (spread > svv_spread)
        else:
            this = spread > relative_spread * scales[name]
        refine = this if refine is None else refine | this
    return refine


def coarse_to_fine(case: AccessCase, kernel: PathSafetyKernel, names, stride: int, svv_spread: float,
                   relative_spread: float, run_options: dict, report: RefinementReport) -> dict:
    """Steps 1-2 of the module docstring with ``kernel`` (its elements, its options in ``run_options``,
    passed to :meth:`PathSafetyKernel.list_sums`): the sums on the case's grid, float64, per AccessSums
    field (zero outside the ROI); ``report`` gets the exact points and the levels."""
    roi = case.grid.in_roi()
    report.roi_voxels = int(roi.sum())
    lattice = _Lattice(case, kernel, names, stride, run_options)
    n = lattice.n
    if stride == 1:  # nothing to interpolate: every ROI voxel exactly
        report.exact_voxels = lattice.compute(np.argwhere(roi))
    else:
        axes = [np.arange(0, s - 1, stride) for s in lattice.shape]
        cells = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        cells = cells[lattice.meets_roi(cells, stride)]
        exact = lattice.compute((cells[:, None, :] + stride * _CORNERS[None]).reshape(-1, 3))
        scales = {name: float(np.max(np.abs(v))) for name, v in lattice.corner_values(cells, stride).items()}
        report.levels.append({"stride": stride, "cells": 0, "refined": 0, "exact": exact})
        side = stride
        while side > 1 and len(cells):
            refine = _refine_mask(lattice.corner_values(cells, side), scales, svv_spread, relative_spread)
            half = side // 2
            refined = cells[refine]
            points = (refined[:, None, :] + _cube_offsets(side, half)[None]).reshape(-1, 3)
            exact = lattice.compute(points)
            lattice.fill(cells[~refine], side)
            report.levels.append({"stride": side, "cells": int(len(cells)), "refined": int(refine.sum()),
                                  "exact": exact})
            children = (refined[:, None, :] + half * _CORNERS[None]).reshape(-1, 3)
            cells = children[lattice.meets_roi(children, half)] if len(children) else children
            side = half
        report.exact_voxels = int(lattice.exact.sum())
    sums = {name: np.ascontiguousarray(lattice.sums[name][:n[0], :n[1], :n[2]]) for name in _SUMS}
    missing = roi & ~lattice.filled[:n[0], :n[1], :n[2]]
    if missing.any():  # cannot happen: every ROI voxel lies in a cell that meets the ROI
        raise AssertionError(f"fast path safety left {int(missing.sum())} ROI voxels unset")
    return sums


def check_stride(coarse_stride) -> int:
    """``coarse_stride`` validated: an integer >= 1, a power of two."""
    stride = validation.integer(coarse_stride, "coarse_stride", lo=1)
    if stride & (stride - 1):
        raise ValidationError(f"coarse_stride must be a power of two, got {stride}")
    return stride


def path_safety_fast(case: AccessCase, kinds=None, *, coarse_stride: int = 1, **options) -> dict:
    """The fast path-safety method (:func:`glvol.access.fast.path_safety_fast`; this name is kept for
    the callers of the coarse-to-fine method it grew from: with ``cluster_mm=0, skip_empty=False,
    svv_band=0`` it is that method alone, and with ``coarse_stride=1`` besides, the brute force)."""
    from .fast import path_safety_fast as fast

    return fast(case, kinds, coarse_stride=coarse_stride, **options)
