"""Simulated X-rays of the bead target: distortion, geometry, ground truth, files (no GL: the target in air)."""
import json

import numpy as np
import pytest

from glvol.carm.distortion import Distortion
from glvol.carm.simulate import DEFAULT_DISTORTION, ViewSpec, XraySimulator, random_specs, read_truth, write_view
from glvol.drr.carm import CArm
from glvol.errors import ValidationError
from glvol.imageio import read_exr, read_png

#: A 4.5" image-intensifier zoom: 128² pixels of 0.9 mm would blur the beads to 1.7 px; 160² of 0.45 mm keeps
#: 3.5 px radii at a small cost.
CARM = CArm((160, 160), (0.45, 0.45), 1000.0, 750.0)


@pytest.fixture(scope="module")
def simulator():
    return XraySimulator(None, carm=CARM, distortion=DEFAULT_DISTORTION, supersampling=2, blur_px=0.0)


def test_distortion_round_trips_and_is_opencvs_model():
    import cv2

    d = Distortion(40.0, 300.0, 0.05, -0.04, 100.0)  # 160² of 0.45 mm reach only r = 0.05: large coefficients
    rng = np.random.default_rng(0)
    ideal = rng.uniform(0, 160, (200, 2))
    moved = d.distort_points(ideal, CARM)
    assert np.abs(moved - ideal).max() > 5.0  # it does something
    assert np.abs(d.undistort_points(moved, CARM) - ideal).max() < 1e-8
    # cv2.projectPoints of source-frame points with K = carm.intrinsics() gives the same distorted points
    xyz = np.column_stack([(ideal - CARM.principal_point_px) / CARM.intrinsics()[0, 0] * 700.0, np.full(200, 700.0)])
    projected, _ = cv2.projectPoints(xyz, np.zeros(3), np.zeros(3), CARM.intrinsics(), d.coefficients)
    assert np.abs(projected.reshape(-1, 2) - moved).max() < 1e-9
    assert Distortion.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    assert Distortion.from_coefficients(d.coefficients) == d
    with pytest.raises(ValidationError, match="4 or 5|k1, k2, p1, p2"):
        Distortion.from_coefficients([1.0, 2.0, 3.0])
    with pytest.raises(ValidationError, match="unknown key"):
        Distortion.from_dict({"k1": 1.0, "k4": 2.0})


def test_undistort_image_puts_a_distorted_point_where_the_pinhole_shows_it():
    d = Distortion(40.0, 0.0, 0.05, 0.0)
    ideal = np.array([[130.2, 35.7]])
    seen = d.distort_points(ideal, CARM)[0]
    jj, ii = np.mgrid[0:160, 0:160]
    blob = np.exp(-((ii + 0.5 - seen[0]) ** 2 + (jj + 0.5 - seen[1]) ** 2) / (2 * 2.0 ** 2))
    out = d.undistort_image(blob, CARM)
    w = out * (out > 0.05)
    centre = np.array([(w * (ii + 0.5)).sum(), (w * (jj + 0.5)).sum()]) / w.sum()
    assert np.linalg.norm(centre - ideal[0]) < 0.05  # bilinear resampling of a smooth blob
    assert np.linalg.norm(seen - ideal[0]) > 1.0


def test_noise_free_beads_appear_where_the_ground_truth_says(simulator):
    view = simulator.simulate(ViewSpec(12.0, -8.0, 3.0, (0.0, 0.0, 0.0)), noise=False)
    b = view.beads
    assert b["visible"].sum() >= 15
    plate = np.median(view.line_integral[view.field_mask])  # the acrylic slab: one value, the beads above it
    excess = np.where(view.field_mask, view.line_integral - plate, 0.0)
    jj, ii = np.mgrid[0:160, 0:160]
    errors = []
    for (u, v), r in zip(b["image_px"][b["visible"]], b["radius_px"][b["visible"]]):
        near = ((ii + 0.5 - u) ** 2 + (jj + 0.5 - v) ** 2 <= (1.6 * r) ** 2) & (excess > 0.01)
        w = excess * near
        errors.append(np.hypot((w * (ii + 0.5)).sum() / w.sum() - u, (w * (jj + 0.5)).sum() / w.sum() - v))
    # a projected ball's intensity centroid is its centre's image to second order in (R / depth) and in the
    # distortion's curvature; the pixel integration (2 x 2 samples) leaves a few hundredths of a pixel
    assert np.max(errors) < 0.06
    expected = (simulator.target.bead_radius_mm * CARM.intrinsics()[0, 0]
                / (view.source_from_target @ np.append(simulator.target.beads_mm()[b["index"][0]], 1))[2])
    assert b["radius_px"][0] == pytest.approx(expected)


def test_the_view_is_the_one_the_spec_describes(simulator):
    spec = ViewSpec(20.0, 10.0, 0.0, (5.0, -10.0, 30.0))
    carm = simulator.carm_for(spec)
    assert np.allclose(carm.isocentre_world, spec.isocentre_mm, atol=1e-9)
    beam_target = np.linalg.inv(simulator.world_from_target)[:3, :3] @ carm.principal_axis_world
    tilt = np.degrees(np.arccos(beam_target[2]))  # from the plate normal: both angles together
    assert tilt == pytest.approx(np.degrees(np.arccos(np.cos(np.radians(20)) * np.cos(np.radians(10)))), abs=1e-9)
    straight = simulator.carm_for(ViewSpec())
    assert np.allclose(straight.principal_axis_world, [0.0, 1.0, 0.0])  # posterior to anterior: tube below


def test_random_specs_cover_the_thesis_range_and_repeat_with_their_seed():
    specs = random_specs(40, seed=3)
    lateral = [s.lateral_deg for s in specs]
    assert max(np.abs(lateral)) <= 30 and max(np.abs([s.craniocaudal_deg for s in specs])) <= 20
    assert max(lateral) > 20 and min(lateral) < -20
    assert any(s.probe for s in specs) and any(s.needle for s in specs) and any(s.field_fraction < 1 for s in specs)
    again = random_specs(40, seed=3)
    assert [s.to_dict() for s in specs] == [s.to_dict() for s in again]


def test_write_view_writes_image_preview_and_truth_together(simulator, tmp_path):
    view = simulator.simulate(ViewSpec(i0=2000.0, seed=5))
    exr, png, truth_path = write_view(view, tmp_path / "v")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.exr", "v.json", "v.png"]  # no temporary files left
    img = read_exr(exr)
    assert np.allclose(img[..., 0], view.image.astype(np.float32)) and np.all(img[..., 3] == 1)
    truth = read_truth(truth_path)
    assert np.allclose(read_png(png) * truth["image"]["png_scale"], np.clip(view.image, 0, truth["image"]["png_scale"]),
                       atol=truth["image"]["png_scale"] / 65535)
    assert np.allclose(truth["carm"].world_from_carm, view.carm.world_from_carm)
    assert truth["distortion"] == view.distortion
    assert truth["beads"]["index"] == view.beads["index"].tolist()
    assert truth["visible_beads"] == int(view.beads["visible"].sum())
    with pytest.raises(Exception):
        write_view(view, tmp_path / "v.exr" / "x")  # a file as the folder: nothing written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.exr", "v.json", "v.png"]


def test_simulator_and_specs_validate_their_inputs(simulator):
    with pytest.raises(ValidationError, match="field_fraction"):
        ViewSpec(field_fraction=0.0)
    with pytest.raises(ValidationError, match="lateral_deg"):
        ViewSpec(lateral_deg=90.0)
    with pytest.raises(ValidationError, match="supersampling"):
        XraySimulator(None, carm=CARM, supersampling=0)
    with pytest.raises(ValidationError, match="between the source and the detector"):
        simulator.carm_for(ViewSpec(isocentre_mm=(0.0, 2000.0, 0.0)))


@pytest.mark.parametrize("lateral, craniocaudal", [(0.0, 0.0), (25.0, 0.0), (-30.0, 0.0), (0.0, 18.0), (0.0, -20.0)])
def test_single_axis_views_are_glvols_carm_orientation_from_below(simulator, lateral, craniocaudal):
    # glvol.drr.carm.carm_orientation is the AP view (source anterior) turned about the long axis (primary, the
    # outer rotation), then about x (secondary); the plate is seen PA, tube below the table, lines along u:
    # carm_orientation(180 + lateral, -craniocaudal) with the detector turned by -90°. (With both angles the
    # rotation order differs: here craniocaudal is the outer one, target_view's order.)
    from glvol.drr.carm import carm_orientation
    from glvol.scene.transform import rotation

    w = simulator.carm_for(ViewSpec(lateral, craniocaudal, 0.0, (0.0, 0.0, 0.0))).world_from_carm
    expected = carm_orientation(180.0 + lateral, -craniocaudal) @ rotation((0, 0, 1), -90.0)
    assert np.abs(w[:3, :3] - expected[:3, :3]).max() < 1e-12
