"""``glvol bench adaptive``, section "quality" (thesis 4.5, Fig. 4.4): per-feature-kind rows,
regular subsampling, the all-rays identity, data sources and skipped datasets."""
import importlib.util

import pytest

from glvol import datasets
from glvol.adaptive import DEFAULT_PRIORITIES, FEATURE_KINDS
from glvol.adaptive.features import FeatureBuffer
from glvol.bench import adaptive
from glvol.errors import GlvolError

HAS_FLIP = importlib.util.find_spec("flip_evaluator") is not None


def test_kind_priorities_enable_one_kind_at_its_default_and_the_silhouette_is_then_drawn():
    for kind in FEATURE_KINDS:
        table = adaptive.kind_priorities(kind)
        assert set(table) == set(FEATURE_KINDS)
        assert {k: v for k, v in table.items() if v > 0} == {kind: DEFAULT_PRIORITIES[kind]}
    # FeatureBuffer skips the exterior silhouette only under contours of at least its priority.
    buffer = FeatureBuffer.__new__(FeatureBuffer)
    buffer.priorities = adaptive.kind_priorities("exterior_silhouette")
    assert not buffer._hidden("exterior_silhouette")
    buffer.priorities = dict(DEFAULT_PRIORITIES)
    assert buffer._hidden("exterior_silhouette")
    with pytest.raises(GlvolError, match="unknown feature kind 'edges'"):
        adaptive.kind_priorities("edges")


def test_fractions_hold_the_issue_budgets_and_all_rays():
    assert {0.10, 0.25, 1.0} <= set(adaptive.FRACTIONS)


def test_quality_rows_per_kind_and_all_rays_equal_the_full_render(glctx):
    kinds = ("contours", "exterior_silhouette")
    scene = ("meshes", adaptive.mesh_scene(), 1.7, {}, "synthetic")
    records = adaptive.run_quality(glctx, quick=True, full=False, scenes=[scene], size=48, views=1, kinds=kinds,
                                   fractions=(0.25, 1.0))
    rows = {(r["scene"], r["fraction"], r["method"]): r for r in records}
    methods = ["guided", *(f"guided: {k}" for k in kinds), "regular"]
    assert set(rows) == {(s, f, m) for s in ("meshes", "mean of 1") for f in (25.0, 100.0) for m in methods}
    for (scene_name, fraction, method), r in rows.items():
        assert r["section"] == "quality" and r["viewport"] == "48x48"
        assert r["source"] == ("synthetic" if scene_name == "meshes" else "meshes")
        # FLIP needs flip-evaluator, a bench extra that the test install does not have.
        assert r["flip"] is None if not HAS_FLIP else 0.0 <= r["flip"] <= 1.0
        assert 0.0 <= r["win"] <= 1.0
        if method != "regular" and fraction == 25.0:
            assert r["rays"] == round(0.25 * 48 * 48)
    for method in methods:
        # Every ray traced: the reconstruction has nothing to fill in.
        full = rows["meshes", 100.0, method]
        assert full["ssim"] == 1.0 and full["aapd"] == 0.0 and full["flip"] in (0.0, None), method
    for kind in kinds:
        assert rows["meshes", 25.0, f"guided: {kind}"]["segments"] > 0   # that kind alone drew lines


def test_a_missing_mesh_dataset_is_skipped_with_a_note(glctx, monkeypatch, capsys):
    def missing(name):
        raise datasets.DatasetMissing(name, "bash .ci/install-data.sh")

    monkeypatch.setattr(datasets, "mesh", missing)
    scenes = list(adaptive.quality_scenes(quick=True, full=False))
    assert [s[0] for s in scenes] == ["meshes", "volume", "fandisk"]
    assert scenes[2][1] is None and "install-data.sh" in scenes[2][4]
    records = adaptive.run_quality(glctx, quick=True, full=False, scenes=scenes[2:])
    assert records == [{"section": "quality", "scene": "fandisk", "method": "skipped: not installed",
                        "source": scenes[2][4], "device": glctx.info.get("renderer")}]
    assert "fandisk" in capsys.readouterr().err
