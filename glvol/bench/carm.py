"""``glvol bench carm``: C-arm pose from one X-ray of the bead target, on simulated views (thesis 7.1–7.3, issue 14).

Views: :func:`glvol.carm.simulate.random_specs` — ±30° lateral, ±20° craniocaudal, isocentres
within ±60 / ±20 / ±20 mm of the pelvis phantom's centre, 30 % collimated to 40–75 % of the
image intensifier, half with a probe box, half with a needle, I0 log-uniform in 3·10³–3·10⁴
photons per pixel — through glvol's DRR of the pelvis phantom plus the analytic target, with
the default image-intensifier distortion (:data:`glvol.carm.simulate.DEFAULT_DISTORTION`).

Sections:

* ``summary`` — per TV-L1 iteration count (0 = a Gaussian instead, 10 the default, 30, 100): the
  share of views posed, refusals, pose errors against the truth (source and isocentre mm, rotation
  degrees), reprojection RMS, detection error, time (accuracy against time for the denoiser);
* ``stages`` — the default's median time per stage (each view's least of three runs);
* ``visible`` — the default's share of views posed against the number of visible beads;
* ``calibration`` — seven intrinsics fitted (:func:`glvol.carm.calibrate.calibrate`) to the first
  60 % of the views, started from intrinsics 2 % (SDD) and 6 px (principal point) off and no
  distortion; the cross-validated reprojection error; then the pose of the other views with the
  calibrated intrinsics against the pose with the true ones;
* ``registration`` — thesis 7.3: cases of two views (lateral −15…−30° and +15…+30°, the same
  instruments in both), each posed from the target, made bead- and plate-free
  (:func:`glvol.carm.registration.bead_free_xray`), binned to 256², and registered by
  :func:`glvol.register` (AD, 5 levels) from a CT pose ±10 mm, ±5° per axis off, then once more with
  the inpainted pixels refilled from the DRR at that result (``refill_rounds=1``): mTRE before, after
  the first registration (``inpainted``) and at the end, time. 20 cases by default, 2 with ``--quick``, 50 with ``--full``;
* ``occlusion`` — decode success against visible and occluded positions, and the ChArUco peer: views
  (512², supersampling 2, no random probe) with at least :data:`MIN_POSITIONS` code positions in the
  field, an opaque steel sheet hiding 0, 25 or 50 % of them
  (:func:`glvol.carm.occlusion.occluder_covering`; the share really hidden is measured), the bead
  target and a ChArUco board of the same plate (:mod:`glvol.carm.charuco`) in the same view with the
  same occluder and noise: share posed, wrong poses (> :data:`WRONG_POSE_MM` mm or
  :data:`WRONG_POSE_DEG`°), refusals, pose error, time. 30 views by default, 3 (shares 0 and 0.5) with
  ``--quick``, 100 with ``--full``.

Plots (:func:`plot`, matplotlib): ``carm_denoise.png``, ``carm_occlusion.png``, ``carm_registration.png``.

Sizes: ``--quick`` 10 views at 256² (4.5" zoom, 0.45 mm), default 50 views at 512² (9", 0.45 mm),
``--full`` 200 views at 512².
"""
from __future__ import annotations

import numpy as np

from ..carm.calibrate import calibrate
from ..carm.registration import register_from_target
from ..carm.image_pose import STAGES
from ..carm.simulate import ViewSpec, XraySimulator, random_specs
from ..carm.study import WRONG_POSE_DEG, WRONG_POSE_MM, evaluate_view, summarize
from ..drr.carm import CArm
from ..errors import GlvolError
from .report import pyplot, save_figure

#: TV-L1 iteration counts compared (0: a Gaussian of σ = r/2 instead).
ITERATIONS = (0, 10, 30, 100)
#: Bins of visible beads for the ``visible`` section.
VISIBLE_BINS = ((0, 30), (30, 60), (60, 120), (120, 10_000))
#: ``occlusion`` section: views have at least this many code positions in their field (the issue's done-when).
MIN_POSITIONS = 60
#: ``occlusion`` section: shares of those positions hidden by an opaque occluder.
OCCLUDED_SHARES = (0.0, 0.25, 0.5)



def run(quick=False, full=False, backend=None):
    from ..gl.context import shared_context
    from ..phantoms import pelvis_ct

    glctx = shared_context(backend)
    glctx.make_current()
    size, views_n, supersampling = (256, 10, 2) if quick else (512, 200 if full else 50, 3)
    carm = CArm((size, size), (0.45, 0.45), 1000.0, 750.0)
    ct = pelvis_ct()
    simulator = XraySimulator(ct, carm=carm, supersampling=supersampling, glctx=glctx)
    try:
        views = [simulator.simulate(spec) for spec in random_specs(views_n, seed=1)]
        registration = _registration(ct, simulator, 2 if quick else 50 if full else 20, 1 if quick else 2)
    finally:
        simulator.release()
    occlusion = _occlusion(ct, glctx, 3 if quick else 100 if full else 30, (0.0, 0.5) if quick else OCCLUDED_SHARES)
    evaluate_view(views[0])  # warm-up: the first call pays OpenCV's and scipy's set-up
    records = []
    default = None
    for iterations in ITERATIONS:
        repeats = 3 if iterations == 10 else 1
        per_view = [evaluate_view(v, repeats=repeats, denoise_iterations=iterations) for v in views]
        s = summarize(per_view)
        records.append({"section": "summary", "detector": f"{size}x{size}", "denoise_iterations": iterations,
                        "views": s["views"], "posed": s["poses"], "success": s["success"],
                        "refused": "; ".join(f"{k} {v}" for k, v in sorted(s["refusals"].items())) or "-",
                        "wrong_correspondences": s["wrong_correspondences"], "wrong_poses": s["wrong_poses"],
                        "false_detections": s["false_detections"],
                        "found_within_1px": s["detected_within_1px"] / max(s["visible_in_posed"], 1),
                        "source_mm_median": s["source_error_mm"]["median"], "source_mm_p90": s["source_error_mm"]["p90"],
                        "isocentre_mm_median": s["isocentre_error_mm"]["median"],
                        "rotation_deg_median": s["rotation_error_deg"]["median"],
                        "rotation_deg_p90": s["rotation_error_deg"]["p90"], "rms_px_median": s["rms_px"]["median"],
                        "detection_px_median": s["detection_error_px_median"]["median"],
                        "detect_ms_median": 1e3 * s["times_s"]["detect"], "total_ms_median": 1e3 * s["time_s"]["median"]})
        if iterations == 10:
            default = (per_view, s)
    per_view, s = default
    for stage in STAGES:
        records.append({"section": "stages", "stage": stage, "median_ms": 1e3 * s["times_s"][stage]})
    records.append({"section": "stages", "stage": "total", "median_ms": 1e3 * s["time_s"]["median"],
                    "p90_ms": 1e3 * s["time_s"]["p90"]})
    for lo, hi in VISIBLE_BINS:
        pick = [r for r in per_view if lo <= r["beads_visible"] < hi]
        if pick:
            posed = [r for r in pick if r["outcome"] == "pose"]
            records.append({"section": "visible", "visible_beads": f"{lo}-{hi - 1}" if hi < 10_000 else f">={lo}",
                            "views": len(pick), "posed": len(posed), "success": len(posed) / len(pick),
                            "source_mm_median": float(np.median([r["source_error_mm"] for r in posed])) if posed
                            else float("nan")})
    records += _calibration(views, carm)
    records += registration
    records += occlusion
    columns = {
        "summary": ["detector", "denoise_iterations", "views", "posed", "refused", "wrong_correspondences", "wrong_poses",
                    "false_detections", "found_within_1px",
                    "source_mm_median", "source_mm_p90", "isocentre_mm_median", "rotation_deg_median",
                    "rotation_deg_p90", "rms_px_median", "detection_px_median", "detect_ms_median", "total_ms_median"],
        "stages": ["stage", "median_ms", "p90_ms"],
        "visible": ["visible_beads", "views", "posed", "success", "source_mm_median"],
        "calibration": ["quantity", "true", "nominal", "calibrated"],
        "registration": ["case", "lateral_deg", "instruments", "outcome", "carm_source_mm", "initial_mtre_mm",
                         "inpainted_mtre_mm", "final_mtre_mm", "pose_s", "registration_s"],
        "occlusion": ["target", "share", "views", "positions_in_field_median", "occluded_share_median", "posed",
                      "success", "wrong_poses", "refused", "source_mm_median", "rotation_deg_median",
                      "time_ms_median"],
    }
    return records, columns


def _calibration(views, carm: CArm) -> list:
    """Calibrate on the first 60 % of ``views`` from perturbed intrinsics; pose the rest with the result."""
    import dataclasses

    split = max(int(0.6 * len(views)), 5)
    nominal = CArm(carm.detector_size_px, carm.pixel_spacing_mm, 0.98 * carm.source_to_detector_mm,
                   carm.source_to_isocentre_mm, (carm.principal_point_px[0] + 6.0, carm.principal_point_px[1] - 6.0))
    try:
        cal = calibrate([v.image for v in views[:split]], nominal)
    except Exception as exc:  # a refusal is a result here: report it
        return [{"section": "calibration", "quantity": "refused", "calibrated": str(exc)}]
    true_d = views[0].distortion
    rows = [("SDD mm", carm.source_to_detector_mm, nominal.source_to_detector_mm, cal.carm.source_to_detector_mm),
            ("u0 px", carm.principal_point_px[0], nominal.principal_point_px[0], cal.carm.principal_point_px[0]),
            ("v0 px", carm.principal_point_px[1], nominal.principal_point_px[1], cal.carm.principal_point_px[1])]
    rows += [(k, getattr(true_d, k), 0.0, getattr(cal.distortion, k)) for k in ("k1", "k2", "p1", "p2")]
    rows += [("views used", split, None, cal.views), ("fit RMS px", None, None, cal.rms_px),
             ("cross-validated mean px (25 % held out)", None, None, cal.cross_validated_px),
             ("cross-validated RMS px", None, None, cal.cross_validated_rms_px)]
    records = [{"section": "calibration", "quantity": q, "true": t, "nominal": n, "calibrated": c} for q, t, n, c in rows]
    held = views[split:]
    calibrated = [dataclasses.replace(v, carm=cal.carm.with_world_from_carm(v.carm.world_from_carm),
                                      distortion=cal.distortion) for v in held]
    for label, group in (("true intrinsics", held), ("calibrated intrinsics", calibrated)):
        # errors against the true pose (the views' world_from_carm), whatever intrinsics solved it
        per_view = [r for r in map(evaluate_view, group) if r["outcome"] == "pose"]
        s = summarize(per_view) if per_view else None
        records.append({"section": "calibration", "quantity": f"pose of {len(held)} other views, {label}: posed, "
                        "source mm median, rotation deg median",
                        "calibrated": f"{len(per_view)}, {s['source_error_mm']['median']:.3f}, "
                                      f"{s['rotation_error_deg']['median']:.4f}" if s else "0"})
    return records


def _registration(ct, simulator: XraySimulator, cases: int, binning: int) -> list:
    """Thesis 7.3: two views per case, posed from the target, registered from a perturbed CT pose (module docstring)."""
    rng = np.random.default_rng(7)
    records, final = [], []
    for k in range(cases):
        base = random_specs(1, seed=100 + k)[0]  # isocentre, field, dose, instruments of the case
        laterals = (-rng.uniform(15.0, 30.0), rng.uniform(15.0, 30.0))
        views = [simulator.simulate(ViewSpec(lat, rng.uniform(-10.0, 10.0), rng.uniform(-5.0, 5.0), base.isocentre_mm,
                                             1.0, base.i0, base.probe, base.needle, seed=base.seed + j))
                 for j, lat in enumerate(laterals)]
        x0 = np.r_[rng.uniform(-10.0, 10.0, 3), np.radians(rng.uniform(-5.0, 5.0, 3))]
        r = register_from_target(ct, views, x0, binning=binning)
        rec = {"section": "registration", "case": k, "lateral_deg": f"{laterals[0]:.0f}/{laterals[1]:.0f}",
               "instruments": "+".join(n for n, x in (("probe", base.probe), ("needle", base.needle)) if x) or "-",
               "outcome": r["outcome"], "pose_s": r["pose_time_s"]}
        if r["outcome"] == "registered":
            rec.update(carm_source_mm=max(r["carm_source_errors_mm"]), initial_mtre_mm=r["initial_mtre_mm"],
                       inpainted_mtre_mm=r["mtre_per_round_mm"][0], final_mtre_mm=r["final_mtre_mm"],
                       registration_s=r["registration_time_s"])
            final.append(r["final_mtre_mm"])
        else:
            rec["instruments"] += f" ({r['reason'][:60]})"
        records.append(rec)
    if records:
        f = np.asarray(final)
        inpainted = np.asarray([r["inpainted_mtre_mm"] for r in records if "inpainted_mtre_mm" in r])
        records.append({"section": "registration", "case": "all",
                        "outcome": f"{len(f)} of {cases} registered, {int(np.sum(f < 1.0))} below 1 mm "
                                   f"({int(np.sum(inpainted < 1.0))} before the refill)",
                        "inpainted_mtre_mm": float(np.median(inpainted)) if inpainted.size else float("nan"),
                        "final_mtre_mm": float(np.median(f)) if f.size else float("nan"),
                        "registration_s": float(np.median([r["registration_s"] for r in records
                                                           if "registration_s" in r])) if f.size else float("nan")})
    return records


def _occlusion(ct, glctx, views: int, shares) -> list:
    """The ``occlusion`` section: the bead target and the ChArUco board on the same 512² views with at least
    :data:`MIN_POSITIONS` code positions in the field, under the same opaque occluders (module docstring)."""
    from ..carm.charuco import CharucoTarget

    simulator = XraySimulator(ct, carm=CArm((512, 512), (0.45, 0.45), 1000.0, 750.0), supersampling=2, glctx=glctx)
    try:
        rows = _occlusion_views(simulator, occlusion_specs(simulator, views, seed=3), shares, CharucoTarget())
    finally:
        simulator.release()
    return _occlusion_summary(rows)


def occlusion_specs(simulator: XraySimulator, n: int, seed: int, min_positions: int = MIN_POSITIONS) -> list:
    """``n`` random views without a probe (:func:`random_specs`, ``probe=0``) that have at least ``min_positions``
    code positions in their field (geometry only), each with an occluder angle (degrees)."""
    from ..carm.occlusion import positions_in_field

    rng = np.random.default_rng(seed)
    out = []
    for batch in range(10):
        for spec in random_specs(4 * n, seed=seed * 1000 + batch, probe=0.0):
            if len(out) < n and positions_in_field(simulator, spec) >= min_positions:
                out.append((spec, float(rng.uniform(0.0, 360.0))))
        if len(out) == n:
            return out
    raise GlvolError(f"occlusion_specs: only {len(out)} of {40 * n} random views have {min_positions} code positions "
                     f"in the field of this detector")


def _occlusion_views(simulator: XraySimulator, specs, shares, board=None) -> list:
    """Per view and occluded share: the bead target's outcome (and the ChArUco board's, with ``board``) —
    the same view, the same occluder (:func:`glvol.carm.occlusion.occluded_spec`), the same noise."""
    from ..carm.occlusion import occluded_spec, position_visibility

    rows = []
    for k, (spec, angle) in enumerate(specs):
        for share in shares:
            s = occluded_spec(simulator, spec, share, angle)
            view = simulator.simulate(s)
            pv = position_visibility(view)
            r = evaluate_view(view)
            base = {"view": k, "share": share, "positions_in_field": pv["positions_in_field"],
                    "occluded_share": pv["occluded_share"], "beads_visible": r["beads_visible"]}
            rows.append({**base, "target": "beads", "outcome": r["outcome"], "reason": r.get("reason", ""),
                         "source_mm": r.get("source_error_mm", float("nan")),
                         "rotation_deg": r.get("rotation_error_deg", float("nan")), "time_s": r["time_s"],
                         "wrong_correspondences": r.get("wrong_correspondences", 0),
                         "coverage": r.get("coverage", float("nan")), "rival_coverage": r.get("rival_coverage", float("nan"))})
            if board is not None:
                from ..carm.charuco import evaluate_charuco

                c = evaluate_charuco(simulator, board, s)
                rows.append({**base, "target": "charuco", **c})
    return rows


def _occlusion_summary(rows) -> list:
    """One record per target and occluded share: views, decoded (posed), wrong poses, errors, time."""
    out = []
    for target in ("beads", "charuco"):
        for share in sorted({r["share"] for r in rows}):
            pick = [r for r in rows if r["target"] == target and r["share"] == share]
            if not pick:
                continue
            posed = [r for r in pick if r["outcome"] == "pose"]
            wrong = [r for r in posed if r["source_mm"] > WRONG_POSE_MM or r["rotation_deg"] > WRONG_POSE_DEG]
            med = (lambda key: float(np.median([r[key] for r in posed])) if posed else float("nan"))
            refusals = {}
            for r in pick:
                if r["outcome"] != "pose":
                    key = r["reason"].split(":")[0]
                    refusals[key] = refusals.get(key, 0) + 1
            out.append({"section": "occlusion", "target": target, "share": share, "views": len(pick),
                        "positions_in_field_median": float(np.median([r["positions_in_field"] for r in pick])),
                        "occluded_share_median": float(np.median([r["occluded_share"] for r in pick])),
                        "posed": len(posed), "success": len(posed) / len(pick), "wrong_poses": len(wrong),
                        "refused": "; ".join(f"{k} {v}" for k, v in sorted(refusals.items())) or "-",
                        "source_mm_median": med("source_mm"), "rotation_deg_median": med("rotation_deg"),
                        "time_ms_median": 1e3 * med("time_s")})
    return out


def plot(records: list, out_dir) -> list:
    """PNG plots (matplotlib, if installed): accuracy against time for the TV-L1 iterations, decode success and pose
    error against the occluded share (beads and ChArUco), final against initial mTRE of the registration."""
    from pathlib import Path

    plt = pyplot("carm")
    if plt is None:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        written.append(str(save_figure(fig, out_dir / name)))

    summary = [r for r in records if r.get("section") == "summary"]
    if summary:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for r in summary:
            ax.plot(r["total_ms_median"], r["source_mm_median"], "o")
            ax.annotate(f"{r['denoise_iterations']} it.", (r["total_ms_median"], r["source_mm_median"]),
                        textcoords="offset points", xytext=(4, 4))
        ax.set_xlabel("pose from one image, median ms")
        ax.set_ylabel("source error, median mm")
        ax.set_title("TV-L1 iterations: accuracy against time")
        save(fig, "carm_denoise.png")
    occlusion = [r for r in records if r.get("section") == "occlusion"]
    if occlusion:
        fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8))
        for target, marker in (("beads", "o-"), ("charuco", "s--")):
            rows = sorted((r for r in occlusion if r["target"] == target), key=lambda r: r["share"])
            if rows:
                share = [r["occluded_share_median"] for r in rows]
                a.plot(share, [100 * r["success"] for r in rows], marker, label=target)
                b.plot(share, [r["source_mm_median"] for r in rows], marker, label=target)
        a.set_xlabel("occluded share of the positions in the field")
        a.set_ylabel("posed, % of views")
        b.set_xlabel("occluded share of the positions in the field")
        b.set_ylabel("source error of the posed, median mm")
        b.set_yscale("log")
        a.legend()
        fig.tight_layout()
        save(fig, "carm_occlusion.png")
    registration = [r for r in records if r.get("section") == "registration" and r.get("case") != "all"
                    and r.get("final_mtre_mm") is not None]
    if registration:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        ax.scatter([r["initial_mtre_mm"] for r in registration], [r["final_mtre_mm"] for r in registration])
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xlabel("initial mTRE, mm")
        ax.set_ylabel("final mTRE, mm")
        ax.set_yscale("log")
        ax.set_title("registration from the target's poses")
        save(fig, "carm_registration.png")
    return written
