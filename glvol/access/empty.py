"""Free radii for empty-space skipping along the path-safety rays (the fast method; beyond the thesis).

Most of a needle path's samples read b = 0 (liver, muscle, fat: level 0, farther than the margin from
every vulnerable structure), and most of a ray's target samples read o = 0 (outside the lesion, in its
box). Algorithm 4 reads them all. glsl/access/skip.glsl jumps over them instead, with the *free radius*
of a field f on its own grid (world_from_voxel M):

    R(v) = d(v) − diag

at every voxel centre v, d(v) the world distance (mm) from v to the nearest voxel centre where f != 0
(scipy.ndimage.distance_transform_edt) and diag the longest diagonal of one voxel cell. Why it is
exact: a trilinear read of f at q mixes the 8 voxel centres of q's cell, each within diag of q; if
|q − v| < R(v) then every centre c within diag of q has |c − v| < d(v), so f(c) = 0 and f(q) = 0 to
the bit (0 times any weight, summed). The shader takes R at the nearest centre of a sample p and
subtracts |p − v| (bounded by ||p − v|| in voxels times the largest singular value of M), so skipped
samples are exactly the ones that read 0 and every sum is Algorithm 4's.

For a grid whose axes are not orthogonal the voxel-space distance times the smallest singular value
of M is used (a lower bound of the world distance). A field with no nonzero voxel gets the grid's
whole extent as its radius (everything beyond it is clipped by the rays' sample ranges anyway).
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy import ndimage

#: Relative slack taken off every free radius (float32 sample positions), of the voxel diagonal.
FREE_SLACK = 1e-3


def cell_diagonal_mm(world_from_voxel: np.ndarray) -> float:
    """The longest world diagonal of one voxel cell of a grid, mm."""
    m3 = np.asarray(world_from_voxel, dtype=np.float64)[:3, :3]
    return max(float(np.linalg.norm(m3 @ np.array([1.0, sy, sz]))) for sy, sz in itertools.product((1, -1), repeat=2))


def axis_bound_mm(world_from_voxel: np.ndarray) -> float:
    """The most world mm one voxel unit can span in any direction (largest singular value of M)."""
    return float(np.linalg.svd(np.asarray(world_from_voxel, dtype=np.float64)[:3, :3], compute_uv=False).max())


def free_radius(field: np.ndarray, world_from_voxel: np.ndarray) -> np.ndarray:
    """R(v) of the module docstring: float32, the shape of ``field``; <= 0 at and next to nonzero voxels.

    Parameters
    ----------
    field : (nx, ny, nz) array
        b or o on its grid.
    world_from_voxel : (4, 4)
    """
    f = np.asarray(field)
    m3 = np.asarray(world_from_voxel, dtype=np.float64)[:3, :3]
    diag = cell_diagonal_mm(world_from_voxel)
    nonzero = f != 0
    if not nonzero.any():
        extent = float(np.linalg.norm(m3 @ (np.asarray(f.shape, dtype=np.float64) + 2.0)))
        return np.full(f.shape, extent, dtype=np.float32)
    gram = m3.T @ m3
    lengths = np.sqrt(np.diag(gram))
    off = gram - np.diag(np.diag(gram))
    if np.max(np.abs(off)) <= 1e-9 * float(np.max(lengths)) ** 2:  # orthogonal axes: exact world distances
        d = ndimage.distance_transform_edt(~nonzero, sampling=lengths)
    else:  # sheared: a lower bound
        d = ndimage.distance_transform_edt(~nonzero) * float(np.linalg.svd(m3, compute_uv=False).min())
    return (d - diag * (1.0 + FREE_SLACK)).astype(np.float32)


def empty_share(free: np.ndarray) -> float:
    """Share of voxels with a positive free radius (where a ray can skip)."""
    return float(np.mean(np.asarray(free) > 0))
