"""``glvol bench gallery --quick``: its three sections at tiny sizes (phantoms standing in for the datasets)."""
import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def quick(tmp_path_factory, glctx):
    from glvol.bench import run

    out = tmp_path_factory.mktemp("bench") / "gallery.json"
    records = run("gallery", quick=True, json_path=out)
    return records, out


def section(records, name):
    return [r for r in records if r.get("section") == name]


def test_build_times_are_split_into_analysis_and_rendering(quick):
    rows = section(quick[0], "build")
    assert {r["case"] for r in rows} == {"chest_ct", "head_ct", "mni_t1+gm", "liver"}
    for r in rows:
        assert r["analysis_s"] > 0 and r["render_s"] > 0
        assert r["gallery_s"] == pytest.approx(r["analysis_s"] + r["render_s"])


def test_a_finer_step_is_closer_to_the_reference(quick):
    rows = sorted((r for r in section(quick[0], "accuracy") if "vs" not in r), key=lambda r: r["step_factor"])
    assert rows[0]["alpha_pct"] < rows[-1]["alpha_pct"]


def test_evaluation_compares_the_gallery_with_presets_random_tfs_and_nothing(quick):
    rows = section(quick[0], "evaluation")
    for case in ("chest_ct", "head_ct", "mni_t1+gm", "liver"):
        methods = {r["method"].split(" (")[0] for r in rows if r["case"] == case}
        assert {"best thumbnail", "best combination", "best preset", "random TFs", "nothing"} <= methods, case
    assert all(0 <= r["alpha_pct"] <= 100 and np.isfinite(r["rgb_pct"]) for r in rows)


def test_a_combination_is_never_farther_than_its_best_thumbnail(quick):
    rows = section(quick[0], "evaluation")
    for case in {r["case"] for r in rows}:
        by = {r["method"]: r for r in rows if r["case"] == case}
        best_single = min(by["best thumbnail"]["rgb_pct"], by["best thumbnail, recoloured"]["rgb_pct"])
        assert by["best combination (<= 3)"]["rgb_pct"] <= best_single
        assert by["best combination, opacity"]["rgb_pct"] <= by["best combination (<= 3)"]["rgb_pct"]


def test_records_are_written_as_json(quick):
    records, path = quick
    assert len(json.loads(path.read_text())["records"]) == len(records)
