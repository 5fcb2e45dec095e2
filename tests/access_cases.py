"""Synthetic accessibility cases for tests/test_access_*.py: balls and shells on any grid, in world mm.

Every helper takes the grid as (shape, world_from_voxel) so that one world-space case can be laid on
several grids (spacing, anisotropy, rotation) and the results compared.
"""
import numpy as np

from glvol import access


def grid(shape, spacing=1.0, centre=(0.0, 0.0, 0.0), rotation=None) -> np.ndarray:
    """world_from_voxel of a grid of ``shape`` voxels centred on ``centre`` (mm), axes rotated by ``rotation``."""
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    m = np.eye(4)
    m[:3, :3] = r * spacing
    m[:3, 3] = np.asarray(centre, dtype=np.float64) - m[:3, :3] @ ((np.asarray(shape) - 1) / 2.0)
    return m


def centres(shape, world_from_voxel) -> np.ndarray:
    """(nx, ny, nz, 3) world centres of a grid's voxels."""
    idx = np.stack(np.meshgrid(*[np.arange(n, dtype=np.float64) for n in shape], indexing="ij"), axis=-1)
    return idx @ world_from_voxel[:3, :3].T + world_from_voxel[:3, 3]


def ball(shape, world_from_voxel, centre, radius) -> np.ndarray:
    """(nx, ny, nz) bool: voxel centres within ``radius`` mm of ``centre``."""
    return np.linalg.norm(centres(shape, world_from_voxel) - np.asarray(centre, dtype=np.float64), axis=-1) <= radius


def shell(shape, world_from_voxel, centre, inner, outer) -> np.ndarray:
    """(nx, ny, nz) bool: voxel centres between ``inner`` and ``outer`` mm from ``centre``."""
    d = np.linalg.norm(centres(shape, world_from_voxel) - np.asarray(centre, dtype=np.float64), axis=-1)
    return (d >= inner) & (d <= outer)


def ball_target(centre, radius, spacing=1.0, shape=None, rotation=None, name="target", offset=(0.0, 0.0, 0.0)):
    """A voxelized ball target (an access.Target) on its own grid around it, the grid shifted by ``offset`` mm
    (a ball centred on a voxel is symmetric about the grid planes through it; an offset breaks that)."""
    spacing_v = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    shape = shape or tuple(int(v) for v in 2 * np.ceil(radius / spacing_v) + 5)
    m = grid(shape, spacing, np.asarray(centre, dtype=np.float64) + offset, rotation)
    mask = ball(shape, m, centre, radius)
    if not mask.any():  # a radius below half a voxel: the voxel at the centre
        mask[tuple(np.asarray(shape) // 2)] = True
    return access.target_from_mask(mask, name=name, world_from_voxel=m)


def ball_blocker(centre, radius, level=3, shape=(40, 40, 40), spacing=1.0, grid_centre=(0.0, 0.0, 0.0),
                 rotation=None, name="ball", scale=None) -> access.Blocker:
    """A binary ball blocker on a grid of its own."""
    m = grid(shape, spacing, grid_centre, rotation)
    return access.blocker_from_mask(ball(shape, m, centre, radius), level, scale, name=name, world_from_voxel=m)


def one_point_grid(point) -> access.OutputGrid:
    """An output grid of one voxel at ``point`` (the analytic tests ask for single points)."""
    m = np.eye(4)
    m[:3, 3] = point
    return access.OutputGrid((1, 1, 1), m, np.asarray(point, dtype=np.float64), 0.0)


def two_blockers() -> access.AccessCase:
    """Fig. 6.4: two vulnerable balls on the +x axis between a ball target and the far side of the ROI."""
    shape = (60, 20, 20)
    m = grid(shape, 0.5, (12.0, 0, 0))
    mask = ball(shape, m, (6.0, 0, 0), 2.0) | ball(shape, m, (13.0, 0, 0), 2.0)
    blocker = access.blocker_from_mask(mask, 2, name="balls", world_from_voxel=m)
    return access.prepare(ball_target((0, 0, 0), 2.0, spacing=0.5), [blocker], margin_mm=0.0,
                          grid=access.output_grid((11.0, 0, 0), 11.0, 2.75))
