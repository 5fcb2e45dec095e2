"""``glvol bench drr``: the accuracy-against-time rows and the peers rows (small cases only)."""
from glvol.bench import drr as bench
from glvol.drr import AIR_BORDER_VOXELS, AttenuationVolume
from glvol.drr.gpu import DrrRenderer
from glvol.phantoms import pelvis_ct


def test_accuracy_rows_rank_the_gradients(glctx):
    """On a 24³ pelvis (tissue on its z faces: sampled with its air border) at 16²: AD trilinear is the float64
    gradient to float32 precision, the smoothed AD gradients are within 30 % (measured 20 % at 10 mm voxels), and
    NA is worst at the smallest h (float32 cancellation)."""
    volume = AttenuationVolume.from_hu(pelvis_ct((24, 24, 24), 10.0))
    assert volume.mu[:, :, 0].max() > 0.0 and volume.with_air_border().shape[2] == 24 + 2 * AIR_BORDER_VOXELS
    renderer = DrrRenderer(volume, glctx)
    try:
        rows = bench.accuracy(renderer, bench._view(16, 280.0), 10.0, repeats=1)
    finally:
        renderer.release()
    by = {(r["method"], r["h"]): r for r in rows}
    assert len(rows) == 1 + 3 + 3 + len(bench.NA_STEPS_MM)  # reference, 3 adjoints, 3 tangent passes, NA
    assert by[("AD trilinear", None)]["error"] < 1e-4
    for mode in ("trilinear", "gather"):  # the tangent pass's exact trilinear gradient, as the adjoint's
        assert by[(f"AD tangent-{mode}", None)]["error"] < 1e-4
    assert by[("AD tangent-precomputed", None)]["error_own"] < 1e-4
    for mode in ("central", "precomputed"):
        r = by[(f"AD {mode}", None)]
        assert r["error_own"] < 1e-4 and r["error"] < 0.3 and r["cos"] > 0.98, r
    na = [by[("NA (GPU central differences)", h)]["error"] for h in bench.NA_STEPS_MM]
    assert na[-1] == max(na) and min(na) < 0.1, na
    assert all(r["ms"] > 0 for r in rows)


def test_peers_not_present_say_why(monkeypatch):
    import importlib.util
    import shutil

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    rows = bench.peers()
    assert [r["peer"] for r in rows] == ["RTK (itk-rtk)", "plastimatch", "DiffDRR"]
    assert all(r["status"] == "n.p." and r["reason"] and r["section"] == "peers" for r in rows)
    assert "itk-rtk is not installed" in rows[0]["reason"] and "diffdrr is not installed" in rows[2]["reason"]
