"""Trajectory scores (thesis Table 6.2): path safety at the entry point, relative area safety of the area
the needle leaves the target through, and clear errors for points the volumes do not cover."""
import numpy as np
import pytest

from glvol import access
from glvol.access import area, trajectory
from glvol.errors import AccessError

from access_cases import ball_target, centres, grid


def linear_svv(radius=20.0):
    """SVV = 50 + x (mm): a trilinear sample at any point is exact."""
    g = access.output_grid((0.0, 0.0, 0.0), radius, 1.0)
    x = g.points_world().reshape(*g.shape, 3)
    return {"svv": access.PathSafety(access.KINDS["svv"], np.where(g.in_roi(), 50.0 + x[..., 0], np.nan), g)}


@pytest.fixture(scope="module")
def two_areas():
    """A ball of radius 5 and a plate 1.5 mm off centre: a large safe area on -x, a small one on +x."""
    target = ball_target((0, 0, 0), 5.0, offset=(0.3, 0.2, 0.1))
    shape = (61, 61, 61)
    m = grid(shape, 1.0)
    x = centres(shape, m)
    plate = (np.abs(x[..., 0] - 2.0) <= 1.5) & (np.linalg.norm(x, axis=-1) >= 7.0)
    blocker = access.blocker_from_mask(plate, 3, world_from_voxel=m, name="plate")
    field = access.blocking_field([blocker], (np.full(3, -30.0), np.full(3, 30.0)), margin_mm=0.0)
    return area.area_safety(target, area.blocking_criterion(field, 0.5, target), 12.0)


def test_path_safety_is_the_volume_at_the_entry_point():
    score = trajectory.trajectory_score((10.5, 3.0, -2.0), (0.0, 0.0, 0.0), linear_svv())
    assert score.path_safety["svv"] == pytest.approx(60.5, abs=1e-9)
    assert score.length_mm == pytest.approx(np.linalg.norm([10.5, 3.0, -2.0]))


def test_a_needle_through_the_largest_safe_area_scores_100_percent(two_areas):
    volumes = two_areas.cluster_volumes_mm3
    assert len(volumes) == 2 and volumes[1] < 0.8 * volumes[0]
    score = trajectory.trajectory_score((-15.0, 0.0, 0.0), (0.0, 0.0, 0.0), linear_svv(), two_areas)
    assert score.cluster == 0 and score.area_safety_percent == pytest.approx(100.0)


def test_a_needle_through_the_smaller_area_scores_its_volume_over_the_largest(two_areas):
    score = trajectory.trajectory_score((15.0, 0.0, 0.0), (0.0, 0.0, 0.0), linear_svv(), two_areas)
    expected = 100.0 * two_areas.cluster_volumes_mm3[1] / two_areas.cluster_volumes_mm3[0]
    assert score.cluster == 1 and score.area_safety_percent == pytest.approx(expected)
    assert 0.0 < score.area_safety_percent < 80.0


def test_a_needle_leaving_through_an_unsafe_area_scores_zero(two_areas):
    # the ellipsoid vertex near (2, 4.6, 0) extrudes along +y inside the plate (1.5 mm around x = 2)
    score = trajectory.trajectory_score((2.0 * 3.0, 4.6 * 3.0, 0.0), (0.0, 0.0, 0.0), linear_svv(), two_areas)
    assert score.cluster == -1 and score.area_safety_percent == 0.0


def test_the_crossing_lies_on_the_target_ellipsoid(two_areas):
    score = trajectory.trajectory_score((0.0, -15.0, 4.0), (0.5, 0.0, 0.0), linear_svv(), two_areas)
    u = two_areas.ellipsoid.unit_of(score.crossing_world)[0]
    assert np.linalg.norm(u) == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("entry, target, message", [
    ((40.0, 0.0, 0.0), (0.0, 0.0, 0.0), "outside the path-safety grid"),
    ((19.0, 19.0, 0.0), (0.0, 0.0, 0.0), "outside the path-safety ROI"),
    ((15.0, 0.0, 0.0), (9.0, 0.0, 0.0), "outside the target's ellipsoid"),
    ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0), "coincide"),
])
def test_points_the_volumes_do_not_cover_are_refused_in_one_line(two_areas, entry, target, message):
    with pytest.raises(AccessError, match=message) as info:
        trajectory.trajectory_score(entry, target, linear_svv(), two_areas)
    assert "\n" not in str(info.value)


def test_area_safety_read_back_from_its_ply_file_scores_the_same(two_areas, tmp_path):
    two_areas.save_ply(tmp_path / "area.ply")
    back = area.load_area_safety(tmp_path / "area.ply")
    for entry in [(15.0, 0.0, 0.0), (-15.0, 1.0, 0.0), (0.0, 0.0, 15.0)]:
        a = trajectory.trajectory_score(entry, (0.0, 0.0, 0.0), linear_svv(), two_areas)
        b = trajectory.trajectory_score(entry, (0.0, 0.0, 0.0), linear_svv(), back)
        assert a.cluster == b.cluster and a.area_safety_percent == pytest.approx(b.area_safety_percent, rel=1e-5)


def test_a_needle_through_each_clusters_deepest_vertex_scores_that_cluster(two_areas):
    centre = two_areas.ellipsoid.centre_world
    for c in range(len(two_areas.cluster_volumes_mm3)):
        v = two_areas.base_world[two_areas.deepest_vertex(c)]
        entry = centre + 3.0 * (v - centre)
        assert trajectory.trajectory_score(entry, centre, linear_svv(), two_areas).cluster == c
