"""2D MPR with path and area safety (thesis 6.2.4, Fig. 6.1b, 6.9): plane orientations, world-mm
sampling of inputs on their own grids, the safety colours (and the colour-blind preset), the
area-safety contour's thick lines (thickness from the cluster weight, capped at 1 cm), the oblique
plane along a needle, and ``glvol access mpr``."""
import numpy as np
import pytest

from glvol import access
from glvol.access import area, classes, mpr, palette

from access_cases import ball_target, centres, grid


def svv_half_space(radius=20.0):
    """SVV 100 where x < 2 mm, 0 beyond (a blocker on the patient's right)."""
    g = access.output_grid((0.0, 0.0, 0.0), radius, 1.0)
    x = g.points_world().reshape(*g.shape, 3)
    svv = np.where(g.in_roi(), np.where(x[..., 0] < 2.0, 100.0, 0.0), np.nan)
    return access.PathSafety(access.KINDS["svv"], svv, g)


def whole_sphere_area(distance=12.0):
    target = ball_target((0, 0, 0), 5.0)
    field = access.blocking_field([], (np.full(3, -40.0), np.full(3, 40.0)))
    return area.area_safety(target, area.blocking_criterion(field, target=target, spacing_mm=1.0), distance)


def test_axial_slices_are_radiological_patient_right_on_the_image_left_anterior_up():
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 40.0, 1.0)["axial"]
    (col, row), = axial.pixel_of(np.array([[10.0, 0.0, 0.0]]))  # RAS +x: the patient's right
    assert col < axial.width / 2 - 5
    (col, row), = axial.pixel_of(np.array([[0.0, 10.0, 0.0]]))  # +y: anterior
    assert row < axial.height / 2 - 5


def test_coronal_and_sagittal_slices_put_superior_up():
    planes = mpr.standard_planes((0.0, 0.0, 0.0), 40.0, 1.0)
    for name in ("coronal", "sagittal"):
        (_, row), = planes[name].pixel_of(np.array([[0.0, 0.0, 10.0]]))
        assert row < planes[name].height / 2 - 5, name


def test_sampling_in_world_mm_is_trilinear_on_the_volumes_own_grid():
    m = grid((30, 30, 30), 0.8, rotation=[[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    data = (centres((30, 30, 30), m) @ np.array([1.0, 2.0, -0.5]))  # linear in world mm
    p = np.random.default_rng(1).uniform(-8, 8, (200, 3))
    assert np.allclose(mpr.sample(data, m, p, order=1), p @ np.array([1.0, 2.0, -0.5]))


def test_label_sampling_never_invents_labels():
    m = grid((20, 20, 20), 1.0)
    labels = np.where(centres((20, 20, 20), m)[..., 0] > 0, 7, 3).astype(np.int16)
    p = np.random.default_rng(2).uniform(-9, 9, (500, 3))
    assert set(np.unique(mpr.sample(labels, m, p, order=0))) <= {3.0, 7.0}


def test_points_outside_a_grid_sample_as_nan():
    m = grid((10, 10, 10), 1.0)
    assert np.isnan(mpr.sample(np.ones((10, 10, 10)), m, np.array([[20.0, 0.0, 0.0]])))[0]


@pytest.mark.parametrize("preset", ["traffic", "blue_yellow"])
def test_path_safety_slices_paint_safe_and_unsafe_paths_in_the_presets_colours(preset):
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 30.0, 0.5)["axial"]
    rgb = mpr.render_slice(axial, mpr.Layers(safety=svv_half_space(), preset=preset, safety_opacity=1.0))
    colours = palette.class_colours(preset)
    right_of_patient = rgb[axial.height // 2, axial.width // 2 - 12]  # x = +6 mm: unsafe
    left_of_patient = rgb[axial.height // 2, axial.width // 2 + 12]  # x = -6 mm: safe
    assert np.allclose(right_of_patient, colours[classes.UNSAFE])
    assert np.allclose(left_of_patient, colours[classes.SAFE])


def test_the_colour_blind_preset_uses_blue_and_yellow():
    safe, _, unsafe = palette.class_colours("blue_yellow")
    assert safe[2] > 0.8 and safe[0] < 0.3  # blue
    assert unsafe[0] > 0.9 and unsafe[1] > 0.8 and unsafe[2] < 0.1  # yellow


def test_the_contour_lies_on_the_extruded_geometry():
    geometry = whole_sphere_area(12.0)
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 60.0, 0.5)["axial"]
    segments, _ = mpr.contour_segments(axial, geometry)
    r = np.linalg.norm(segments.reshape(-1, 3), axis=1)
    assert np.all(np.abs(r - (geometry.ellipsoid.semi_axes_mm[0] + 12.0)) < 0.1)


def test_the_largest_cluster_is_drawn_one_centimetre_thick_in_the_safe_colour():
    geometry = whole_sphere_area(12.0)
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 60.0, 0.5)["axial"]
    quads, code = mpr.line_quads(axial, geometry, *mpr.contour_segments(axial, geometry))
    thickness_px = np.linalg.norm(quads[:, 3] - quads[:, 0], axis=1)
    assert np.allclose(thickness_px, mpr.MAX_LINE_MM / 0.5)
    assert np.all(code == classes.SAFE)


def test_line_thickness_follows_the_cluster_weight():
    geometry = whole_sphere_area(12.0)
    # a second, smaller cluster: halve the weight by doubling the largest cluster's recorded volume
    geometry = area.AreaSafety(geometry.base_world, geometry.normals_world, geometry.extrusion_mm, geometry.faces,
                               geometry.distance_mm, np.where(geometry.base_world[:, 0] > 0, 1, 0),
                               np.array([2.0, 1.0]) * geometry.cluster_volumes_mm3[0], "", geometry.ellipsoid)
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 60.0, 0.5)["axial"]
    segments, faces = mpr.contour_segments(axial, geometry)
    quads, code = mpr.line_quads(axial, geometry, segments, faces)
    thickness_mm = np.linalg.norm(quads[:, 3] - quads[:, 0], axis=1) * 0.5
    side = segments.mean(axis=1)[:, 0]
    assert np.allclose(thickness_mm[side < -1.0], 10.0)
    assert np.allclose(thickness_mm[side > 1.0], 5.0)
    assert np.all(code[side > 1.0] == classes.MEDIUM)  # 50 % of the largest leeway


def test_the_thick_lines_point_away_from_the_target():
    geometry = whole_sphere_area(12.0)
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 60.0, 0.5)["axial"]
    quads, _ = mpr.line_quads(axial, geometry, *mpr.contour_segments(axial, geometry))
    centre = np.array([(axial.width - 1) / 2.0, (axial.height - 1) / 2.0])
    assert np.all(np.linalg.norm(quads[:, 3] - centre, axis=1) > np.linalg.norm(quads[:, 0] - centre, axis=1))


def test_unsafe_faces_are_drawn_one_pixel_wide_in_the_unsafe_colour():
    target = ball_target((0, 0, 0), 5.0)
    shape = (61, 61, 61)
    m = grid(shape, 1.0)
    blocker = access.blocker_from_mask(centres(shape, m)[..., 0] >= 9.0, 3, world_from_voxel=m)
    field = access.blocking_field([blocker], (np.full(3, -30.0), np.full(3, 30.0)), margin_mm=0.0)
    geometry = area.area_safety(target, area.blocking_criterion(field, 0.5, target), 12.0)
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 60.0, 0.5)["axial"]
    segments, faces = mpr.contour_segments(axial, geometry)
    quads, code = mpr.line_quads(axial, geometry, segments, faces)
    unsafe = ~geometry.safe[geometry.faces[faces]].all(axis=1)
    assert unsafe.any()
    assert np.allclose(np.linalg.norm(quads[unsafe, 3] - quads[unsafe, 0], axis=1), 1.0)
    assert np.all(code[unsafe] == classes.UNSAFE)


def test_the_oblique_plane_contains_the_needle_with_the_entry_up():
    entry, target = np.array([30.0, -40.0, 25.0]), np.array([1.0, 2.0, -3.0])
    p = mpr.trajectory_plane(entry, target, 120.0, 0.5)
    assert abs((entry - p.centre_world) @ p.normal) < 1e-9
    (col, row), = p.pixel_of(entry[None, :])
    assert row < p.height / 2 and abs(col - (p.width - 1) / 2) < 1e-6


def test_the_oblique_plane_of_a_safe_area_contains_its_main_axis():
    target = ball_target((0, 0, 0), 5.0)
    shape = (61, 61, 61)
    m = grid(shape, 1.0)
    blocker = access.blocker_from_mask(centres(shape, m)[..., 0] >= 9.0, 3, world_from_voxel=m)
    field = access.blocking_field([blocker], (np.full(3, -30.0), np.full(3, 30.0)), margin_mm=0.0)
    geometry = area.area_safety(target, area.blocking_criterion(field, 0.5, target), 12.0)
    p = mpr.area_plane(geometry, 0, 60.0, 0.5)
    assert p.up[0] < -0.9  # the safe area faces -x, away from the wall at x = 9


def test_a_slice_is_written_as_a_png(tmp_path):
    axial = mpr.standard_planes((0.0, 0.0, 0.0), 30.0, 0.5)["axial"]
    rgb = mpr.render_slice(axial, mpr.Layers(safety=svv_half_space(), area=whole_sphere_area(8.0)))
    mpr.write_slice(tmp_path / "axial.png", rgb)
    from glvol.imageio import read_png

    back = read_png(tmp_path / "axial.png")
    assert back.shape[:2] == (60, 60) and np.abs(back[..., :3] - rgb).max() <= 1.0 / 255 + 1e-9
