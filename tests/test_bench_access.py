"""``glvol bench access`` (glvol.bench.access) at its smallest sizes: the records each section exists for.

The full ``--quick`` run (about a minute on an idle machine) is the slow test at the end.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from glvol.bench import access as bench


def test_the_scaling_section_times_every_method_and_counts_the_work(glctx):
    records = bench.run_scaling(glctx, targets=(1.5,), rois=(2.0, 3.0), repeats=1, reference_work=1e5)
    methods = {r["method"] for r in records}
    assert methods == {"brute force (Alg. 4)", f"fast ({bench.SCALING_CLUSTER_MM:g} mm clusters)", "numpy reference"}
    for r in records:
        assert r["section"] == "scaling" and r["median_s"] > 0 and r["work"] == r["roi_voxels"] * r["elements"]
    fast = [r for r in records if r["method"].startswith("fast")]
    assert all(r["class_changes_percent"] <= 1.0 for r in fast)
    assert sorted(r["work"] for r in fast)[0] < sorted(r["work"] for r in fast)[-1]  # the grid grows


def test_the_accuracy_section_has_a_row_per_knob_value_with_its_error(glctx):
    knobs = {"step_mm": (1.0,), "margin_mm": (5.0,), "cluster_mm": (0.0,), "svv_band": (10.0,),
             "coarse_stride": (2,), "skip_empty": (True,)}
    records = bench.run_accuracy(glctx, roi_mm=4.0, h=2.0, knobs=knobs, repeats=1, target_r=2.0)
    rows = {(r["knob"], r["value"]): r for r in records}
    for knob, values in knobs.items():
        for v in values:
            assert "class_changes_percent" in rows[(knob, v)], (knob, v)
    assert rows[("spacing_mm", 2.0)]["compared_voxels"] > 0 and ("spacing_mm", 4.0) in rows
    assert rows[("margin_mm", 5.0)]["class_changes_percent"] == 0.0  # the default margin against itself
    assert rows[("cluster_mm", 0.0)]["svv_max_points"] == 0.0  # no clustering: skipping is exact
    assert all(r.get("speedup_vs_brute", 1.0) > 0 for r in records if r["method"] == "fast")


def test_the_plots_are_written_from_the_records(tmp_path):
    pytest.importorskip("matplotlib")
    records = [{"section": "scaling", "method": m, "work": w, "median_s": scale * t}
               for m, scale in (("brute force (Alg. 4)", 1.0), ("fast", 0.2)) for w, t in ((1e4, 0.1), (1e5, 1.0))]
    records.append({"section": "accuracy", "method": "fast", "knob": "cluster_mm", "value": 1.5, "median_s": 0.5,
                    "class_changes_percent": 0.0})
    paths = bench.plot(records, tmp_path)
    assert {p.split("/")[-1] for p in paths} == {"access_scaling.png", "access_knobs.png"}
    assert all((tmp_path / name).stat().st_size > 1000 for name in ("access_scaling.png", "access_knobs.png"))


def test_bench_access_is_listed_by_glvol_bench():
    from glvol import bench as benches

    assert "access" in benches.available()


@pytest.mark.slow
def test_glvol_bench_access_quick_writes_every_section(tmp_path, glctx):
    out = tmp_path / "access.json"
    subprocess.run([sys.executable, "-m", "cli.main", "bench", "access", "--quick", "--json", str(out)], check=True,
                   capture_output=True, timeout=600)
    records = json.loads(out.read_text())["records"]
    assert {r["section"] for r in records} == {"scaling", "accuracy", "chest"}
    chest = {r["stage"] for r in records if r["section"] == "chest"}
    assert chest == {"preprocess", "path safety", "area safety", "trajectory", "load CT + labels", "label meshes",
                     "3D view", "MPR axial", "MPR coronal", "MPR sagittal"} or chest == {"-"}  # "-": the chest CT is missing


def test_the_chest_section_times_every_stage_after_path_safety(glctx):
    # The chest-CT liver case at a small ROI (20 mm: 21³ at 2 mm; the 2 cm lesion's ellipsoid reaches 11.6 mm)
    # and tiny views: one timed row per stage, the MPR slices at the asked size.
    from glvol import datasets

    for name in ("chest_ct", "chest_labels"):
        try:
            datasets.path(name)
        except datasets.DatasetMissing:
            pytest.skip(f"dataset {name!r} not installed; install with: {datasets.install_command(name)}")
    case, _ = bench.chest_case(20.0)
    out, _ = bench._fast(case, ["svv"], glctx)
    records = bench.chest_views(case, out["svv"], {"section": "chest"}, view_px=24, mpr_size_mm=40.0, mpr_pixel_mm=2.0)
    rows = {r["stage"]: r for r in records}
    assert list(rows) == ["area safety", "trajectory", "load CT + labels", "label meshes", "3D view", "MPR axial",
                          "MPR coronal", "MPR sagittal"]
    assert all(r["section"] == "chest" and r["seconds"] > 0 for r in records), records
    assert rows["MPR sagittal"]["note"].startswith("20x20 px at 2 mm")  # 40 mm at 2 mm
    assert rows["3D view"]["note"].startswith("24x24") and rows["3D view"]["note"].endswith("label meshes)")
    assert "liver" not in rows["label meshes"]["note"] and "rib" in rows["label meshes"]["note"]  # safe: no mesh
    assert rows["area safety"]["clusters"] >= 1 and "path safety" in rows["trajectory"]["note"]
