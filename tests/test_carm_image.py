"""From a simulated X-ray of the target below the pelvis phantom to the C-arm pose (thesis 7.1–7.2).

The images: glvol's DRR of the pelvis phantom plus the plate, its beads and the instruments
(glvol.carm.simulate), 256² pixels of 0.45 mm (a 4.5" image-intensifier zoom: ≈ 75 mm of the plate,
30–50 beads), image-intensifier distortion, Poisson noise at I0 = 5·10³–10⁴ photons per pixel.
"""
import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from glvol.carm import image_pose
from glvol.carm.detect import detect_beads, expected_bead_radius_px
from glvol.carm.image_pose import pose_from_image
from glvol.carm.instruments import Needle, Probe
from glvol.carm.simulate import ViewSpec, XraySimulator
from glvol.drr.carm import CArm
from glvol.errors import TargetDecodeError, TargetPoseError, ValidationError
from glvol.scene.transform import translation

CARM = CArm((256, 256), (0.45, 0.45), 1000.0, 750.0)

VIEWS = {
    "straight": ViewSpec(3.0, -4.0, 2.0, (5.0, 0.0, 10.0), i0=1e4, seed=1),
    "lateral_probe": ViewSpec(25.0, 8.0, -3.0, (0.0, 10.0, -15.0), i0=5e3, seed=2,
                              probe=Probe(translation((20.0, -55.0, -30.0)), (20.0, 20.0, 60.0))),
    "cranial_needle": ViewSpec(-15.0, -18.0, 4.0, (-10.0, -5.0, 20.0), i0=5e3, seed=3,
                               needle=Needle((-40.0, -20.0, -60.0), (30.0, 10.0, 80.0))),
    "collimated": ViewSpec(-28.0, 12.0, 0.0, (10.0, 0.0, 0.0), field_fraction=0.85, i0=1e4, seed=4),
}


@pytest.fixture(scope="module")
def simulator(glctx):
    from glvol.phantoms import pelvis_ct

    sim = XraySimulator(pelvis_ct(), carm=CARM, supersampling=2, glctx=glctx)
    yield sim
    sim.release()


@pytest.fixture(scope="module")
def views(simulator):
    return {name: simulator.simulate(spec) for name, spec in VIEWS.items()}


def _rotation_deg(a, b):
    r = a[:3, :3] @ b[:3, :3].T
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.mark.parametrize("name", ["straight", "cranial_needle"])
def test_detection_finds_the_simulated_beads_to_a_tenth_of_a_pixel(views, name):
    view = views[name]
    det = detect_beads(view.image, expected_bead_radius_px(CARM, view.target))
    truth = view.beads["image_px"][view.beads["visible"]]
    distance, _ = cKDTree(det.points_px).query(truth)
    found = distance < 1.0
    assert found.mean() >= 0.9  # the rest sit in the band of the field's rim the detector leaves out, or by the needle
    # measured: median 0.06–0.08 px, 95th percentile 0.11–0.16 px (bead radius 3.5 px, SNR ≈ 10 per pixel)
    assert np.median(distance[found]) < 0.15 and np.percentile(distance[found], 95) < 0.35
    to_any_bead, _ = cKDTree(view.beads["image_px"]).query(det.points_px)
    assert np.count_nonzero(to_any_bead > 1.0) == 0  # no false positives


@pytest.mark.parametrize("name", list(VIEWS))
def test_pose_from_image_recovers_the_ground_truth(simulator, views, name):
    view = views[name]
    result = pose_from_image(view.image, CARM, view.target, view.distortion, view.world_from_target)
    # measured: 0.2–0.55 mm, 0.02–0.05° at 30–45 beads over ≈ 75 mm of plate (docs/carm.md for 512² views)
    assert np.linalg.norm(result.carm.source_world - view.carm.source_world) < 1.5
    assert _rotation_deg(result.world_from_carm, view.carm.world_from_carm) < 0.15
    assert result.pose.rms_px < 0.3 and result.pose.inlier_count >= 20 and result.coverage >= 0.9
    assert set(result.times_s) == set(image_pose.STAGES) | {"total"}
    report = result.to_dict()
    assert CArm.from_dict(report["carm"]).world_from_carm.tolist() == result.world_from_carm.tolist()
    assert report["inliers"] == result.pose.inlier_count


def test_the_bead_mask_covers_every_bead_on_the_detector(views):
    view = views["straight"]
    result = pose_from_image(view.image, CARM, view.target, view.distortion, view.world_from_target)
    mask = result.bead_mask()
    jj, ii = np.mgrid[0:256, 0:256]
    for (u, v), r in zip(view.beads["image_px"], view.beads["radius_px"]):
        disc = (ii + 0.5 - u) ** 2 + (jj + 0.5 - v) ** 2 <= r ** 2
        assert mask[disc].all()
    assert mask.mean() < 0.15  # beads, not the image


def test_an_image_without_the_target_is_refused(glctx):
    from glvol.drr import AttenuationVolume, Pose
    from glvol.carm.simulate import table_placement
    from glvol.phantoms import pelvis_ct

    ct = AttenuationVolume.from_hu(pelvis_ct(shape=(32, 32, 32), spacing=8.0))
    away = table_placement(ct, Pose.centred(ct), shift_mm=(800.0, 0.0))  # the plate slid 0.8 m along the table
    sim = XraySimulator(ct, carm=CARM, supersampling=1, glctx=glctx, world_from_target=away)
    try:
        view = sim.simulate(ViewSpec(seed=6))
    finally:
        sim.release()
    assert view.beads["index"].size == 0
    with pytest.raises(TargetDecodeError, match="too few beads: [0-5] detected"):
        pose_from_image(view.image, CARM, view.target, view.distortion)


def test_a_handful_of_beads_is_refused_with_the_reason(simulator):
    view = simulator.simulate(ViewSpec(5.0, 5.0, 0.0, (0.0, 0.0, 0.0), field_fraction=0.3, seed=7))
    assert 2 <= view.beads["visible"].sum() <= 12
    with pytest.raises(TargetDecodeError, match="too few beads|no line pair|too few visible positions|ambiguous"):
        pose_from_image(view.image, CARM, view.target, view.distortion)


def test_a_placement_one_position_off_is_never_reported_as_a_pose(views, monkeypatch):
    view = views["straight"]
    real = image_pose.decode
    monkeypatch.setattr(image_pose, "decode", lambda *a, **k: dataclasses.replace(real(*a, **k),
                                                                                   position=real(*a, **k).position + 1))
    with pytest.raises(TargetPoseError):
        pose_from_image(view.image, CARM, view.target, view.distortion, view.world_from_target)


def test_pose_from_image_validates_its_inputs(views):
    view = views["straight"]
    with pytest.raises(ValidationError, match="does not match the C-arm's detector"):
        pose_from_image(view.image[:100], CARM)
    with pytest.raises(ValidationError, match="carm"):
        pose_from_image(view.image, "carm.json")
    with pytest.raises(ValidationError, match="bead_radius_px"):
        detect_beads(view.image, 0.0)


def test_tvl1_is_a_scale_filter_at_convergence():
    # Chan & Esedoḡlu: a disc of radius R survives TV-L1 when R > 2/λ and vanishes when R < 2/λ, whatever its
    # contrast. detect.py picks λ = 2 / (0.55 r) for beads of radius r.
    import cv2

    r = 3.5
    lam = 2.0 / (0.55 * r)  # 2/λ = 1.93 px
    jj, ii = np.mgrid[0:48, 0:160]
    radii = (1.0, 1.5, 2.5, 3.5)
    img = np.zeros((48, 160))
    for k, rr in enumerate(radii):
        img[(ii - 20 - 40 * k) ** 2 + (jj - 24) ** 2 <= rr * rr] = 150
    u = np.zeros(img.shape, np.uint8)
    cv2.denoise_TVL1([img.astype(np.uint8)], u, lam, 100)
    centre = [int(u[24, 20 + 40 * k]) for k in range(len(radii))]
    assert centre[0] < 10 and centre[1] < 10  # below 2/λ (the grid's discs are a little larger than πR²)
    assert centre[2] > 135 and centre[3] > 135  # above: intact


def test_the_study_records_outcomes_and_errors_against_the_truth(views, simulator):
    from glvol.carm.study import evaluate_view, summarize

    posed = evaluate_view(views["straight"], repeats=2)
    refused = evaluate_view(simulator.simulate(ViewSpec(field_fraction=0.2, seed=8)))
    assert posed["outcome"] == "pose" and posed["wrong_correspondences"] == 0 and posed["source_error_mm"] < 2.5
    assert refused["outcome"] == "refused" and refused["error"] == "decode"
    summary = summarize([posed, refused])
    assert summary["views"] == 2 and summary["poses"] == 1 and summary["success"] == 0.5
    assert sum(summary["refusals"].values()) == 1
    assert set(summary["times_s"]) == set(image_pose.STAGES)


def test_the_registration_gets_an_xray_without_beads_plate_or_clamped_pixels(views, simulator):
    from glvol.carm.registration import bead_free_xray

    view = views["collimated"]  # field: 85 % of the circle
    result = pose_from_image(view.image, CARM, view.target, view.distortion, view.world_from_target)
    image, carm = bead_free_xray(view.image, result, view.distortion, binning=2)
    side = image.shape[0]
    assert image.shape == (side, side) == carm.shape and 2 * side >= int(np.sqrt(2) * 0.85 * 128) - 4
    assert np.allclose(carm.world_from_carm, result.world_from_carm)
    # the cut detector sees what the full one sees there: its pixel (0, 0) is the full one's (c0, r0)
    full = result.carm.binned(2)
    corner = np.array(full.principal_point_px) - np.array(carm.principal_point_px)
    point = np.array([[10.0, 20.0, 0.0]]) @ view.world_from_target[:3, :3].T + view.world_from_target[:3, 3]
    assert np.allclose(full.project(point) - corner, carm.project(point))
    # at the beads' centres the steel is gone: the bead-free image is the anatomy around them
    centres = view.distortion.undistort_points(view.beads["image_px"][view.beads["visible"]], CARM) / 2.0 - corner
    inside = np.all((centres >= 1) & (centres < side - 1), axis=1)
    ij = np.floor(centres[inside]).astype(int)
    undistorted = view.distortion.undistort_image(view.image, CARM)
    binned = undistorted.reshape(128, 2, 128, 2).mean(axis=(1, 3))
    c = np.round(corner).astype(int)
    steel = binned[ij[:, 1] + c[1], ij[:, 0] + c[0]] - image[ij[:, 1], ij[:, 0]]
    assert inside.sum() >= 10 and np.median(steel) > 0.5  # a ball's centre, binned: Δμ 2R ≈ 1.8 over a quarter
    assert image.max() < 9.0  # no clamp value (−ln(0.5 / I0) = 9.9): every pixel saw photons or was inpainted
    # what is left is what the CT's DRR explains: at the true CT pose they correlate
    drr = simulator.renderer.render(carm, simulator.ct_pose).line_integral
    assert np.corrcoef(drr.ravel(), image.ravel())[0, 1] > 0.9


def test_the_inpainted_pixels_are_refilled_from_the_drr_in_the_xrays_own_scale():
    from glvol.carm.registration import refill_holes

    rng = np.random.default_rng(0)
    drr = rng.uniform(0.0, 5.0, (32, 32))
    xray = 0.8 * drr + 1.5 + rng.normal(0.0, 0.01, drr.shape)
    holes = np.zeros(drr.shape, bool)
    holes[8:16, 4:20] = True
    inpainted = np.where(holes, 0.0, xray)  # whatever the inpainting left there
    filled = refill_holes(inpainted, holes, drr)
    assert np.array_equal(filled[~holes], inpainted[~holes])  # the X-ray's own pixels are kept
    assert np.abs(filled[holes] - (0.8 * drr[holes] + 1.5)).max() < 0.01  # a · drr + b fitted on the others
    assert refill_holes(inpainted, np.zeros_like(holes), drr) is inpainted  # no holes: nothing to do


@pytest.mark.slow
def test_registration_from_the_targets_poses_reaches_below_a_millimetre(glctx):
    """Thesis 7.3 on one case of ``glvol bench carm``'s kind: two 9" views (512² × 0.45 mm), ±20° lateral, the probe
    in both; the CT 9 mm / 3° off. (On the 4.5" zoom of the other tests the field holds too little anatomy.)"""
    from glvol.carm.registration import register_from_target
    from glvol.phantoms import pelvis_ct

    probe = Probe(translation((10.0, -60.0, 0.0)), (20.0, 20.0, 60.0))
    sim = XraySimulator(pelvis_ct(), carm=CArm((512, 512), (0.45, 0.45), 1000.0, 750.0), supersampling=2,
                        glctx=glctx)
    try:
        pair = [sim.simulate(ViewSpec(lat, 5.0, 0.0, (0.0, 0.0, 10.0), i0=1e4, probe=probe, seed=k))
                for k, lat in enumerate((-20.0, 20.0))]
        out = register_from_target(sim.ct, pair, [6.0, -5.0, 4.0, 0.05, -0.03, 0.04], binning=2, refill_rounds=1)
    finally:
        sim.release()
    assert out["outcome"] == "registered"
    assert out["initial_mtre_mm"] > 5.0 and out["final_mtre_mm"] < 1.0
    assert len(out["mtre_per_round_mm"]) == 2  # the inpainted X-rays, then the refill
    assert max(out["carm_source_errors_mm"]) < 2.0
