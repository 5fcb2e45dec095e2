"""``glvol carm target|analyze|simulate|pose``, in-process through ``cli.main.main`` (exit code returned).

Bad input is one ``glvol: error:`` line on stderr and exit code 2, before any work is written.
"""
import json

import numpy as np
import pytest

from cli.main import main
from glvol.drr.carm import CArm


def error_line(stderr: str) -> str:
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert len(lines) == 1, f"expected one error line, got: {stderr!r}"
    assert lines[0].startswith("glvol: error: ")
    return lines[0]


def test_target_writes_the_bead_table_and_the_meshes(tmp_path, capsys):
    assert main(["carm", "target", "--table", str(tmp_path / "holes.csv"), "--plate", str(tmp_path / "plate.stl"),
                 "--beads", str(tmp_path / "beads.ply"), "--bead-radius", "0.75"]) == 0
    assert "949 beads" in capsys.readouterr().err
    rows = (tmp_path / "holes.csv").read_text().splitlines()
    assert len(rows) == 950 and rows[0].startswith("index,line,position,face")
    assert ",1.5,1.5" in rows[1]  # drill diameter and depth of 0.75 mm balls
    assert (tmp_path / "plate.stl").stat().st_size > 0 and (tmp_path / "beads.ply").stat().st_size > 0


def test_target_needs_an_output_and_plate_with_beads(tmp_path, capsys):
    assert main(["carm", "target"]) == 2
    assert "name an output" in error_line(capsys.readouterr().err)
    assert main(["carm", "target", "--plate", str(tmp_path / "plate.stl")]) == 2
    assert "go together" in error_line(capsys.readouterr().err)
    assert main(["carm", "target", "--table", str(tmp_path / "t.csv"), "--bead-radius", "-1"]) == 2
    assert "bead-radius" in error_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_analyze_prints_the_uniqueness_table_and_writes_json(tmp_path, capsys):
    assert main(["carm", "analyze", "--max-size", "22", "--samples", "4", "--json", str(tmp_path / "u.json")]) == 0
    out = capsys.readouterr().out
    assert "worst flips" in out and "1 x 20 = 20" in out  # the smallest unique window, docs/carm.md
    data = json.loads((tmp_path / "u.json").read_text())
    assert data["format"] == "glvol.carm.uniqueness/1" and max(data["size"]) <= 22


@pytest.fixture(scope="module")
def simulated(glctx, tmp_path_factory):
    """One simulated view at 256² (the pelvis phantom) through ``glvol carm simulate``."""
    folder = tmp_path_factory.mktemp("carm_sim")
    assert main(["carm", "simulate", "-o", str(folder), "--views", "2", "--seed", "1", "--size", "256",
                 "--supersampling", "2"]) == 0
    return folder


def test_simulate_writes_images_ground_truth_and_the_detector(simulated):
    names = sorted(p.name for p in simulated.iterdir())
    assert names == ["carm.json", "distortion.json", "target.json", "view_000.exr", "view_000.json", "view_000.png",
                     "view_001.exr", "view_001.json", "view_001.png"]
    carm = CArm.from_json(simulated / "carm.json")
    assert carm.detector_size_px == (256, 256)
    truth = json.loads((simulated / "view_000.json").read_text())
    assert truth["format"] == "glvol.carm.simulated_view/1" and truth["visible_beads"] > 20
    assert truth["image"]["exr"] == "view_000.exr" and len(truth["world_from_target"]) == 4


def test_pose_writes_the_pose_the_carm_and_the_bead_mask(simulated, tmp_path, capsys):
    out = tmp_path / "pose.json"
    assert main(["carm", "pose", str(simulated / "view_000.exr"), "--carm", str(simulated / "carm.json"),
                 "--distortion", str(simulated / "distortion.json"), "--truth", str(simulated / "view_000.json"),
                 "-o", str(out), "--carm-output", str(tmp_path / "carm.json"), "--mask", str(tmp_path / "mask.png")]) == 0
    assert "against the truth" in capsys.readouterr().err
    report = json.loads(out.read_text())
    assert report["format"] == "glvol.carm.pose/1"
    assert report["error_against_truth"]["source_mm"] < 3.0 and report["error_against_truth"]["rotation_deg"] < 0.3
    assert report["inliers"] >= 20 and report["rms_reprojection_px"] < 1.0
    solved = CArm.from_json(tmp_path / "carm.json")  # what glvol register --carm reads
    assert np.allclose(solved.world_from_carm, report["world_from_carm"])
    assert (tmp_path / "mask.png").stat().st_size > 0


def test_pose_writes_the_bead_free_xray_and_its_carm_for_glvol_register(simulated, tmp_path, capsys):
    from glvol.registration.io import load_xray

    base = ["carm", "pose", str(simulated / "view_000.exr"), "--carm", str(simulated / "carm.json"),
            "--distortion", str(simulated / "distortion.json"), "--truth", str(simulated / "view_000.json"),
            "-o", str(tmp_path / "pose.json")]
    assert main(base + ["--registration-xray", str(tmp_path / "x.exr")]) == 2
    assert "go together" in error_line(capsys.readouterr().err)
    assert not (tmp_path / "pose.json").exists()
    assert main(base + ["--registration-xray", str(tmp_path / "x.exr"), "--registration-carm",
                        str(tmp_path / "x.json"), "--binning", "2"]) == 0
    carm = CArm.from_json(tmp_path / "x.json")
    xray = load_xray(tmp_path / "x.exr")
    assert xray.shape == carm.shape and max(carm.shape) <= 128  # cut to the field's square, binned by 2
    assert np.all(np.isfinite(xray)) and xray.max() < 20.0  # no clamped pixels (the log image's "no photons")
    solved = json.loads((tmp_path / "pose.json").read_text())["world_from_carm"]
    assert np.allclose(carm.world_from_carm, solved)


def test_pose_distortion_as_numbers_and_bad_input(simulated, tmp_path, capsys):
    image, carm = str(simulated / "view_000.exr"), str(simulated / "carm.json")
    coefficients = json.loads((simulated / "distortion.json").read_text())
    numbers = [str(coefficients[k]) for k in ("k1", "k2", "p1", "p2", "k3")]
    assert main(["carm", "pose", image, "--carm", carm, "--distortion", *numbers]) == 0
    assert json.loads(capsys.readouterr().out)["inliers"] >= 20  # no -o: the JSON on stdout
    assert main(["carm", "pose", image, "--carm", carm, "--distortion", "1", "2", "x"]) == 2
    assert "K1 K2 P1 P2" in error_line(capsys.readouterr().err)
    assert main(["carm", "pose", str(tmp_path / "nope.exr"), "--carm", carm]) == 2
    assert "no such file" in error_line(capsys.readouterr().err)
    assert main(["carm", "pose", image, "--carm", image]) == 2  # an image is no C-arm JSON
    error_line(capsys.readouterr().err)
    blank = tmp_path / "blank.exr"
    from glvol.imageio import write_exr

    write_exr(blank, np.dstack([np.full((256, 256), 0.5, np.float32)] * 3 + [np.ones((256, 256), np.float32)]))
    assert main(["carm", "pose", str(blank), "--carm", carm, "-o", str(tmp_path / "p.json")]) == 2
    assert "too few beads" in error_line(capsys.readouterr().err)
    assert not (tmp_path / "p.json").exists()


def test_calibrate_fits_the_intrinsics_and_pose_takes_the_calibration(tmp_path, capsys):
    from glvol.carm.simulate import XraySimulator, random_specs, write_view

    true = CArm((256, 256), (0.45, 0.45), 1000.0, 750.0)
    sim = XraySimulator(None, carm=true, supersampling=1)  # the target in air: no GL
    paths = [write_view(sim.simulate(s), tmp_path / f"v{k}")[0]
             for k, s in enumerate(random_specs(6, seed=2, collimated=0.0, probe=0.0, needle=0.0))]
    CArm((256, 256), (0.45, 0.45), 985.0, 750.0).to_json(tmp_path / "nominal.json")
    out = tmp_path / "calibration.json"
    assert main(["carm", "calibrate", *map(str, paths), "--carm", str(tmp_path / "nominal.json"), "-o", str(out)]) == 0
    assert "cross-validated" in capsys.readouterr().err
    cal = json.loads(out.read_text())
    assert cal["format"] == "glvol.carm.calibration/1" and cal["views"] >= 5
    assert abs(cal["carm"]["source_to_detector_mm"] - 1000.0) < 10.0  # from 985: six views of a 4.5" zoom
    assert main(["carm", "pose", str(paths[0]), "--carm", str(out), "--truth", str(paths[0].with_suffix(".json"))]) == 0
    assert json.loads(capsys.readouterr().out)["error_against_truth"]["rotation_deg"] < 0.5
    assert main(["carm", "calibrate", str(paths[0]), "--carm", str(tmp_path / "nominal.json"), "-o",
                 str(tmp_path / "c2.json")]) == 2
    assert "too few readable views: 1 of 1" in error_line(capsys.readouterr().err)
    assert not (tmp_path / "c2.json").exists()
