"""The 3D path-safety view (thesis 6.2.4, Fig. 6.1a) as a ``glvol render`` scene file, and the
``glvol access`` view commands end to end (path-safety -> area-safety -> trajectory -> mpr -> view,
with --phases for respiration) on a synthetic label map, with their one-line errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

import glvol
from cli.main import main
from glvol import access, io
from glvol.access import classes, palette, view
from glvol.imageio import read_png
from glvol.scene import Volume

from access_cases import ball, grid


def error_line(stderr: str) -> str:
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert len(lines) == 1, f"expected one error line, got: {stderr!r}"
    assert lines[0].startswith("glvol: error: ")
    return lines[0]


def run(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr()


# ---- the transfer function and the scene file ------------------------------------------------


@pytest.mark.parametrize("preset", ["traffic", "blue_yellow"])
def test_the_safety_transfer_function_paints_each_svv_class_in_its_colour(preset):
    tf = glvol.scene.TransferFunction(palette.transfer_points(access.KINDS["svv"], preset, (0.3, 0.2, 0.1)))
    colours = palette.class_colours(preset)
    for value, code, alpha in ((95.0, classes.SAFE, 0.3), (70.0, classes.MEDIUM, 0.2), (20.0, classes.UNSAFE, 0.1)):
        rgba = [np.interp(value, tf.points[:, 0], tf.points[:, c]) for c in range(1, 5)]
        assert np.allclose(rgba, [*colours[code], alpha]), value
    assert np.interp(-1.0, tf.points[:, 0], tf.points[:, 4]) == 0.0  # outside the ROI: transparent


def test_a_blocking_kind_paints_low_values_safe():
    points = palette.transfer_points(access.KINDS["bvv"], "traffic", (0.3, 0.2, 0.1), safe=10.0, unsafe=50.0)
    safe, _, unsafe = palette.class_colours("traffic")
    assert np.allclose([np.interp(5.0, points[:, 0], points[:, c]) for c in (1, 2, 3)], safe)
    assert np.allclose([np.interp(80.0, points[:, 0], points[:, c]) for c in (1, 2, 3)], unsafe)


@pytest.fixture(scope="module")
def view_files(tmp_path_factory):
    """A path-safety volume (SVV 100 where x < 0, 0 beyond), a CT and an area-safety PLY as files."""
    folder = tmp_path_factory.mktemp("view")
    g = access.output_grid((0.0, 0.0, 0.0), 12.0, 1.0)
    x = g.points_world().reshape(*g.shape, 3)
    svv = access.PathSafety(access.KINDS["svv"], np.where(g.in_roi(), np.where(x[..., 0] < 0, 100.0, 0.0), np.nan), g)
    io.save_volume(svv.as_volume(-1.0, patient_frame="RAS"), folder / "svv.nii.gz")
    io.save_volume(view.view_volume(svv), folder / "svv_view.nii.gz")
    m = grid((30, 30, 30), 1.0)
    io.save_volume(Volume(np.full((30, 30, 30), -900, np.int16), object_from_voxel=m, patient_frame="RAS"),
                   folder / "ct.nii.gz")
    from access_cases import ball_target
    from glvol.access import area

    target = ball_target((0, 0, 0), 3.0)
    field = access.blocking_field([], (np.full(3, -20.0), np.full(3, 20.0)))
    area.area_safety(target, area.blocking_criterion(field, target=target, spacing_mm=1.5), 4.0).save_ply(
        folder / "area.ply")
    return folder


def test_the_scene_file_has_an_emission_only_safety_leaf_over_the_ct_and_a_translucent_area_mesh(view_files):
    path = view.write_scene(view_files / "view.toml", safety_path=view_files / "svv.nii.gz",
                            kind=access.KINDS["svv"], centre_world=(0, 0, 0), ct_path=view_files / "ct.nii.gz",
                            area_path=view_files / "area.ply", width=48, height=48)
    scene = glvol.load_scene(path).scene
    leaves = {leaf.name: leaf for leaf in scene.leaves()}
    assert leaves["safety"].emission_only and leaves["safety"].shading is None
    assert leaves["bone"].shading is not None
    assert 0.0 < leaves["area"].material.surface.opacity < 1.0
    assert leaves["area"].boundary.triangle_count > 0


def test_the_rendered_view_shows_the_safe_half_in_the_safe_colour(glctx, view_files):
    path = view.write_scene(view_files / "safe_only.toml", safety_path=view_files / "svv_view.nii.gz",
                            roi_radius_mm=12.0, kind=access.KINDS["svv"], centre_world=(0, 0, 0),
                            opacity=(0.5, 0.5, 0.0), view_radius_mm=15.0, width=48, height=48)
    view.render_scene(path, view_files / "safe_only.png")
    rgb = read_png(view_files / "safe_only.png")[..., :3]
    # seen from the front (+y), patient right (+x) is on the image's left: the safe half (x < 0) on the right
    left, right = rgb[18:30, 8:20].mean(axis=(0, 1)), rgb[24, 30]
    assert np.allclose(right, palette.class_colours("traffic")[classes.SAFE], atol=0.03)
    assert np.all(left < 0.02)  # unsafe at opacity 0: nothing


def label_map(folder) -> Volume:
    """A 1 mm label map: a ball of label 2 (r 3 mm) at (-6, 0, 0) and a box of label 3 at +x."""
    shape = (30, 30, 30)
    m = grid(shape, 1.0)
    labels = np.zeros(shape, dtype=np.uint8)
    labels[ball(shape, m, (-6.0, 0, 0), 3.0)] = 2
    labels[20:24, 12:18, 12:18] = 3
    return Volume(labels, object_from_voxel=m, name="labels", patient_frame="RAS")


def test_a_label_mesh_is_the_closed_surface_of_its_label():
    from glvol.scene.mesh import Mesh, signed_volume

    mesh = view.label_mesh(label_map(None), 2)
    Mesh(mesh.vertices, mesh.faces, name="ball")  # refuses a surface that is not closed and 2-manifold
    centre = mesh.vertices.mean(axis=0)
    np.testing.assert_allclose(centre, (-6.0, 0, 0), atol=0.1)
    radius = np.linalg.norm(mesh.vertices - (-6.0, 0, 0), axis=1)
    assert radius.min() > 2.0 and radius.max() < 4.0
    assert abs(signed_volume(mesh.vertices, mesh.faces)) == pytest.approx(4 / 3 * np.pi * 27, rel=0.2)


def test_a_label_mesh_cropped_to_the_view_closes_at_the_crop():
    from glvol.scene.mesh import Mesh

    mesh = view.label_mesh(label_map(None), 2, around=((-8.0, 0, 0), 2.0))  # a cube x in [-10, -6]
    Mesh(mesh.vertices, mesh.faces, name="cut ball")
    # the ball reaches x = -3; the crop keeps whole voxels up to one beyond the cube (x = -5)
    assert mesh.vertices[:, 0].max() <= -4.5 and mesh.vertices[:, 0].min() < -8.5


def test_a_label_absent_from_the_map_is_refused():
    from glvol.errors import AccessError

    with pytest.raises(AccessError, match="label 7 of 'labels' has no voxel"):
        view.label_mesh(label_map(None), 7)


@pytest.fixture(scope="module")
def label_scene(tmp_path_factory):
    """A scene with the safety volume of ``view_files``' kind, the label map's two labels as meshes."""
    folder = tmp_path_factory.mktemp("labels")
    g = access.output_grid((0.0, 0.0, 0.0), 12.0, 1.0)
    svv = access.PathSafety(access.KINDS["svv"], np.where(g.in_roi(), 100.0, np.nan), g)
    io.save_volume(view.view_volume(svv), folder / "svv.nii.gz")
    meshes = view.write_label_meshes(folder, label_map(None), {"ball": 2, "box": 3})
    common = dict(safety_path=folder / "svv.nii.gz", roi_radius_mm=12.0, kind=access.KINDS["svv"],
                  centre_world=(0, 0, 0), opacity=(0.0, 0.0, 0.0), view_radius_mm=15.0, width=48, height=48)
    with_labels = view.write_scene(folder / "labels.toml", label_meshes=meshes, label_opacity=0.6, **common)
    without = view.write_scene(folder / "plain.toml", **common)
    return folder, meshes, with_labels, without


def test_the_scene_holds_each_label_mesh_as_a_translucent_material_leaf(label_scene):
    folder, meshes, path, _ = label_scene
    assert [m.path.name for m in meshes] == ["label_ball.ply", "label_box.ply"]
    leaves = {leaf.name: leaf for leaf in glvol.load_scene(path).scene.leaves()}
    for m in meshes:
        leaf = leaves[m.name]
        assert leaf.material.surface.opacity == pytest.approx(0.6)
        assert np.allclose(leaf.material.surface.color, m.colour)
        assert leaf.boundary.triangle_count > 0
    assert leaves["safety"].emission_only


def test_the_rendered_view_shows_the_label_meshes_where_their_labels_lie(glctx, label_scene):
    folder, meshes, with_labels, without = label_scene
    view.render_scene(with_labels, folder / "labels.png")
    view.render_scene(without, folder / "plain.png")
    a, b = read_png(folder / "labels.png")[..., :3], read_png(folder / "plain.png")[..., :3]
    assert np.all(b < 0.02)  # every safety class at opacity 0: an empty view
    # seen from the front (+y), patient right (+x) on the image's left: the ball (x = -6) right of the
    # centre (1.6 px per mm), the box (x = 20...23 mm of the grid, i.e. +5.5 ... +8.5) left of it
    ball_px, box_px = a[24, 24 + 10], a[24, 24 - 11]
    assert ball_px.max() > 0.1 and box_px.max() > 0.1
    assert np.argmax(ball_px) == np.argmax(meshes[0].colour)
    assert np.all(a[2, 2] < 0.02) and np.all(a[24, 24] < 0.02)  # nothing between the two


def test_view_draws_label_meshes_from_the_command_line(case_dir, capsys):
    out = case_dir / "view_labels"
    rc, cap = run(["access", "view", "--path-safety", str(case_dir / "ps"), "--labels",
                   str(case_dir / "labels.nii.gz"), "--label-meshes", "2,3", "--no-render", "-o", str(out)], capsys)
    assert rc == 0, cap.err
    leaves = {leaf.name for leaf in glvol.load_scene(out / "view.toml").scene.leaves()}
    assert {"label_label2", "label_label3", "safety"} <= leaves
    assert (out / "label_label2.ply").is_file() and (out / "label_label3.ply").is_file()


def test_the_view_volume_holds_the_nearest_roi_value_outside_the_roi():
    g = access.output_grid((0.0, 0.0, 0.0), 5.0, 1.0)
    x = g.points_world().reshape(*g.shape, 3)
    svv = access.PathSafety(access.KINDS["svv"], np.where(g.in_roi(), 50.0 + x[..., 0], np.nan), g)
    data = view.view_volume(svv).data
    assert np.array_equal(data[g.in_roi()], svv.values[g.in_roi()].astype(np.float32))
    assert data[0, 5, 5] == pytest.approx(50.0 - 5.0) and data[10, 5, 5] == pytest.approx(50.0 + 5.0)
    assert data.min() >= 45.0  # no fill value a trilinear sample could blend with


# ---- the command line, end to end -------------------------------------------------------------


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    """A 1 mm label map: organ 1 (safe) holding target 4, vessel 2 (level 2) at +x, bone 3 (impassable)
    at -x; its level table; a CT; and glvol access path-safety's output on a 1.5 mm grid (r = 12 mm)."""
    folder = tmp_path_factory.mktemp("case")
    shape = (40, 36, 36)
    m = grid(shape, 1.0)
    labels = np.zeros(shape, dtype=np.uint8)
    labels[ball(shape, m, (0, 0, 0), 12.0)] = 1
    labels[ball(shape, m, (7.0, 0, 0), 2.5)] = 2
    labels[ball(shape, m, (-7.0, 3.0, 0), 2.0)] = 3
    labels[ball(shape, m, (0, 0, 0), 2.5)] = 4
    io.save_volume(Volume(labels, object_from_voxel=m, name="labels", patient_frame="RAS"), folder / "labels.nii.gz")
    ct = np.where(labels == 3, 800, np.where(labels > 0, 40, -900)).astype(np.int16)
    io.save_volume(Volume(ct, object_from_voxel=m, name="ct", patient_frame="RAS"), folder / "ct.nii.gz")
    (folder / "levels.toml").write_text("levels = 4\n[labels]\n1 = 0\n2 = 2\n3 = 3\n4 = 0\n")
    rc = main(["access", "path-safety", *inputs(folder), "--kinds", "svv", "--roi-radius", "12", "--spacing", "1.5",
               "--margin", "2", "-o", str(folder / "ps")])
    assert rc == 0
    return folder


def inputs(folder) -> list:
    return ["--labels", str(folder / "labels.nii.gz"), "--level-table", str(folder / "levels.toml"),
            "--target-label", "4"]


def test_area_safety_from_the_path_safety_folder_writes_a_ply_and_a_summary(glctx, case_dir, capsys):
    out = case_dir / "area"
    rc, cap = run(["access", "area-safety", *inputs(case_dir), "--path-safety", str(case_dir / "ps"), "-o", str(out)],
                  capsys)
    assert rc == 0, cap.err
    summary = json.loads((out / "area_safety.json").read_text())
    geometry = access.area.load_area_safety(out / "area_safety.ply")
    assert summary["criterion"] == "svv < 90" and summary["vertices"] == len(geometry.cluster)
    assert summary["clusters"] == len(geometry.cluster_volumes_mm3) >= 1
    assert np.allclose(summary["cluster_volumes_mm3"], geometry.cluster_volumes_mm3, rtol=1e-6)


def test_area_safety_by_the_blocking_value_keeps_away_from_both_blockers(case_dir, capsys):
    out = case_dir / "area_b"
    rc, cap = run(["access", "area-safety", *inputs(case_dir), "--blocking", "0.1", "--distance", "8", "--margin",
                   "0", "-o", str(out)], capsys)
    assert rc == 0, cap.err
    geometry = access.area.load_area_safety(out / "area_safety.ply")
    towards_vessel = geometry.normals_world @ np.array([1.0, 0.0, 0.0]) > 0.99
    assert not geometry.safe[towards_vessel].any()
    assert geometry.safe[geometry.normals_world @ np.array([0.0, 0.0, 1.0]) > 0.99].all()  # nothing above


def test_trajectory_scores_a_needle_from_the_files(glctx, case_dir, capsys):
    run(["access", "area-safety", *inputs(case_dir), "--path-safety", str(case_dir / "ps"), "-o",
         str(case_dir / "area")], capsys)
    rc, cap = run(["access", "trajectory", "--path-safety", str(case_dir / "ps"), "--area",
                   str(case_dir / "area" / "area_safety.ply"), "--entry=0,0,10", "--target", "0,0,0"], capsys)
    assert rc == 0, cap.err
    score = json.loads(cap.out)
    ps = access.files.load_path_safety(case_dir / "ps")
    assert score["path_safety"]["svv"] == pytest.approx(access.trajectory.value_at(ps["svv"], (0, 0, 10)))
    assert 0.0 <= score["area_safety_percent"] <= 100.0


def test_mpr_writes_the_four_planes(glctx, case_dir, capsys):
    run(["access", "area-safety", *inputs(case_dir), "--path-safety", str(case_dir / "ps"), "-o",
         str(case_dir / "area")], capsys)
    out = case_dir / "mpr"
    rc, cap = run(["access", "mpr", "--path-safety", str(case_dir / "ps"), "--area",
                   str(case_dir / "area" / "area_safety.ply"), "--ct", str(case_dir / "ct.nii.gz"), "--labels",
                   str(case_dir / "labels.nii.gz"), "--entry=0,-8,6", "--target", "0,0,0", "--size", "30",
                   "--pixel", "0.5", "--preset", "blue_yellow", "-o", str(out)], capsys)
    assert rc == 0, cap.err
    assert sorted(p.name for p in out.iterdir()) == ["axial.png", "coronal.png", "oblique.png", "sagittal.png"]
    assert read_png(out / "axial.png").shape[:2] == (60, 60)


def test_view_writes_a_scene_file_glvol_render_reads_with_the_roi_sphere_as_the_safety_leafs_boundary(case_dir,
                                                                                                      capsys):
    out = case_dir / "view"
    rc, cap = run(["access", "view", "--path-safety", str(case_dir / "ps"), "--ct", str(case_dir / "ct.nii.gz"),
                   "--no-render", "-o", str(out)], capsys)
    assert rc == 0, cap.err
    scene = glvol.load_scene(out / "view.toml").scene
    (safety,) = [leaf for leaf in scene.leaves() if leaf.emission_only]
    assert safety.name == "safety" and np.allclose(np.linalg.norm(safety.boundary.vertices, axis=1), 12.0)
    assert sorted(p.name for p in out.iterdir()) == ["safety.nii.gz", "view.toml"]


def test_path_safety_over_breathing_phases_is_never_safer_than_at_rest(glctx, case_dir, capsys):
    out = case_dir / "breathing"
    rc, cap = run(["access", "path-safety", *inputs(case_dir), "--kinds", "svv", "--roi-radius", "8", "--spacing",
                   "2", "--margin", "2", "--phases", "3", "--amplitude", "3", "-o", str(out)], capsys)
    assert rc == 0, cap.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["respiration"]["phases"] == 3 and len(summary["respiration"]["per_phase"]) == 3
    assert 0 <= summary["respiration"]["roi_voxels_without_value"] < summary["grid"]["roi_voxels"]
    rest = main(["access", "path-safety", *inputs(case_dir), "--kinds", "svv", "--roi-radius", "8", "--spacing", "2",
                 "--margin", "2", "-o", str(case_dir / "rest")])
    assert rest == 0
    both = np.isfinite(access.files.load_path_safety(out)["svv"].values)
    combined = access.files.load_path_safety(out)["svv"].values[both]
    at_rest = access.files.load_path_safety(case_dir / "rest")["svv"].values[both]
    assert np.all(combined <= at_rest + 1e-4)


@pytest.mark.parametrize("argv, message", [
    (["trajectory", "--entry=40,0,0", "--target", "0,0,0"], "outside the path-safety grid"),
    (["trajectory", "--entry=0,0,10", "--target", "0,9,0", "--area", "AREA"], "outside the target's ellipsoid"),
    (["mpr", "-o", "OUT", "--entry=1,2,3"], "--entry and --target give the needle together"),
    (["area-safety", "-o", "OUT", "--labels", "LABELS", "--level-table", "LEVELS", "--target-label", "4"],
     "give one safety criterion"),
    (["area-safety", "-o", "OUT", "--labels", "LABELS", "--level-table", "LEVELS", "--target-label", "9",
      "--blocking", "0.1"], "is empty: no voxel carries label 9"),
    (["view", "-o", "OUT", "--kind", "bvv"], "no bvv volume"),
    (["view", "-o", "OUT", "--label-meshes", "2"], "--labels and --label-meshes go together"),
    (["view", "-o", "OUT", "--labels", "LABELS", "--label-meshes", "vessel"], "'vessel' is not a structure"),
    (["view", "-o", "OUT", "--labels", "LABELS", "--label-meshes", "2,9"], "label 9 of"),
    (["area-safety", "-o", "OUT", "--labels", "LABELS", "--level-table", "LEVELS", "--target-label", "2",
      "--path-safety", "PS"], "computed for a target centred 7.0 mm away"),
])
def test_bad_view_arguments_are_one_line_errors(glctx, case_dir, capsys, tmp_path, argv, message):
    run(["access", "area-safety", *inputs(case_dir), "--path-safety", str(case_dir / "ps"), "-o",
         str(case_dir / "area")], capsys)
    swap = {"OUT": str(tmp_path / "out"), "LABELS": str(case_dir / "labels.nii.gz"),
            "LEVELS": str(case_dir / "levels.toml"), "AREA": str(case_dir / "area" / "area_safety.ply"),
            "PS": str(case_dir / "ps")}
    argv = [swap.get(a, a) for a in argv]
    if argv[0] in ("trajectory", "mpr", "view"):
        argv += ["--path-safety", str(case_dir / "ps")]
    rc, cap = run(["access", *argv], capsys)
    assert rc == 2
    assert message in error_line(cap.err)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_nan_in_a_path_safety_map_is_a_one_line_error(case_dir, capsys, tmp_path):
    import shutil

    import nibabel

    bad = tmp_path / "ps"
    shutil.copytree(case_dir / "ps", bad)
    image = nibabel.load(bad / "svv.nii.gz")
    data = np.asarray(image.dataobj, dtype=np.float32).copy()
    data[tuple(np.asarray(data.shape) // 2)] = np.nan
    nibabel.save(nibabel.Nifti1Image(data, image.affine, image.header), bad / "svv.nii.gz")
    rc, cap = run(["access", "trajectory", "--path-safety", str(bad), "--entry=0,0,10", "--target", "0,0,0"], capsys)
    assert rc == 2 and "1 NaN/Inf voxels" in error_line(cap.err)


def test_area_safety_refuses_a_level_table_naming_a_missing_label_and_a_target_outside_every_grid(case_dir, capsys,
                                                                                                  tmp_path):
    bad_table = tmp_path / "levels.toml"
    bad_table.write_text("levels = 4\n[labels]\n1 = 0\n2 = 2\n9 = 3\n")
    rc, cap = run(["access", "area-safety", "--labels", str(case_dir / "labels.nii.gz"), "--level-table",
                   str(bad_table), "--target-label", "4", "--blocking", "0.1", "-o", str(tmp_path / "a")], capsys)
    assert rc == 2 and "label 9" in error_line(cap.err) and "does not occur" in error_line(cap.err)
    far = grid((9, 9, 9), 1.0, centre=(500.0, 0.0, 0.0))
    mask = np.zeros((9, 9, 9), np.uint8)
    mask[3:6, 3:6, 3:6] = 1
    io.save_volume(Volume(mask, object_from_voxel=far, patient_frame="RAS"), tmp_path / "far.nii.gz")
    rc, cap = run(["access", "area-safety", "--labels", str(case_dir / "labels.nii.gz"), "--level-table",
                   str(case_dir / "levels.toml"), "--target-mask", str(tmp_path / "far.nii.gz"), "--blocking", "0.1",
                   "-o", str(tmp_path / "b")], capsys)
    assert rc == 2 and "lies outside every blocking grid" in error_line(cap.err)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
