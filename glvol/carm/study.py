"""The image-to-pose chain measured on simulated views against their ground truth (docs/carm.md, issue 14).

:func:`evaluate` runs :func:`glvol.carm.image_pose.pose_from_image` on every simulated view and
records the outcome (the pose, or the stage and reason of the refusal), the errors against the
truth (source and isocentre position in mm, rotation in degrees, detection error in pixels) and
the time per stage; :func:`summarize` condenses the records into the numbers docs/carm.md quotes.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from .. import validation
from ..errors import TargetDecodeError, TargetPoseError
from .image_pose import STAGES, pose_from_image
from .simulate import SimulatedView, ViewSpec, XraySimulator

__all__ = ["evaluate", "evaluate_view", "summarize", "rotation_deg"]


#: A pose this far from the truth (source mm, rotation degrees) counts as a wrong pose reported as good.
WRONG_POSE_MM, WRONG_POSE_DEG = 5.0, 1.0


def rotation_deg(a, b) -> float:
    """Angle of the rotation between the rotation parts of two (4, 4) matrices, degrees."""
    r = np.asarray(a)[:3, :3] @ np.asarray(b)[:3, :3].T
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def evaluate_view(view: SimulatedView, repeats: int = 1, **options) -> dict:
    """One record: the view's parameters, the outcome of :func:`pose_from_image` and its errors.

    ``repeats`` runs of a pose give each stage's least time (the run least disturbed by other work on a
    shared machine); ``options`` go to :func:`pose_from_image` (``denoise_iterations``, ``orientations`` …).
    """
    validation.instance(view, "evaluate_view view", SimulatedView)
    repeats = validation.integer(repeats, "evaluate_view repeats", lo=1)
    b = view.beads
    spec = view.spec
    record = {"lateral_deg": spec.lateral_deg, "craniocaudal_deg": spec.craniocaudal_deg,
              "field_fraction": spec.field_fraction, "i0": spec.i0, "probe": spec.probe is not None,
              "needle": spec.needle is not None, "beads_in_view": int(b["index"].size),
              "beads_visible": int(np.count_nonzero(b["visible"]))}
    t0 = time.perf_counter()
    try:
        result = pose_from_image(view.image, view.carm, view.target, view.distortion, view.world_from_target,
                                 **options)
    except TargetPoseError as exc:
        record.update(outcome="refused", error="pose", reason=str(exc), time_s=time.perf_counter() - t0)
        return record
    except TargetDecodeError as exc:
        record.update(outcome="refused", error="decode", reason=str(exc), time_s=time.perf_counter() - t0)
        return record
    times = dict(result.times_s)
    for _ in range(repeats - 1):
        again = pose_from_image(view.image, view.carm, view.target, view.distortion, view.world_from_target, **options)
        times = {k: min(v, again.times_s[k]) for k, v in times.items()}
    truth = view.carm
    distance, _ = cKDTree(result.detections.points_px).query(b["image_px"][b["visible"]]) if b["visible"].any() \
        else (np.zeros(0), None)
    found = distance < 1.0
    # a correspondence is wrong when the detection is the image of another bead than the one it was matched to
    owner = b["index"][cKDTree(b["image_px"]).query(result.detections.points_px[result.point_index])[1]] \
        if b["index"].size else np.full(result.point_index.size, -1)
    wrong = int(np.count_nonzero(owner != result.bead_index))
    # detections that are no bead: farther than 1 px from every bead on the detector
    false = int(np.count_nonzero(cKDTree(b["image_px"]).query(result.detections.points_px)[0] > 1.0)) \
        if b["index"].size else result.detections.count
    record.update(
        outcome="pose", time_s=times["total"], times_s={k: times[k] for k in STAGES},
        detect_steps_s=dict(result.detections.times_s),
        detected=result.detections.count, detected_within_1px=int(found.sum()),
        detection_error_px_median=float(np.median(distance[found])) if found.any() else float("nan"),
        correspondences=int(result.pose.correspondences), inliers=int(result.pose.inlier_count),
        wrong_correspondences=wrong, false_detections=false,
        rms_px=result.pose.rms_px, coverage=result.coverage, rival_coverage=result.rival_coverage,
        source_error_mm=float(np.linalg.norm(result.carm.source_world - truth.source_world)),
        isocentre_error_mm=float(np.linalg.norm(result.carm.isocentre_world - truth.isocentre_world)),
        rotation_error_deg=rotation_deg(result.world_from_carm, truth.world_from_carm),
        lines=result.lines, tilt_deg=result.tilt_deg)
    return record


def evaluate(simulator: XraySimulator, specs, **options) -> list:
    """:func:`evaluate_view` of ``simulator.simulate(spec)`` for every ViewSpec in ``specs`` (list of records)."""
    validation.instance(simulator, "evaluate simulator", XraySimulator)
    records = []
    for spec in specs:
        validation.instance(spec, "evaluate spec", ViewSpec)
        records.append(evaluate_view(simulator.simulate(spec), **options))
    return records


def _stats(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "max": float("nan")}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "max": float(v.max())}


def summarize(records) -> dict:
    """Success rates (over all views, and over views with ≥ 40 visible beads), wrong poses (beyond
    :data:`WRONG_POSE_MM` or :data:`WRONG_POSE_DEG`), refusals by reason, error
    statistics (median, 90th percentile, max) and the median time per stage of ``records``."""
    records = list(records)
    poses = [r for r in records if r["outcome"] == "pose"]
    many = [r for r in records if r["beads_visible"] >= 40]
    out = {"views": len(records), "poses": len(poses),
           "success": len(poses) / max(len(records), 1),
           "views_with_40_visible": len(many),
           "success_with_40_visible": sum(r["outcome"] == "pose" for r in many) / max(len(many), 1),
           "refusals": {}, "wrong_correspondences": sum(r["wrong_correspondences"] for r in poses),
           "wrong_poses": sum(r["source_error_mm"] > WRONG_POSE_MM or r["rotation_error_deg"] > WRONG_POSE_DEG
                              for r in poses),
           "false_detections": sum(r["false_detections"] for r in poses),
           "detected_within_1px": sum(r["detected_within_1px"] for r in poses),
           "visible_in_posed": sum(r["beads_visible"] for r in poses)}
    for r in records:
        if r["outcome"] != "pose":
            key = r["reason"].split(":")[0]
            out["refusals"][key] = out["refusals"].get(key, 0) + 1
    for key in ("source_error_mm", "isocentre_error_mm", "rotation_error_deg", "rms_px", "detection_error_px_median",
                "time_s"):
        out[key] = _stats(r[key] for r in poses)
    out["times_s"] = {s: float(np.median([r["times_s"][s] for r in poses])) if poses else float("nan")
                      for s in STAGES}
    return out
