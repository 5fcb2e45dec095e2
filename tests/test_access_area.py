"""Area safety (thesis 6.2.3): the PCA ellipsoid, its spherical tessellation, the extrusion to a fixed
distance or the first unsafe point, the safe clusters and their volumes (divergence theorem), the PLY file."""
import numpy as np
import pytest
import trimesh

from glvol import access
from glvol.access import area
from glvol.errors import AccessError, ValidationError

from access_cases import ball_target, centres, grid


def no_blockers(target, spacing=1.0):
    field = access.blocking_field([], (np.full(3, -40.0), np.full(3, 40.0)))
    return area.blocking_criterion(field, target=target, spacing_mm=spacing)


def blocking_of(mask_fn, shape=(61, 61, 61), spacing=1.0, target=None):
    """A blocking criterion from an impassable mask (no margin: its boundary is where the mask is)."""
    m = grid(shape, spacing)
    blocker = access.blocker_from_mask(mask_fn(centres(shape, m)), 3, world_from_voxel=m, name="wall")
    field = access.blocking_field([blocker], (np.full(3, -30.0), np.full(3, 30.0)), margin_mm=0.0)
    return area.blocking_criterion(field, threshold=0.5, target=target)


def test_a_ball_without_blockers_is_one_cluster_with_the_analytic_shell_volume():
    target = ball_target((0, 0, 0), 6.0)
    result = area.area_safety(target, no_blockers(target), 10.0)
    r = float(np.mean(result.ellipsoid.semi_axes_mm))
    shell = 4.0 / 3.0 * np.pi * ((r + 10.0) ** 3 - r ** 3)
    assert result.safe.all() and len(result.cluster_volumes_mm3) == 1
    assert result.cluster_volumes_mm3[0] == pytest.approx(shell, rel=5e-3)
    assert np.all(result.weight == 1.0)


def test_the_pca_ellipsoid_of_a_ball_has_the_ball_volume():
    target = ball_target((1.0, -2.0, 0.5), 6.0)
    e = area.target_ellipsoid(target)
    assert np.ptp(e.semi_axes_mm) < 1e-6 * e.semi_axes_mm[0]
    assert e.volume_mm3 == pytest.approx(target.volume_mm3, rel=0.03)
    assert np.allclose(e.centre_world, target.centroid_world)


def test_fully_extruded_edges_stay_below_the_output_spacing():
    target = ball_target((0, 0, 0), 5.0)
    result = area.area_safety(target, no_blockers(target, spacing=1.5), 12.0)
    v = result.vertices_world
    e = area._edges(result.faces)
    assert np.max(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)) <= 1.5


def test_a_cluster_volume_by_the_divergence_theorem_equals_trimesh_volume_of_its_watertight_solid():
    target = ball_target((0, 0, 0), 5.0)
    result = area.area_safety(target, blocking_of(lambda x: x[..., 0] >= 9.0, target=target), 12.0)
    vertices, faces = result.cluster_solid(0)
    solid = trimesh.Trimesh(vertices, faces, process=False)
    assert solid.is_watertight and solid.is_winding_consistent
    assert result.cluster_volumes_mm3[0] == pytest.approx(solid.volume, rel=1e-9)


def test_a_blocking_plane_makes_every_vertex_that_would_cross_it_unsafe_and_stops_it_there():
    target = ball_target((0, 0, 0), 5.0)
    result = area.area_safety(target, blocking_of(lambda x: x[..., 0] >= 9.0, target=target), 12.0)
    reach_x = result.base_world[:, 0] + 12.0 * result.normals_world[:, 0]
    assert np.all(~result.safe[reach_x > 9.0 + 1.0])
    assert np.all(result.safe[reach_x < 9.0 - 1.0])
    stopped = result.vertices_world[~result.safe]
    # b rises from 0 at the last free voxel centre (x = 8) to 100 at the first blocked one (x = 9), trilinearly;
    # b = 0.5 is reached at x = 8.005, located by bisection to 1/64 of the 0.5 mm march step
    assert np.all((stopped[:, 0] >= 8.0 - 0.01) & (stopped[:, 0] <= 8.005 + 0.01))
    assert len(result.cluster_volumes_mm3) == 1  # the side away from the plane


def test_a_plate_through_the_target_splits_the_safe_area_into_two_equal_clusters():
    target = ball_target((0, 0, 0), 5.0, offset=(0.3, 0.2, 0.1))
    plate = lambda x: (np.abs(x[..., 0]) <= 1.5) & (np.linalg.norm(x, axis=-1) >= 7.0)  # noqa: E731
    result = area.area_safety(target, blocking_of(plate, target=target), 12.0)
    assert len(result.cluster_volumes_mm3) == 2
    sides = [np.sign(np.mean(result.base_world[result.cluster == c, 0])) for c in (0, 1)]
    assert sorted(sides) == [-1.0, 1.0]
    assert result.cluster_volumes_mm3[1] == pytest.approx(result.cluster_volumes_mm3[0], rel=0.05)


def test_a_one_voxel_target_gets_a_sphere_of_about_the_voxels_volume():
    target = ball_target((0, 0, 0), 0.2, spacing=2.0)
    assert target.voxel_count == 1
    e = area.target_ellipsoid(target)
    assert np.allclose(e.semi_axes_mm, np.sqrt(5.0 / 12.0) * 2.0)
    result = area.area_safety(target, no_blockers(target, spacing=2.0), 8.0)
    assert result.safe.all() and len(result.cluster_volumes_mm3) == 1


def test_a_flat_target_gets_an_ellipsoid_half_a_voxel_thick_instead_of_a_degenerate_pca():
    shape = (21, 21, 5)
    m = grid(shape, 1.0)
    x = centres(shape, m)
    disc = (np.abs(x[..., 2]) < 0.5) & (np.hypot(x[..., 0], x[..., 1]) <= 7.0)
    target = access.target_from_mask(disc, world_from_voxel=m)
    e = area.target_ellipsoid(target)
    assert e.semi_axes_mm[2] == pytest.approx(np.sqrt(5.0 / 12.0), rel=1e-9)
    assert abs(e.axes[2, 2]) == pytest.approx(1.0)
    assert e.semi_axes_mm[0] == pytest.approx(np.sqrt(5.0 / 4.0) * 7.0, rel=0.05)  # a disc: variance r²/4
    # its normals turn by 180 degrees around the thin rim: 2 mm edges at 4 mm already take 11,706 vertices
    result = area.area_safety(target, no_blockers(target, spacing=2.0), 4.0)
    assert result.safe.all()


def svv_volume(fn, radius=20.0, spacing=1.0):
    g = access.output_grid((0.0, 0.0, 0.0), radius, spacing)
    values = fn(g.points_world().reshape(*g.shape, 3))
    values = np.where(g.in_roi(), values, np.nan)
    return access.PathSafety(access.KINDS["svv"], values, g)


def test_the_path_safety_criterion_stops_where_svv_leaves_the_safe_class():
    target = ball_target((0, 0, 0), 4.0)
    svv = svv_volume(lambda x: np.where(x[..., 1] >= 8.0, 20.0, 100.0))
    result = area.area_safety(target, area.path_safety_criterion(svv), 10.0)
    stopped = result.vertices_world[~result.safe]
    assert len(stopped) and np.all(np.abs(stopped[:, 1] - 8.0) <= 1.0)
    reach_y = result.base_world[:, 1] + 10.0 * result.normals_world[:, 1]
    assert np.all(result.safe[reach_y < 6.5])


def test_the_default_distance_keeps_the_extrusion_inside_the_roi():
    target = ball_target((0, 0, 0), 4.0)
    svv = svv_volume(lambda x: np.full(x.shape[:-1], 100.0))
    result = area.area_safety(target, area.path_safety_criterion(svv))
    radius = np.linalg.norm(result.vertices_world, axis=1).max()
    assert 20.0 - 3.0 < radius < 20.0 and result.safe.all()


def test_a_distance_beyond_the_roi_is_refused_in_one_line():
    target = ball_target((0, 0, 0), 4.0)
    svv = svv_volume(lambda x: np.full(x.shape[:-1], 100.0))
    with pytest.raises(ValidationError, match="leaves the path-safety ROI"):
        area.area_safety(target, area.path_safety_criterion(svv), 30.0)


def test_a_blocking_kind_needs_an_explicit_threshold():
    isbv = svv_volume(lambda x: np.zeros(x.shape[:-1]))
    isbv = access.PathSafety(access.KINDS["isbv"], isbv.values, isbv.grid)
    with pytest.raises(ValidationError, match="needs a threshold"):
        area.path_safety_criterion(isbv)


def test_a_target_larger_than_the_roi_is_refused():
    target = ball_target((0, 0, 0), 6.0)
    svv = svv_volume(lambda x: np.full(x.shape[:-1], 100.0), radius=6.0)
    with pytest.raises(AccessError, match="does not fit inside the path-safety ROI"):
        area.area_safety(target, area.path_safety_criterion(svv))


def test_the_ply_file_keeps_classes_clusters_weights_and_directions(tmp_path):
    target = ball_target((0, 0, 0), 5.0, offset=(0.3, 0.2, 0.1))
    plate = lambda x: (np.abs(x[..., 0]) <= 1.5) & (np.linalg.norm(x, axis=-1) >= 7.0)  # noqa: E731
    result = area.area_safety(target, blocking_of(plate, target=target), 12.0)
    path = tmp_path / "area.ply"
    result.save_ply(path)
    back = area.load_area_safety(path)
    assert np.array_equal(back.cluster, result.cluster)
    assert np.array_equal(back.safety_class, result.safety_class)
    assert np.allclose(back.weight, result.weight, atol=1e-6)
    assert np.allclose(back.vertices_world, result.vertices_world, atol=1e-4)
    assert np.allclose(back.base_world, result.base_world, atol=1e-3)
    assert list(tmp_path.iterdir()) == [path]  # no temp file left beside it


def test_the_ellipsoid_refitted_from_the_ply_file_is_the_pca_ellipsoid(tmp_path):
    target = ball_target((1.0, 2.0, 3.0), 5.0, spacing=(1.0, 0.8, 1.3), offset=(0.3, 0.2, 0.1))
    result = area.area_safety(target, no_blockers(target), 6.0)
    result.save_ply(tmp_path / "area.ply")
    back = area.load_area_safety(tmp_path / "area.ply").ellipsoid
    assert np.allclose(back.centre_world, result.ellipsoid.centre_world, atol=1e-4)
    assert np.allclose(back.semi_axes_mm, result.ellipsoid.semi_axes_mm, rtol=1e-4)


def test_the_pca_ellipsoid_recovers_a_synthetic_lesions_semi_axes_and_axes():
    from glvol.scene import Volume

    shape = (64, 64, 64)
    m = grid(shape, 1.0)
    region = Volume(np.linalg.norm(centres(shape, m), axis=-1) <= 28.0, object_from_voxel=m, name="organ")
    lesion = access.synthetic_lesion(region, 18.0, seed=3)
    e = area.target_ellipsoid(lesion.target)
    order = np.argsort(lesion.semi_axes_mm)[::-1]
    assert np.allclose(e.semi_axes_mm, lesion.semi_axes_mm[order], rtol=0.03)
    assert abs(e.axes[:, 0] @ lesion.axes_world[:, order[0]]) > 0.98


def test_a_target_enclosed_by_a_blocker_has_no_safe_area(tmp_path):
    target = ball_target((0, 0, 0), 4.0)
    shell = lambda x: (np.linalg.norm(x, axis=-1) >= 7.0) & (np.linalg.norm(x, axis=-1) <= 9.0)  # noqa: E731
    result = area.area_safety(target, blocking_of(shell, target=target), 10.0)
    assert not result.safe.any() and len(result.cluster_volumes_mm3) == 0
    assert np.all(result.weight == 0.0) and np.all(result.extrusion_mm < 10.0)
    result.save_ply(tmp_path / "area.ply")
    assert not area.load_area_safety(tmp_path / "area.ply").safe.any()
