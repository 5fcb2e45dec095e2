"""Respiration (thesis 6.5.1): a smooth synthetic breathing motion, the inputs warped to each phase, and
path safety that counts a path as safe only when it is safe in every phase."""
import numpy as np
import pytest

from glvol import access
from glvol.access import reference, respiration
from glvol.errors import ValidationError

from access_cases import ball_blocker, ball_target


def test_phase_zero_is_the_reference_and_mid_cycle_moves_the_centre_by_the_amplitude():
    b = respiration.Breathing((0.0, 0.0, 0.0), phases=10, amplitude_mm=10.0, direction=(0, 0, 1))
    origin = np.zeros((1, 3))
    assert np.all(b.displacement(0, origin) == 0.0)
    assert np.allclose(b.displacement(5, origin), [[0.0, 0.0, 10.0]])
    assert b.displacement(3, origin)[0, 2] == pytest.approx(b.displacement(7, origin)[0, 2])  # in and out alike


def test_the_inverse_motion_undoes_the_motion():
    b = respiration.Breathing((5.0, -3.0, 2.0), phases=10, amplitude_mm=12.0, falloff_mm=40.0)
    x = np.random.default_rng(0).uniform(-60, 60, (500, 3))
    y = x + b.displacement(4, x)
    assert np.max(np.abs(b.inverse(4, y) - x)) < 1e-6


def test_a_motion_that_would_fold_space_is_refused():
    with pytest.raises(ValidationError, match="folds space"):
        respiration.Breathing((0.0, 0.0, 0.0), amplitude_mm=30.0, falloff_mm=20.0)


def test_a_warped_target_moves_with_the_breathing():
    target = ball_target((0.0, 0.0, 0.0), 3.0)
    b = respiration.Breathing((0.0, 0.0, 0.0), phases=4, amplitude_mm=5.0, falloff_mm=60.0, direction=(0, 0, 1))
    moved = respiration.warp_target(target, b, 2)
    assert moved.centroid_world == pytest.approx([0.0, 0.0, 5.0], abs=0.3)
    assert moved.voxel_count == pytest.approx(target.voxel_count, rel=0.1)


def test_a_path_clear_at_rest_but_blocked_at_mid_cycle_is_unsafe_in_the_combined_volume():
    # the target rises 6 mm at mid-cycle; a ball above the ray at rest then lies on it (at y = 20)
    target = ball_target((0.0, 0.0, 0.0), 2.0)
    blocker = ball_blocker((0.0, 20.0, 4.5), 2.5, shape=(48, 48, 48), name="vessel")
    b = respiration.Breathing((0.0, 0.0, 0.0), phases=3, amplitude_mm=8.0, falloff_mm=6.0, direction=(0, 0, 1))
    assert b.displacement(1, np.array([[0.0, 20.0, 4.5]]))[0, 2] < 0.05  # the vessel barely moves
    grid = access.output_grid((0.0, 40.0, 0.0), 1.0, 1.0)
    combined, phases = respiration.path_safety_breathing(
        target, [blocker], b, "svv", compute=lambda case, kinds: reference.path_safety(case, kinds),
        margin_mm=0.0, grid=grid, step_mm=0.5)
    at = tuple(np.asarray(grid.shape) // 2)
    assert phases[0]["svv"].values[at] > 90.0  # safe at rest
    assert phases[1]["svv"].values[at] < 50.0  # blocked at mid-cycle
    assert combined["svv"].values[at] == pytest.approx(min(p["svv"].values[at] for p in phases), abs=1.0)


def test_the_roi_follows_the_target_so_the_combined_volume_keeps_its_voxels():
    # the target moves 6 mm, more than the ROI's radius: on a fixed grid no voxel would stay in every phase's ROI
    target = ball_target((0.0, 0.0, 0.0), 1.5)
    b = respiration.Breathing((0.0, 0.0, 0.0), phases=3, amplitude_mm=8.0, falloff_mm=80.0, direction=(0, 0, 1))
    grid = access.output_grid((0.0, 0.0, 0.0), 4.0, 1.0)
    combined, _ = respiration.path_safety_breathing(
        target, [], b, "svv", compute=lambda case, kinds: reference.path_safety(case, kinds), grid=grid, step_mm=0.5)
    inner = np.linalg.norm(grid.points_world(), axis=1).reshape(grid.shape) <= 4.0 - 1.0  # a voxel inside the ROI
    values = combined["svv"].values
    assert np.all(np.isfinite(values[inner])) and np.allclose(values[inner], 100.0)
