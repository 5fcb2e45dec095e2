"""``glvol bench access``: path safety (thesis 6.3, Algorithm 4) — the brute-force kernel, the fast method
(glvol.access.fast) and the float64 numpy reference.

Section "scaling": synthetic ball cases (a ball target of radius 1.5-4 mm on 0.5 mm voxels, so m
surface elements from tens to about a thousand; an impassable and a vulnerable ball around it; the
ROI sphere of radius R at 1 mm, so n = 2R + 1 output voxels a side), every value kind. Per case and
method the median time of several runs (the reference: one), and the work n_roi · m (ROI voxels times
elements): Algorithm 4's O(n³ · m) growth is the straight line of ``access_scaling.png``.

Section "accuracy": one synthetic case (a 4 mm ball target of 1,182 elements between two blockers),
the knobs one at a time against time:

* ``step``: γ, 2γ, 4γ against the brute force at γ / 2;
* ``spacing``: h and 2h, trilinear at the voxels of h / 2, against h / 2 (at the points both grids
  share the values are equal: each voxel is computed on its own; what a coarser output loses is
  the resolution of the shadow boundaries);
* ``margin``: 0, 2.5, 5, 7.5 mm against the default 5 mm (an effect, not an error: how many voxels
  change class);
* the fast method's own knobs (``cluster_mm``, ``svv_band``, ``coarse_stride``, ``skip_empty``), each
  varied from the defaults, against the brute force on the same case and in the same run.

Errors: class changes (% of ROI voxels whose safe / medium / unsafe class differs), SVV's largest
difference (points), the blocking kinds' largest difference relative to each kind's largest value.

Section "chest": the chest CT liver case of the issue (TotalSegmentator labels, the liver-RFA preset,
a 2 cm synthetic lesion in the liver, seed 0, output spacing 2 mm) at an ROI the brute force can
finish here (r = 30 mm, 31³; ``--quick``: r = 20 mm, SVV only; ``--full``: r = 40 mm, 41³): the
preprocessing and the path-safety stage by each method, with the speedup and the class changes of the
fast method against the brute force of the same run; then, on the fast method's SVV, each later stage
of the case end to end with its time (:func:`chest_views`): area safety, a trajectory's scores, loading
the CT, the 3D view (``--quick`` 96², default 256², ``--full`` 384²) and the axial, coronal and sagittal
MPR slices (``--quick`` 80 mm at 1 mm, else 160 mm at 0.5 mm). Skipped (a note row) when the chest CT
is not installed.

``--quick`` (about a minute): the smallest sizes of each section, one timed run per setting.
"""
from __future__ import annotations

import statistics
import time
import warnings

import numpy as np

from .report import pyplot, save_figure

#: Column sets of the printed tables, per section.
COLUMNS = {
    "scaling": ["case", "n", "roi_voxels", "elements", "work", "method", "median_s", "speedup_vs_brute",
                "clustered", "class_changes_percent"],
    "accuracy": ["knob", "value", "method", "n", "median_s", "speedup_vs_brute", "compared_voxels",
                 "class_changes_percent", "svv_max_points", "blocking_max_rel", "note"],
    "chest": ["stage", "kinds", "n", "roi_voxels", "elements", "method", "seconds", "speedup_vs_brute",
              "class_changes", "class_changes_percent", "svv_max_points", "blocking_max_rel", "clusters",
              "band_voxels", "note"],
}


def _grid(shape, spacing, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.diag(np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)))
    m[:3, 3] = np.asarray(centre, dtype=np.float64) - m[:3, :3] @ ((np.asarray(shape) - 1) / 2.0)
    return m


def _ball(shape, m, centre, radius) -> np.ndarray:
    idx = np.stack(np.meshgrid(*[np.arange(n, dtype=np.float64) for n in shape], indexing="ij"), axis=-1)
    return np.linalg.norm(idx @ m[:3, :3].T + m[:3, 3] - np.asarray(centre, dtype=np.float64), axis=-1) <= radius


def ball_case(target_radius_mm: float, roi_radius_mm: float, spacing_mm: float = 1.0, step_mm: float = 0.5,
              margin_mm: float = 1.0):
    """A ball target at the origin (0.5 mm voxels) between an impassable and a vulnerable ball."""
    from .. import access

    t_shape = (int(2 * np.ceil(target_radius_mm / 0.5) + 5),) * 3
    t_grid = _grid(t_shape, 0.5)
    target = access.target_from_mask(_ball(t_shape, t_grid, (0, 0, 0), target_radius_mm), name="ball",
                                     world_from_voxel=t_grid)
    side = int(2 * np.ceil(roi_radius_mm + margin_mm + 4.0)) + 1
    b_grid = _grid((side,) * 3, 1.0)
    place = roi_radius_mm / 12.0
    blockers = [access.blocker_from_mask(_ball((side,) * 3, b_grid, c, r), level, name=name, world_from_voxel=b_grid)
                for name, c, r, level in (("bone", (8.0 * place, 2.0 * place, 0), 2.5 * place, 3),
                                          ("vessel", (-7.0 * place, -4.0 * place, 3.0 * place), 2.0 * place, 2))]
    return access.prepare(target, blockers, margin_mm=margin_mm, roi_radius_mm=roi_radius_mm, spacing_mm=spacing_mm,
                          step_mm=step_mm)


def _median_s(fn, repeats: int) -> tuple:
    """(median seconds, last result) of ``repeats`` runs."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def compare(out: dict, ref: dict, roi=None) -> dict:
    """Class changes, SVV's largest difference and the blocking kinds' largest relative difference of
    ``out`` against ``ref`` (PathSafety dicts) over ``roi`` (default the reference's ROI)."""
    from ..access import classes

    first = next(iter(ref.values()))
    roi = first.in_roi if roi is None else roi
    row = {"compared_voxels": int(np.count_nonzero(roi))}
    if not row["compared_voxels"]:
        return row
    if "svv" in ref and "svv" in out:
        a, b = out["svv"].values[roi], ref["svv"].values[roi]
        changed = classes.svv_classes(a) != classes.svv_classes(b)
        row.update(class_changes=int(changed.sum()), class_changes_percent=100.0 * float(changed.mean()),
                   svv_max_points=float(np.max(np.abs(a - b))) if len(a) else 0.0)
    worst = 0.0
    for kind in ("isbv", "ivbv", "bvv"):
        if kind in ref and kind in out:
            b = ref[kind].values[roi]
            top = float(np.max(np.abs(b))) if len(b) else 0.0
            if top > 0:
                worst = max(worst, float(np.max(np.abs(out[kind].values[roi] - b))) / top)
    if any(k in ref for k in ("isbv", "ivbv", "bvv")):
        row["blocking_max_rel"] = worst
    return row


def _fast(case, kinds, glctx, **options):
    """The fast method with its report; fallback warnings are kept in the report (and the row's note)."""
    from ..access import fast, refine

    report = refine.RefinementReport()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fast.FastMethodWarning)
        out = fast.path_safety_fast(case, kinds, glctx=glctx, report=report, **options)
    return out, report


#: The fast method's cluster cell in the scaling section, mm (its default, two output spacings, leaves
#: fewer than MIN_CLUSTERS clusters of these small targets: it would fall back to skipping alone).
SCALING_CLUSTER_MM = 1.0

#: Per mode: the scaling section's target radii and ROI radii (mm), the accuracy section's ROI and
#: output spacing (mm) and knob values, the chest ROI (mm) and kinds, and the timed runs per setting.
SIZES = {
    "quick": {"targets": (1.5, 2.5), "rois": (3.0, 5.0), "accuracy": (6.0, 2.0), "repeats": 1,
              "knobs": {"step_mm": (0.5, 1.0), "margin_mm": (0.0, 5.0), "cluster_mm": (0.0, 1.5),
                        "svv_band": (0.0, 10.0), "coarse_stride": (1, 2), "skip_empty": (False, True)},
              "chest": (20.0, [["svv"]], False, {"view_px": 96, "mpr_size_mm": 80.0, "mpr_pixel_mm": 1.0})},
    "default": {"targets": (1.5, 2.5, 4.0), "rois": (4.0, 6.0, 8.0), "accuracy": (8.0, 2.0), "repeats": 3,
                "knobs": {"step_mm": (0.5, 1.0, 2.0), "margin_mm": (0.0, 2.5, 5.0, 7.5),
                          "cluster_mm": (0.0, 1.0, 1.5, 2.0),
                          "svv_band": (0.0, 5.0, 10.0, 20.0), "coarse_stride": (1, 2, 4), "skip_empty": (False, True)},
                "chest": (30.0, [["svv"], None], True, {"view_px": 256, "mpr_size_mm": 160.0, "mpr_pixel_mm": 0.5})},
}
SIZES["full"] = {**SIZES["default"], "rois": (4.0, 6.0, 8.0, 12.0),
                 "chest": (40.0, [["svv"], None], True, {"view_px": 384, "mpr_size_mm": 160.0, "mpr_pixel_mm": 0.5})}


def run_scaling(glctx, targets, rois, repeats: int, reference_work: float = 2e6) -> list:
    """The scaling section: every (target radius, ROI radius) pair; the numpy reference where
    n_roi · m <= ``reference_work`` (it costs about 0.35 µs per ray sample)."""
    from ..access import gpu, reference

    records = []
    for rt in targets:
        for rr in rois:
            case = ball_case(rt, rr)
            n, m = int(case.grid.shape[0]), int(case.target.surface.count)
            roi = int(case.grid.in_roi().sum())
            base = {"section": "scaling", "case": f"ball r {rt:g} mm, ROI {rr:g} mm", "n": n, "roi_voxels": roi,
                    "elements": m, "work": roi * m}
            gpu.path_safety(case, glctx=glctx)  # compile, warm up
            t_brute, brute = _median_s(lambda: gpu.path_safety(case, glctx=glctx), repeats)
            records.append({**base, "method": "brute force (Alg. 4)", "median_s": t_brute, "speedup_vs_brute": 1.0})
            t_fast, (out, report) = _median_s(lambda: _fast(case, None, glctx, cluster_mm=SCALING_CLUSTER_MM), repeats)
            records.append({**base, "method": f"fast ({SCALING_CLUSTER_MM:g} mm clusters)", "median_s": t_fast,
                            "speedup_vs_brute": t_brute / t_fast, "clustered": report.cluster_mm > 0,
                            **compare(out, brute)})
            if roi * m <= reference_work:
                t_ref, _ = _median_s(lambda: reference.path_safety(case), 1)
                records.append({**base, "method": "numpy reference", "median_s": t_ref,
                                "speedup_vs_brute": t_brute / t_ref})
    return records


def _knob_rows(knob, values, make, baseline, glctx, repeats, kinds=None) -> list:
    """One row per value: ``make(value)`` -> (case, options or None for the brute force)."""
    from ..access import gpu

    rows = []
    for value in values:
        case, options = make(value)
        if options is None:
            gpu.path_safety(case, kinds, glctx=glctx)
            seconds, out = _median_s(lambda: gpu.path_safety(case, kinds, glctx=glctx), repeats)
            note, method = "", "brute force"
        else:
            seconds, (out, report) = _median_s(lambda: _fast(case, kinds, glctx, **options), repeats)
            note, method = "; ".join(report.fallbacks), "fast"
        ref, t_ref = baseline(value)
        rows.append({"section": "accuracy", "knob": knob, "value": value, "method": method,
                     "n": int(case.grid.shape[0]),
                     "median_s": seconds, "speedup_vs_brute": t_ref / seconds if t_ref else None, "note": note,
                     **compare(out, ref)})
    return rows


class _Restricted:
    """A PathSafety's values at a subset of a finer grid's points (for compare)."""

    def __init__(self, values, in_roi):
        self.values, self.in_roi = values, in_roi


def _upsampled(result, coarse_grid, fine_grid):
    """``result`` (on ``coarse_grid``) trilinear at the voxels of ``fine_grid`` (same centre and axes; NaN
    where a neighbour lies outside the coarse ROI or grid)."""
    from scipy import ndimage

    ratio = float(coarse_grid.spacing[0] / fine_grid.spacing[0])
    fine_n, coarse_n = np.asarray(fine_grid.shape), np.asarray(coarse_grid.shape)
    axes = [(n_c - 1) / 2.0 + (np.arange(n_f) - (n_f - 1) / 2.0) / ratio for n_f, n_c in zip(fine_n, coarse_n)]
    coords = np.stack(np.meshgrid(*axes, indexing="ij"), axis=0)
    values = ndimage.map_coordinates(result.values, coords, order=1, mode="constant", cval=np.nan)
    return _Restricted(values, np.isfinite(values))


def run_accuracy(glctx, roi_mm: float, h: float, knobs: dict, repeats: int, target_r: float = 4.0) -> list:
    """The accuracy section on a ball case (ROI ``roi_mm`` at ``h``), ``knobs``: name -> values."""
    from ..access import gpu

    def case_of(**kw):
        options = dict(spacing_mm=h, step_mm=0.5, margin_mm=1.0)
        options.update(kw)
        return ball_case(target_r, roi_mm, **options)

    default = case_of()
    brute_t, brute = _median_s(lambda: gpu.path_safety(default, glctx=glctx), repeats)
    records = []
    # step: against γ / 2
    fine_step = gpu.path_safety(case_of(step_mm=0.25), glctx=glctx)
    records += _knob_rows("step_mm", knobs["step_mm"], lambda v: (case_of(step_mm=v), None),
                          lambda v: (fine_step, None), glctx, repeats)
    # output spacing: trilinear upsampling of the coarser result against h / 2 at its voxels (at the
    # points both grids share the values are the same: every voxel is computed on its own)
    fine_h = case_of(spacing_mm=h / 2)
    fine_h_out = gpu.path_safety(fine_h, glctx=glctx)
    for v in (h, 2 * h):
        case = case_of(spacing_mm=v)
        gpu.path_safety(case, glctx=glctx)
        seconds, out = _median_s(lambda: gpu.path_safety(case, glctx=glctx), repeats)
        up = {k: _upsampled(out[k], case.grid, fine_h.grid) for k in out}
        roi = fine_h_out["svv"].in_roi & np.isfinite(up["svv"].values)
        records.append({"section": "accuracy", "knob": "spacing_mm", "value": v, "method": "brute force",
                        "n": int(case.grid.shape[0]), "median_s": seconds,
                        "note": f"trilinear to {h / 2:g} mm, against it", **compare(up, fine_h_out, roi=roi)})
    # margin: the effect against the default 5 mm
    at5 = gpu.path_safety(case_of(margin_mm=5.0), glctx=glctx)
    margins = _knob_rows("margin_mm", knobs["margin_mm"], lambda v: (case_of(margin_mm=v), None),
                         lambda v: (at5, None), glctx, repeats)
    for r in margins:
        r["note"] = "effect against 5 mm"
    records += margins
    # the fast method's knobs, each from the defaults, against the brute force of the same case
    for knob in ("cluster_mm", "svv_band", "coarse_stride", "skip_empty"):
        values = knobs[knob]
        extra = {} if knob == "cluster_mm" else {"cluster_mm": 1.5}
        records += _knob_rows(knob, values, lambda v, knob=knob, extra=extra: (default, {**extra, knob: v}),
                              lambda v: (brute, brute_t), glctx, repeats)
    records.append({"section": "accuracy", "knob": "-", "value": "-", "method": "brute force",
                    "n": int(default.grid.shape[0]), "median_s": brute_t, "speedup_vs_brute": 1.0,
                    "note": f"the baseline: ball r {target_r:g} mm ({default.target.surface.count} elements), "
                            f"ROI {roi_mm:g} mm at {h:g} mm"})
    return records


def chest_case(roi_radius_mm: float, spacing_mm: float = 2.0):
    """The issue's chest-CT liver case: (case, preprocessing seconds)."""
    from .. import access, datasets

    start = time.perf_counter()
    labels = datasets.volume("chest_labels")
    lesion = access.synthetic_lesion(access.label_region(labels, 5), 20.0, seed=0)
    blocker = access.blocker_from_labels(labels, access.chest_rfa_table())
    case = access.prepare(lesion.target, [blocker], roi_radius_mm=roi_radius_mm, spacing_mm=spacing_mm)
    return case, time.perf_counter() - start


#: A label gets a mesh in the chest section's 3D view when at least this many of its voxels lie in the view's cube.
VIEW_LABEL_VOXELS = 100


def _view_labels(labels, centre, radius) -> dict:
    """Name → label of the liver-RFA preset's vulnerable and impassable labels (level > 0) with at least
    :data:`VIEW_LABEL_VOXELS` voxels within the cube of half-side ``radius`` around ``centre``."""
    from .. import access
    from ..access.view import view_crop

    table = access.chest_rfa_table()
    lo, hi = view_crop(labels, (centre, radius))
    values, counts = np.unique(labels.data[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]], return_counts=True)
    return {table.names.get(int(v), f"label{int(v)}"): int(v) for v, n in zip(values, counts)
            if v and n >= VIEW_LABEL_VOXELS and table.levels.get(int(v), table.default) > 0}


def chest_views(case, svv, base: dict, view_px: int, mpr_size_mm: float, mpr_pixel_mm: float,
                backend: str = None) -> list:
    """The chest section's stages after path safety (thesis 6.2.3, 6.2.4, Table 6.2), each timed through
    the public API on the fast method's SVV volume ``svv``: area safety (``area_safety`` with
    ``path_safety_criterion``), a needle's scores (``trajectory_score``, through the largest safe
    cluster's deepest vertex), loading the CT for the views, the label meshes of the vulnerable and
    impassable structures in view (``view.write_label_meshes``), the 3D view (``view.write_scene`` and
    ``view.render_scene`` at ``view_px``², the CT, the emission-only SVV, the label meshes and the
    translucent area mesh),
    and the axial, coronal and sagittal MPR slices (``mpr.render_slice``: CT, labels, SVV, contour) of
    ``mpr_size_mm`` at ``mpr_pixel_mm``. Rows of ``base`` with the stage, its seconds and a note."""
    import tempfile
    from pathlib import Path

    from .. import access, datasets, io
    from ..access import mpr, view

    rows = []

    def row(stage, seconds, note, **extra):
        rows.append({**base, "stage": stage, "kinds": "svv", "method": "-", "seconds": seconds, "note": note, **extra})

    start = time.perf_counter()
    geometry = access.area_safety(case.target, access.path_safety_criterion(svv))
    s = geometry.summary()
    row("area safety", time.perf_counter() - start,
        f"{s['vertices']} vertices, {s['safe_vertices']} safe, {s['clusters']} clusters, "
        f"{geometry.distance_mm:.3g} mm extrusion", clusters=s["clusters"])
    centre = geometry.ellipsoid.centre_world
    if s["clusters"]:
        i = geometry.deepest_vertex(0)
        entry = geometry.base_world[i] + 0.9 * geometry.extrusion_mm[i] * geometry.normals_world[i]
        start = time.perf_counter()
        score = access.trajectory_score(entry, centre, {"svv": svv}, geometry)
        row("trajectory", time.perf_counter() - start,
            f"through cluster {score.cluster}: path safety {score.path_safety['svv']:.1f} %, area safety "
            f"{score.area_safety_percent:.1f} %")
    else:
        row("trajectory", 0.0, "skipped: no safe cluster")
    start = time.perf_counter()
    ct_path = datasets.path("chest_ct")
    ct = io.load_volume(ct_path)
    labels = datasets.volume("chest_labels")
    row("load CT + labels", time.perf_counter() - start, "for the views (label meshes, the MPR overlay)")
    view_radius = 1.5 * svv.grid.radius_mm
    with tempfile.TemporaryDirectory(prefix="glvol-bench-access-") as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        wanted = _view_labels(labels, centre, view_radius)
        meshes = view.write_label_meshes(tmp, labels, wanted, around=(centre, view_radius))
        row("label meshes", time.perf_counter() - start,
            f"{len(meshes)} vulnerable or impassable labels within {view_radius:g} mm: {', '.join(wanted)}")
        start = time.perf_counter()
        io.save_volume(view.view_volume(svv, patient_frame=ct.patient_frame), tmp / "safety.nii.gz")
        geometry.save_ply(tmp / "area.ply")
        view.write_scene(tmp / "view.toml", safety_path=tmp / "safety.nii.gz", kind=svv.kind, centre_world=centre,
                         roi_radius_mm=svv.grid.radius_mm, ct_path=ct_path, area_path=tmp / "area.ply",
                         view_radius_mm=view_radius, width=view_px, height=view_px, label_meshes=meshes)
        written = time.perf_counter() - start
        stats = view.render_scene(tmp / "view.toml", tmp / "view.png", backend=backend)
        seconds = time.perf_counter() - start
        render_s = stats["timings_ms"]["total"] / 1000
        row("3D view", seconds,
            f"{view_px}x{view_px}: files {written:.2f} s, scene load + upload {seconds - written - render_s:.2f} s, "
            f"render {render_s:.2f} s (CT, emission-only SVV, area mesh, {len(meshes)} label meshes)")
    layers = mpr.Layers(grey=(ct.data, ct.object_from_voxel), labels=((labels.data, labels.object_from_voxel),),
                        safety=svv, area=geometry)
    for name, plane in mpr.standard_planes(centre, mpr_size_mm, mpr_pixel_mm).items():
        start = time.perf_counter()
        image = mpr.render_slice(plane, layers)
        row(f"MPR {name}", time.perf_counter() - start, f"{image.shape[1]}x{image.shape[0]} px at {mpr_pixel_mm:g} mm")
    return rows


def run_chest(glctx, radius: float, kinds_list, stride_row: bool, views: dict = None, backend: str = None) -> list:
    """The chest section: the ROI radius (mm), the kind sets, whether to add a coarse-to-fine row, and
    the sizes of the stages after path safety (:func:`chest_views`'s keywords; None: path safety only)."""
    from ..access import gpu

    try:
        case, prep_s = chest_case(radius)
    except Exception as exc:  # the chest CT is an optional dataset
        return [{"section": "chest", "stage": "-", "note": f"skipped: {type(exc).__name__}: {exc}"}]
    roi = int(case.grid.in_roi().sum())
    base = {"section": "chest", "n": int(case.grid.shape[0]), "roi_voxels": roi, "elements": case.target.surface.count}
    records = [{**base, "stage": "preprocess", "kinds": "-", "method": "-", "seconds": prep_s,
                "note": f"ROI {radius:g} mm, output 2 mm, step {case.step_mm:.3g} mm"}]
    configs = [("fast", {})] + ([("fast, stride 4", {"coarse_stride": 4})] if stride_row else [])
    svv = None  # the fast method's SVV volume, for the stages after path safety
    for kinds in kinds_list:
        label = ",".join(kinds) if kinds else "all four"
        stats = gpu.RunStats()
        start = time.perf_counter()
        brute = gpu.path_safety(case, kinds, glctx=glctx, stats=stats)
        t_brute = time.perf_counter() - start
        records.append({**base, "stage": "path safety", "kinds": label, "method": "brute force (Alg. 4)",
                        "seconds": t_brute, "speedup_vs_brute": 1.0, "note": f"{stats.chunks} dispatches"})
        for name, options in configs:
            start = time.perf_counter()
            out, report = _fast(case, kinds, glctx, **options)
            seconds = time.perf_counter() - start
            records.append({**base, "stage": "path safety", "kinds": label, "method": name, "seconds": seconds,
                            "speedup_vs_brute": t_brute / seconds, "clusters": report.cluster_elements,
                            "band_voxels": report.band_voxels, "note": "; ".join(report.fallbacks),
                            **compare(out, brute)})
            if name == "fast" and svv is None and "svv" in out:
                svv = out["svv"]
    if views is not None:
        records += (chest_views(case, svv, base, backend=backend, **views) if svv is not None else
                    [{**base, "stage": "views", "note": "skipped: no SVV volume (the kinds computed hold no svv)"}])
    return records


def run(quick=False, full=False, backend=None):
    from ..gl.context import shared_context
    from .report import machine

    glctx = shared_context(backend)
    glctx.make_current()
    sizes = SIZES["quick" if quick else "full" if full else "default"]
    sections = [lambda: run_scaling(glctx, sizes["targets"], sizes["rois"], sizes["repeats"],
                                    2e5 if quick else 2e6),
                lambda: run_accuracy(glctx, *sizes["accuracy"], sizes["knobs"], sizes["repeats"]),
                lambda: run_chest(glctx, *sizes["chest"], backend=backend)]
    records = []
    for section in sections:
        start = machine()["load_average"]
        rows = section()
        end = machine()["load_average"]
        for r in rows:
            r["load_average"] = [start[0] if start else None, end[0] if end else None]
        records += rows
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """``access_scaling.png`` (time against n_roi · m, log-log, per method) and ``access_knobs.png``
    (class changes against time for the fast method's knobs)."""
    from pathlib import Path

    plt = pyplot("access")
    if plt is None:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        written.append(str(save_figure(fig, out_dir / name)))

    scaling = [r for r in records if r.get("section") == "scaling"]
    if scaling:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for method in dict.fromkeys(r["method"] for r in scaling):
            rows = sorted((r for r in scaling if r["method"] == method), key=lambda r: r["work"])
            ax.loglog([r["work"] for r in rows], [r["median_s"] for r in rows], "o-", label=method)
        ax.set_xlabel("ROI voxels × target elements (n³ · m)")
        ax.set_ylabel("time (s)")
        ax.set_title("path safety: O(n³ · m) growth")
        ax.legend()
        fig.tight_layout()
        save(fig, "access_scaling.png")
    knobs = [r for r in records if r.get("section") == "accuracy" and r.get("method") == "fast"]
    if knobs:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for knob in dict.fromkeys(r["knob"] for r in knobs):
            rows = [r for r in knobs if r["knob"] == knob]
            changes = [r.get("class_changes_percent", 0.0) for r in rows]
            ax.plot([r["median_s"] for r in rows], changes, "o-", label=knob)
            for r in rows:
                ax.annotate(str(r["value"]), (r["median_s"], r.get("class_changes_percent", 0.0)), fontsize=7)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("class changes (% of ROI voxels)")
        ax.set_title("fast method: accuracy against time")
        ax.legend()
        fig.tight_layout()
        save(fig, "access_knobs.png")
    return written
