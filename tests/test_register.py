"""2D/3D registration (glvol.registration, thesis 5.4.1, 5.5): L-BFGS with box bounds on pyramids.

Measured on llvmpipe (2 shared cores), pelvis phantom 48³ at 5.3 mm, three 64² views (AP,
lateral, 45° oblique tilted 20°), noisy log X-rays (I0 = 10⁴ photons), start 10.5 mm mTRE
(7/−5/5 mm, 3°/−3°/2°): AD ("central", the thesis's volume gradient) 0.07 mm in 1.2 s (126 evaluations), NA ("numeric")
0.05 mm in 2.1 s (69 evaluations; 13 GPU evaluations of E each).
"""
import json
import warnings

import numpy as np
import pytest

import glvol
from glvol.drr import AttenuationVolume, CArm, Pose, carm_orientation, simulate_xray
from glvol.drr.gpu import DrrRenderer
from glvol.errors import SimilarityError, ValidationError
from glvol.phantoms import pelvis_ct
from glvol.registration import Registration, RegistrationError, RegistrationOptions, build_levels, register
from glvol.registration.pyramid import ct_level, detector_factor, volume_factors, xray_level

#: A start about 10 mm / 3–5° from the truth (t mm, angles rad).
OFFSET = np.array([7.0, -5.0, 5.0, np.radians(5.0), np.radians(-3.0), np.radians(2.0)])
SUCCESS_MM = 1.5


def carm(n=64, primary=0.0, secondary=0.0, principal_point=None, fov_mm=1.2 * 256.0):
    """1000 mm SDD / 750 mm SID; the n² detector covers fov_mm at the isocentre."""
    spacing = fov_mm * 1000.0 / 750.0 / n
    return CArm((n, n), (spacing, spacing), 1000.0, 750.0, principal_point_px=principal_point,
                world_from_carm=carm_orientation(primary, secondary))


def xrays_at(vol, views, truth, glctx, seed=0):
    """Noisy log-converted X-rays (Eq. 5.2, Poisson, I0 = 1e4) of the GPU DRRs at the truth."""
    renderer = DrrRenderer(vol, glctx)
    try:
        return [simulate_xray(renderer.render(v, truth).line_integral, log=True, noise=True, seed=seed + i)
                for i, v in enumerate(views)]
    finally:
        renderer.release()


@pytest.fixture(scope="module")
def case(glctx):
    vol = AttenuationVolume.from_hu(pelvis_ct((48, 48, 48), 256.0 / 48))
    views = [carm(primary=0.0), carm(primary=90.0), carm(primary=45.0, secondary=20.0)]
    truth = Pose.centred(vol)
    return vol, views, truth, xrays_at(vol, views, truth, glctx)


# ---- the default case ---------------------------------------------------------------------------


@pytest.mark.parametrize("gradient", ["trilinear", "central", "numeric"])
def test_three_views_register_from_10_mm_to_below_1_5_mm(case, glctx, gradient):
    vol, views, truth, xrays = case
    init = truth.with_x(truth.x + OFFSET)
    result = register(vol, xrays, views, init, truth=truth, gradient=gradient, glctx=glctx)
    print(f"{gradient}: mTRE {result.initial_mtre_mm:.2f} -> {result.final_mtre_mm:.3f} mm, {result.time_s:.2f} s, "
          f"{result.evaluations} evaluations")
    assert 9.0 < result.initial_mtre_mm < 12.0
    assert result.final_mtre_mm < SUCCESS_MM  # measured 0.07 (AD), 0.05 (NA)
    assert [lv.level for lv in result.levels] == sorted((lv.level for lv in result.levels), reverse=True)
    assert len(result.levels) >= 4  # 48³ merges the two coarsest CT levels
    assert result.levels[-1].e_final < result.levels[0].e_initial
    assert result.levels[-1].mtre_mm == pytest.approx(result.final_mtre_mm)
    assert all(lv.e_final <= lv.e_initial for lv in result.levels)  # each level keeps its best pose


def test_result_json_and_overlays(case, glctx, tmp_path):
    from glvol.imageio import read_png

    vol, views, truth, xrays = case
    init = truth.with_x(truth.x + OFFSET / 4)
    result = register(vol, xrays[:2], views[:2], init, truth=truth, glctx=glctx, overlay_dir=tmp_path,
                      levels=3)
    doc = json.loads(result.to_json(tmp_path / "result.json"))
    assert doc["format"] == "glvol.registration/1" and doc["gradient"] == "trilinear"  # the default
    assert Pose.from_dict(doc["pose"]).x == pytest.approx(result.pose.x)
    assert len(doc["e_per_level"]) == len(doc["levels"]) == 3
    assert doc["levels"][-1]["detectors"] == ["64x64", "64x64"] and doc["evaluations"] > 0
    assert doc["final_mtre_mm"] < SUCCESS_MM
    assert [p.rsplit("/", 1)[-1] for p in doc["overlays"]] == ["overlay_0.png", "overlay_1.png"]
    png = read_png(doc["overlays"][0])
    assert png.shape == (64, 64, 3) and png[..., 1].max() > 0.9 and png[..., 0].max() > 0.9


# ---- pyramids ------------------------------------------------------------------------------------


def test_pyramid_levels_bin_the_detector_and_reduce_the_ct():
    vol = AttenuationVolume.from_hu(pelvis_ct((64, 64, 32), (4.0, 4.0, 8.0)))
    view = carm(n=128)
    image = np.random.default_rng(1).random(view.shape)
    levels = build_levels(vol, [image], [view], levels=5)
    assert [lv.index for lv in levels] == [4, 3, 2, 1, 0]
    assert [lv.carms[0].width for lv in levels] == [8, 16, 32, 64, 128]
    # spacing 4, 4, 8 mm: z is reduced from level 2 on; level 4 (64 mm) would leave < 8 voxels: capped as level 3
    assert [lv.volume_factors for lv in levels] == [(8, 8, 4), (8, 8, 4), (4, 4, 2), (2, 2, 1), (1, 1, 1)]
    assert levels[-1].volume is vol and levels[-1].xrays[0] == pytest.approx(image)
    for lv in levels:
        assert lv.xrays[0].shape == lv.carms[0].shape
        assert lv.xrays[0].mean() == pytest.approx(image.mean(), rel=1e-3)  # the prefilter and binning keep the mean
        assert lv.carms[0].detector_size_mm == pytest.approx(view.detector_size_mm)
    assert levels[0].xrays[0].std() < 0.1 * image.std()  # σ = 8 px + 16² binning smooth the noise away
    assert np.mean(levels[2].volume.mu) == pytest.approx(np.mean(vol.mu), rel=0.05)
    # an odd detector (99 px) cannot be binned: every level keeps it
    assert detector_factor(carm(n=99), 3) == 1 and detector_factor(carm(n=96), 3) == 8
    assert volume_factors(vol, 0) == (1, 1, 1)
    with pytest.raises(ValidationError, match="not divisible"):
        xray_level(np.zeros((10, 10)), 4)
    assert ct_level(vol, (1, 1, 1)) is vol


# ---- hard cases ----------------------------------------------------------------------------------


def test_initial_pose_on_the_bound_of_the_box(case, glctx):
    """x0 on a face of the box in all six parameters, the truth inside: L-BFGS moves inward."""
    vol, views, truth, xrays = case
    init = truth.with_x(truth.x + OFFSET)
    width = np.array([30.0, 30.0, 30.0, 0.3, 0.3, 0.3])
    upper = np.where(OFFSET > 0, init.x, truth.x + width)  # the truth lies below x0: x0 on the upper face
    lower = np.where(OFFSET > 0, truth.x - width, init.x)  # above: x0 on the lower face
    problem = Registration(vol, xrays, views, RegistrationOptions(lower=tuple(lower), upper=tuple(upper)), glctx)
    try:
        result = problem.run(init, truth)
        assert result.final_mtre_mm < SUCCESS_MM
        assert np.all(result.pose.x >= lower) and np.all(result.pose.x <= upper)
        with pytest.raises(ValidationError, match=r"initial x\[0\] = .* outside the box"):
            problem.run(init.with_x(init.x + np.array([40.0, 0, 0, 0, 0, 0])))
    finally:
        problem.release()
    with pytest.raises(ValidationError, match="both lower and upper"):
        register(vol, xrays, views, init, lower=tuple(lower), glctx=glctx)


def test_truth_beyond_the_bound_stops_on_the_bound(case, glctx):
    """A box that excludes the truth: the result lies on the face of the box, not beyond it."""
    vol, views, truth, xrays = case
    init = truth.with_x(truth.x + np.array([6.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    lower = init.x - np.array([3.0, 20.0, 20.0, 0.2, 0.2, 0.2])
    result = register(vol, xrays, views, init, truth=truth, lower=tuple(lower), upper=tuple(init.x + 20.0),
                      levels=3, glctx=glctx)
    assert result.pose.x[0] == pytest.approx(lower[0], abs=1e-6)
    assert result.final_mtre_mm == pytest.approx(3.0, abs=0.5)


def test_a_view_where_the_ct_projects_only_partly_onto_the_detector(case, glctx):
    vol, views, truth, xrays = case
    partial = carm(primary=90.0, principal_point=(64.0, 32.0))  # the volume covers the detector's left half
    renderer = DrrRenderer(vol, glctx)
    try:
        assert 0.3 < renderer.render(partial, truth).mask.mean() < 0.7
    finally:
        renderer.release()
    targets = [xrays[0], xrays_at(vol, [partial], truth, glctx, seed=7)[0]]
    result = register(vol, targets, [views[0], partial], truth.with_x(truth.x + OFFSET), truth=truth, glctx=glctx)
    assert result.final_mtre_mm < SUCCESS_MM


def test_identical_views_warn_and_register_like_one_view(case, glctx):
    """Two copies of one view: E and dE/dx double (the copy adds no information, and a warning says
    so); the registration still runs to a finite pose with E going down. One oblique view leaves the
    depth along its beam weakly determined: measured 2.4 mm (one view) and 0.2 mm (two copies: the
    line searches differ) from a 5 mm start."""
    vol, views, truth, xrays = case
    init = truth.with_x(truth.x + OFFSET / 2)
    single = register(vol, xrays[2:], views[2:], init, truth=truth, levels=3, glctx=glctx)
    with pytest.warns(UserWarning, match="views 0 and 1 have the same geometry"):
        problem = Registration(vol, [xrays[2]] * 2, [views[2]] * 2, RegistrationOptions(levels=3), glctx)
    try:
        double = problem.run(init, truth)
        renderer, level = problem.renderers[-1], problem.levels[-1]
        e2 = renderer.similarity(level.carms, level.xrays, double.pose)
        e1 = renderer.similarity(level.carms[:1], level.xrays[:1], double.pose)
    finally:
        problem.release()
    assert e2.value == pytest.approx(2.0 * e1.value, rel=1e-6)
    np.testing.assert_allclose(e2.gradient, 2.0 * e1.gradient, rtol=1e-5, atol=1e-9)
    assert double.e_final == pytest.approx(e2.value, rel=1e-6)
    assert np.all(np.isfinite(double.pose.x)) and double.e_final < double.levels[0].e_initial
    for result in (single, double):
        assert result.final_mtre_mm < result.initial_mtre_mm


def test_a_flat_xray_is_a_clear_error_not_nan(case, glctx):
    vol, views, truth, xrays = case
    with pytest.raises(SimilarityError, match=r"X-ray 1 is flat \(all 4096 pixels ≈ 0.5"):
        register(vol, [xrays[0], np.full(views[1].shape, 0.5)], views[:2], truth, glctx=glctx)
    with pytest.raises(SimilarityError, match="X-ray 0 is flat"):
        register(vol, [np.zeros(views[0].shape)], views[:1], truth, glctx=glctx)
    bad = xrays[0].copy()
    bad[1, 2] = np.nan
    with pytest.raises(SimilarityError, match="X-ray 0 has 1 NaN/Inf"):
        register(vol, [bad], views[:1], truth, glctx=glctx)
    with pytest.raises(ValidationError, match=r"X-ray 0 has shape \(32, 32\) but its C-arm detector is \(64, 64\)"):
        register(vol, [np.ones((32, 32))], views[:1], truth, glctx=glctx)
    with pytest.raises(ValidationError, match="2 X-rays and 1 C-arms"):
        register(vol, xrays[:2], views[:1], truth, glctx=glctx)
    with pytest.raises(ValidationError, match="gradient must be one of"):
        RegistrationOptions(gradient="sobel")


def test_a_nan_gradient_stops_the_optimizer_with_a_report(case, glctx, monkeypatch):
    vol, views, truth, xrays = case
    calls = {"n": 0}
    original = DrrRenderer.similarity

    def poisoned(self, *args, **kwargs):
        s = original(self, *args, **kwargs)
        calls["n"] += 1
        if calls["n"] >= 4:
            return type(s)(s.value, np.full(6, np.nan), s.distances, s.ncc, s.method)
        return s

    monkeypatch.setattr(DrrRenderer, "similarity", poisoned)
    with pytest.raises(RegistrationError, match=r"non-finite value or gradient \(level \d, evaluation 4: .*nan") as err:
        register(vol, xrays, views, truth.with_x(truth.x + OFFSET), truth=truth, glctx=glctx)
    assert calls["n"] == 4  # stopped at once, not looping
    partial = err.value.result
    assert partial is not None and partial.levels[-1].stop == "FORCED_STOP" and partial.evaluations == 4
    assert np.all(np.isfinite(partial.pose.x))


def test_an_evaluation_off_the_detector_is_the_worst_value_not_an_error(case, glctx, monkeypatch):
    vol, views, truth, xrays = case
    calls = {"n": 0}
    original = DrrRenderer.similarity

    def sometimes_off(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise SimilarityError("NCC of view 0: the mask Ω is empty (the volume projects outside the detector?)")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(DrrRenderer, "similarity", sometimes_off)
    result = register(vol, xrays, views, truth.with_x(truth.x + OFFSET), truth=truth, glctx=glctx)
    assert sum(lv.off_detector for lv in result.levels) == 1
    assert result.final_mtre_mm < SUCCESS_MM


# ---- files and the command line ------------------------------------------------------------------


def test_real_radiograph_loading_and_preprocessing():
    """RG1_UNCR.dcm (pydicom-data): MONOCHROME1 inverted to attenuation-bright, windowed to [0, 1],
    resampled to a 256² detector (qualitative: lungs dark, mediastinum and spine bright)."""
    from glvol import datasets
    from glvol.registration.io import load_xray, preprocess_radiograph

    if not datasets.is_available("chest_xray"):
        pytest.skip("pydicom-data is not installed: " + datasets.install_command("chest_xray"))
    pixels, meta = datasets.xray("chest_xray")
    assert meta["photometric_original"] == "MONOCHROME1" and meta["inverted"]
    image = load_xray(datasets.path("chest_xray"), shape=(256, 256))
    assert image.shape == (256, 256) and 0.0 <= image.min() and image.max() <= 1.0 and image.std() > 0.1
    rows, cols = image.shape
    spine = image[rows // 3: 2 * rows // 3, cols // 2 - 8: cols // 2 + 8].mean()
    lung = image[rows // 3: 2 * rows // 3, cols // 5: cols // 3].mean()
    assert spine > lung + 0.1, (spine, lung)  # attenuation-bright after the inversion
    full = preprocess_radiograph(pixels, meta, window=(float(np.median(pixels)), 1.0))
    assert set(np.unique(full)) <= {0.0, 1.0} or full.std() > 0  # a 1-wide window is almost binary


def test_cli_register(glctx, tmp_path, capsys):
    from cli.main import main
    from glvol.imageio import write_image

    hu = pelvis_ct((32, 32, 32), 8.0)
    vol = AttenuationVolume.from_hu(hu)
    views = [carm(n=32, primary=0.0), carm(n=32, primary=90.0)]
    truth = Pose.centred(vol)
    xrays = xrays_at(vol, views, truth, glctx)
    np.save(tmp_path / "ct.npy", hu.data)
    args = ["register", "--ct", str(tmp_path / "ct.npy"), "--ct-spacing", "8", "8", "8"]
    for i, (v, j) in enumerate(zip(views, xrays)):
        rgba = np.concatenate([np.repeat(j[..., None], 3, axis=2), np.ones(j.shape + (1,))], axis=2)
        write_image(tmp_path / f"x{i}.exr", rgba)
        v.to_json(tmp_path / f"c{i}.json")
        args += ["--xray", str(tmp_path / f"x{i}.exr"), "--carm", str(tmp_path / f"c{i}.json")]
    Pose(x=OFFSET / 2).to_json(tmp_path / "init.json")
    Pose().to_json(tmp_path / "truth.json")
    args += ["--init", str(tmp_path / "init.json"), "--init-centred", "--truth", str(tmp_path / "truth.json"),
             "-o", str(tmp_path / "result.json"), "--levels", "3", "--overlays", str(tmp_path / "ov")]
    assert main(args) == 0
    err = capsys.readouterr().err
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["final_mtre_mm"] < SUCCESS_MM < doc["initial_mtre_mm"]
    assert "mTRE" in err and "result.json" in err and (tmp_path / "ov" / "overlay_1.png").exists()
    assert main(args[:-9] + ["--init", str(tmp_path / "init.json"), "-o", str(tmp_path / "r.json"),
                             "--xray", str(tmp_path / "x0.exr")]) == 2  # 3 X-rays, 2 C-arms
    assert "give one --carm per --xray" in capsys.readouterr().err
    assert glvol.register is not None


def test_cli_register_refuses_an_unwritable_output_before_the_work(tmp_path, capsys):
    from cli.main import main

    (tmp_path / "file").write_text("x")
    missing = str(tmp_path / "missing.json")  # never read: the output is checked first
    args = ["register", "--ct", str(tmp_path / "no-ct.nii"), "--xray", missing, "--carm", missing,
            "--init", missing, "-o", str(tmp_path / "file" / "result.json")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a folder" in err[0]


# ---- the benchmark's bookkeeping -----------------------------------------------------------------


def test_bench_tables_capture_range_and_resume(glctx, tmp_path):
    from glvol.bench import registration as bench

    config = bench.tiny_config()
    runs_path = tmp_path / "registration.runs.jsonl"
    records = bench.experiment(config, glctx, runs_path, progress=False)
    runs = [r for r in records if r["section"] == "run"]
    assert len(runs) == len(bench.runs_of()) * len(config["edges_mm"][:-1]) * config["per_bin"]
    assert {r["method"] for r in runs} == set(bench.REGISTRATION_METHODS)
    table = {(r["targets"], r["method"]): r for r in records if r["section"] == "Table 5.1"}
    assert set(table) == set(bench.runs_of())
    for (targets, method), row in table.items():
        mine = [r for r in runs if r["targets"] == targets and r["method"] == method]
        ok = [r for r in mine if r["final_mtre_mm"] < SUCCESS_MM]
        assert row["success_percent"] == pytest.approx(100.0 * len(ok) / len(mine))
        assert row["registrations"] == len(mine)
    t52 = {r["method"]: r for r in records if r["section"] == "Table 5.2"}
    assert t52["NA/AD"]["gradient_s"] == pytest.approx(t52["NA"]["gradient_s"] / t52["AD"]["gradient_s"])
    lines = runs_path.read_text().splitlines()
    assert len(lines) == len(runs)
    again = bench.experiment(config, glctx, runs_path, progress=False)  # resumed: nothing is run again
    assert runs_path.read_text().splitlines() == lines
    assert [r["final_mtre_mm"] for r in again if r["section"] == "run"] == [r["final_mtre_mm"] for r in runs]
    assert any(r["section"] == "peer" and r["status"] == "n.p." for r in records)
    pytest.importorskip("matplotlib")
    written = bench.plot(records, tmp_path)
    assert [p.name for p in written] == ["registration_scatter.png"]


def test_the_studys_targets_come_from_the_independent_projector_with_poisson_noise(glctx):
    """Every method registers X-rays of RTK or Siddon with Poisson noise; glvol's own DRR makes only the control."""
    from glvol.bench import drr_peers
    from glvol.bench import registration as bench

    assert all(("independent", m) in bench.runs_of() for m in bench.REGISTRATION_METHODS)
    config = bench.tiny_config()
    case = bench.build_case(config, glctx)
    assert case.projector == ("rtk" if drr_peers.rtk_status() is None else "siddon")
    renderer = DrrRenderer(case.volume, glctx)
    try:
        for i, (view, target) in enumerate(zip(case.views, case.targets["independent"])):
            image, projector = drr_peers.independent_drr(case.volume, view, case.truth)
            assert projector == case.projector
            np.testing.assert_array_equal(target, simulate_xray(image, i0=bench.I0, log=True, noise=True,
                                                                seed=config["seed"] + i))
            # Poisson at I0 = 10⁴: σ of −ln(N / I0) is e^(L/2) / √I0 ≥ 0.01 per pixel
            assert np.std(target - simulate_xray(image, i0=bench.I0, log=True)) > 0.008
            np.testing.assert_array_equal(case.targets["inverse crime"][i],
                                          renderer.render(view, case.truth).line_integral)
    finally:
        renderer.release()
    independent = next(r for r in case.rows if r["targets"] == "independent")
    assert independent["photons_per_pixel"] == bench.I0 and independent["projector"] == case.projector


def test_the_inverse_crime_section_sets_both_final_mtres_side_by_side():
    from glvol.bench import registration as bench

    def run(targets, method, final):
        return {"section": "run", "targets": targets, "method": method, "projector": "siddon", "initial_mtre_mm": 5.0,
                "final_mtre_mm": final, "time_s": 1.0, "evaluations": 10, "evaluation_time_s": 0.1}

    method = bench.INVERSE_CRIME_METHODS[0]
    records = [run("independent", method, f) for f in (0.2, 0.4, 9.0)] + [run("inverse crime", method, 0.01)]
    timings = {"f": 1.0, "AD central": 2.0, "AD precomputed": 1.5, "AD trilinear": 1.8, "TAN trilinear": 1.2, "NA": 12.0}
    row, = [r for r in bench.summarize(records, "case", "16x16", timings) if r["section"] == "inverse crime"]
    assert row["mtre_independent_mm"] == pytest.approx(0.3)  # the mean over the successes (< 1.5 mm)
    assert row["mtre_inverse_crime_mm"] == pytest.approx(0.01)
    assert row["success_independent_percent"] == pytest.approx(200.0 / 3.0) and row["projector"] == "siddon"


def test_a_study_of_fewer_methods_keeps_the_inverse_crime_control_of_those_it_runs():
    from glvol.bench import registration as bench

    method = bench.INVERSE_CRIME_METHODS[0]
    assert bench.runs_of([method]) == [("independent", method), ("inverse crime", method)]
    with pytest.raises(ValidationError, match="registration study method must be one of"):
        bench.runs_of(["AD trilinar"])
