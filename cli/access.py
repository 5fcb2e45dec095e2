"""``glvol access``: tumor accessibility (thesis Ch. 6), a thin layer over :mod:`glvol.access`.

``glvol access path-safety`` reads label maps and masks through the one loader
(:func:`glvol.io.load_volume`), builds the blocking field from a preset or a TOML level table, the
target from a label, a mask file or a synthetic lesion, runs the GPU kernel (brute force or the fast
method) and writes one NIfTI per value kind on the output grid (its ``world_from_voxel`` as the
affine, the inputs' patient frame) and a JSON summary, all or nothing.
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import sys
import time
from pathlib import Path

#: Value written outside the ROI sphere (every kind is >= 0 inside it).
OUTSIDE_ROI = -1.0

#: Exit code after Ctrl-C (128 + SIGINT, as a shell reports it).
INTERRUPTED = 130


def _kinds(text: str) -> list:
    from glvol.access import KINDS

    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in KINDS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected kinds from {','.join(KINDS)} separated by commas, got {text!r}")
    return list(dict.fromkeys(names))


def _mask_level(text: str) -> tuple:
    path, sep, level = text.rpartition("=")
    if not sep or not path or not level.strip().isdigit():
        raise argparse.ArgumentTypeError(f"expected FILE=LEVEL (a level number), got {text!r}")
    return path, int(level)


def _input_arguments(q, number) -> None:
    """The blocking structures and the target (path-safety and area-safety read the same case)."""
    from glvol.access import PRESETS

    inputs = q.add_argument_group("blocking structures")
    inputs.add_argument("--labels", metavar="FILE", help="label map (any volume file glvol reads, or a DICOM folder)")
    inputs.add_argument("--preset", choices=sorted(PRESETS), help="label -> vulnerability level preset for --labels")
    inputs.add_argument("--level-table", metavar="TOML", help="label -> level table for --labels (docs/access.md)")
    inputs.add_argument("--mask", action="append", type=_mask_level, default=[], metavar="FILE=LEVEL",
                        help="a binary blocking mask at a vulnerability level (repeatable)")
    target = q.add_argument_group("target (one of)")
    target.add_argument("--target-label", metavar="NAME|ID", help="a label of --labels (a structure name or number)")
    target.add_argument("--target-mask", metavar="FILE", help="a binary mask file")
    target.add_argument("--lesion", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                        help="a synthetic ellipsoidal lesion of this diameter inside --lesion-in")
    target.add_argument("--lesion-in", metavar="NAME|ID", help="with --lesion: the label of --labels it lies in")
    target.add_argument("--seed", type=number(int, lo=0), default=0, help="with --lesion: its seed (default 0)")


def add_parser(sub, number, backend_arg) -> None:
    """Declare ``glvol access`` and its subcommands on the top-level subparsers ``sub``."""
    from glvol.access.chunks import CHUNK_SECONDS
    from glvol.access.refine import COARSE_STRIDE

    p = sub.add_parser("access", help="tumor accessibility (thesis Ch. 6): path-safety volumes")
    actions = p.add_subparsers(dest="access_command", required=True)
    q = actions.add_parser("path-safety", help="path-safety volumes (SVV, ISBV, IVBV, BVV; thesis 6.2.2, Alg. 4) "
                                               "as NIfTI, and a JSON summary")
    q.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="output folder: <kind>.nii.gz per value kind and summary.json")
    _input_arguments(q, number)
    grid = q.add_argument_group("computation")
    grid.add_argument("--kinds", type=_kinds, default=None, metavar="K[,K...]",
                      help="value kinds: svv, isbv, ivbv, bvv (default all four)")
    grid.add_argument("--spacing", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                      help="output spacing (default the smallest input spacing)")
    grid.add_argument("--roi-radius", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                      help="ROI sphere radius around the target's centroid (default: the vulnerable structures' "
                           "bounding sphere)")
    grid.add_argument("--margin", type=number(float, lo=0.0), default=None, metavar="MM",
                      help="safety margin: Gaussian kernel radius (default 5)")
    grid.add_argument("--step", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                      help="ray step (default half the smallest input spacing)")
    grid.add_argument("--epsilon", type=number(float, lo=0.0, lo_open=True), default=None,
                      help="SVV's eps: the largest blocking integral that does not block (default 0.1)")
    grid.add_argument("--method", choices=["brute", "fast"], default="brute",
                      help="brute: Algorithm 4 on every voxel; fast: clustered target elements, empty-space "
                           "skipping, SVV near the class thresholds recomputed exactly (docs/access.md)")
    grid.add_argument("--coarse-stride", type=number(int, lo=1), default=1,
                      help=f"fast method: coarse-to-fine output with this cell side in voxels, a power of two "
                           f"(default 1: every voxel; {COARSE_STRIDE} is faster, but interpolated blocking values "
                           f"may be far off at single voxels: docs/access.md)")
    grid.add_argument("--chunk-seconds", type=number(float, lo=0.0, lo_open=True), default=CHUNK_SECONDS,
                      help=f"target duration of one GPU dispatch (default {CHUNK_SECONDS})")
    grid.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                      help="progress bar on stderr (default: when stderr is a terminal)")
    breathing = q.add_argument_group("respiration (thesis 6.5.1)")
    breathing.add_argument("--phases", type=number(int, lo=1), default=1, metavar="N",
                           help="breathing phases: a path is safe only if safe in every phase (default 1: no "
                                "breathing; the thesis uses 10-20)")
    breathing.add_argument("--amplitude", type=number(float, lo=0.0), default=None, metavar="MM",
                           help="with --phases: largest craniocaudal displacement (default 10)")
    breathing.add_argument("--falloff", type=number(float, lo=0.0, lo_open=True), default=None, metavar="MM",
                           help="with --phases: Gaussian falloff of the motion around the target (default 80)")
    q.add_argument("--workers", type=number(int, lo=0), metavar="N", help="brute method: the output voxels in chunks "
                   "as tasks on N local Dask worker processes (with --phases: each phase one task) (0: the tasks "
                   "in this process; docs/scale.md)")
    backend_arg(q)
    q.set_defaults(func=cmd_path_safety)
    _add_view_parsers(actions, number, backend_arg)


def _label(text: str, table, what: str) -> int:
    """A label given as a number or a structure name of ``table``'s names."""
    from glvol.errors import ValidationError

    if text.isdigit():
        return int(text)
    by_name = {name: label for label, name in table.names.items()} if table is not None else {}
    if text in by_name:
        return by_name[text]
    close = difflib.get_close_matches(text, list(by_name), n=3)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    source = "the level table's names" if by_name else "no name list (give a label number)"
    raise ValidationError(f"{what} {text!r} is not a structure of {source}{hint}")


def _inputs(args):
    """(labels Volume or None, level table or None, blockers, target, lesion or None) from the arguments."""
    from glvol import access, io
    from glvol.errors import ValidationError

    if args.labels is None and (args.preset or args.level_table):
        raise ValidationError("--preset and --level-table apply to --labels; give the label map with --labels FILE")
    if args.labels is not None and bool(args.preset) == bool(args.level_table):
        raise ValidationError("--labels needs exactly one of --preset NAME or --level-table TOML")
    targets = [args.target_label is not None, args.target_mask is not None, args.lesion is not None]
    if sum(targets) != 1:
        raise ValidationError("give exactly one target: --target-label, --target-mask or --lesion (with --lesion-in)")
    if (args.lesion is None) != (args.lesion_in is None):
        raise ValidationError("--lesion MM and --lesion-in LABEL go together")
    if (args.target_label is not None or args.lesion is not None) and args.labels is None:
        raise ValidationError("--target-label and --lesion-in name labels of --labels; give the label map")
    labels = table = None
    blockers = []
    if args.labels is not None:
        labels = io.load_volume(args.labels)
        table = access.PRESETS[args.preset]() if args.preset else access.level_table_from_toml(args.level_table)
        blockers.append(access.blocker_from_labels(labels, table))
    for path, level in args.mask:
        mask = io.load_volume(path)
        blockers.append(access.blocker_from_mask(mask, level, table.scale if table is not None else None,
                                                 name=Path(path).name))
    lesion = None
    if args.target_label is not None:
        target = access.target_from_labels(labels, _label(args.target_label, table, "--target-label"))
    elif args.target_mask is not None:
        target = access.target_from_mask(io.load_volume(args.target_mask))
    else:
        region = access.label_region(labels, _label(args.lesion_in, table, "--lesion-in"))
        lesion = access.synthetic_lesion(region, args.lesion, seed=args.seed)
        target = lesion.target
    return labels, blockers, target, lesion


def _summary(args, case, results, lesion, seconds: dict, stats, report) -> dict:
    import numpy as np

    from glvol.access import classes

    grid = case.grid
    kinds = {}
    for name, result in results.items():
        v = result.values[result.in_roi]
        kinds[name] = {"file": f"{name}.nii.gz", "title": result.kind.title, "unit": result.kind.unit,
                       "safe_is_high": result.kind.safe_is_high, "min": float(v.min()), "max": float(v.max()),
                       "mean": float(v.mean())}
    out = {
        "format": "glvol.access.path_safety/1",
        "method": args.method,
        "target": {"name": case.target.name, "voxels": case.target.voxel_count, "volume_mm3": case.target.volume_mm3,
                   "surface_elements": case.target.surface.count,
                   "centroid_mm": [float(v) for v in case.target.centroid_world]},
        "grid": {"shape": list(grid.shape), "spacing_mm": [float(v) for v in grid.spacing],
                 "roi_centre_mm": [float(v) for v in grid.centre_world], "roi_radius_mm": grid.radius_mm,
                 "roi_voxels": int(grid.in_roi().sum()), "outside_roi_value": OUTSIDE_ROI},
        "step_mm": case.step_mm, "svv_epsilon": case.svv_epsilon, "margin_mm": case.blocking.margin_mm,
        "clear_target": case.clear_target, "blockers": list(case.blocking.names),
        "kinds": kinds,
        "seconds": seconds,
        "gpu": {"chunks": stats.chunks, "dispatch_seconds": stats.seconds,
                "seconds_per_sample": stats.seconds_per_sample},
    }
    if "svv" in results:
        out["svv_classes"] = {"thresholds_percent": {"safe": classes.SVV_SAFE, "unsafe": classes.SVV_UNSAFE},
                              **classes.class_counts(classes.svv_classes(results["svv"].values))}
    if lesion is not None:
        out["lesion"] = {"diameter_mm": lesion.diameter_mm, "seed": lesion.seed, "region": lesion.region,
                         "centre_mm": [float(v) for v in lesion.centre_world],
                         "semi_axes_mm": [float(v) for v in lesion.semi_axes_mm]}
    if report is not None:
        out["fast"] = {"coarse_stride": args.coarse_stride, "exact_voxels": report.exact_voxels,
                       "exact_share": report.exact_share, "levels": report.levels}
    return json.loads(json.dumps(out, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))


def cmd_path_safety(args):
    from glvol import access, io
    from glvol.access import gpu, refine
    from glvol.gl.context import shared_context

    out_dir = Path(args.output)
    kinds = args.kinds or list(access.KINDS)
    if args.phases == 1 and (args.amplitude is not None or args.falloff is not None):
        from glvol.errors import ValidationError

        raise ValidationError("--amplitude and --falloff shape the breathing motion; give --phases N (N > 1) too")
    breathing = None
    paths = [out_dir / f"{k}.nii.gz" for k in kinds] + [out_dir / "summary.json"]
    for p in paths:  # before the work, not after it
        io.check_output_path(p)
    seconds = {}
    stats, report = gpu.RunStats(), None
    try:
        start = time.perf_counter()
        labels, blockers, target, lesion = _inputs(args)
        options = {}
        for key, value in (("spacing_mm", args.spacing), ("roi_radius_mm", args.roi_radius),
                           ("margin_mm", args.margin), ("step_mm", args.step), ("svv_epsilon", args.epsilon)):
            if value is not None:
                options[key] = value
        case = access.prepare(target, blockers, **options)
        seconds["prepare"] = time.perf_counter() - start
        glctx = shared_context(args.backend)
        start = time.perf_counter()
        run = dict(glctx=glctx, chunk_seconds=args.chunk_seconds, progress=args.progress, stats=stats)
        reports = []  # the fast method's report of each phase (one without --phases)
        if args.workers is not None:  # output chunks as Dask tasks (glvol.batch.access_tasks, docs/scale.md)
            from glvol.batch.access_tasks import cluster_compute

            compute = cluster_compute(args.workers, args.method, run, args.backend)
        elif args.method == "fast":
            def compute(c, k):
                reports.append(refine.RefinementReport())
                return refine.path_safety_fast(c, k, coarse_stride=args.coarse_stride, report=reports[-1], **run)
        else:
            def compute(c, k):
                return gpu.path_safety(c, k, **run)
        if args.phases > 1:
            results, breathing = _breathing_path_safety(args, target, blockers, options, kinds, compute, seconds,
                                                        stats)
            for entry, phase_report in zip(breathing["per_phase"], reports):
                entry["fast_exact_share"] = phase_report.exact_share
        else:
            results = compute(case, kinds)
        report = reports[0] if reports else None  # the summary's "fast" section: the reference phase
    except KeyboardInterrupt:
        print("glvol: interrupted; nothing written", file=sys.stderr)
        return INTERRUPTED
    seconds["path_safety"] = time.perf_counter() - start
    frame = getattr(labels, "patient_frame", None) if labels is not None else None
    summary = _summary(args, case, results, lesion, seconds, stats, report)
    if breathing is not None:
        summary["respiration"] = breathing
    with io.files.atomic_outputs(paths) as temps:
        for kind, tmp in zip(kinds, temps):
            io.save_volume(results[kind].as_volume(OUTSIDE_ROI, f"path safety ({kind})", frame), tmp)
        temps[-1].write_text(json.dumps(summary, indent=2) + "\n")
    print(f"glvol: path safety ({', '.join(kinds)}) on {'x'.join(map(str, case.grid.shape))} voxels "
          f"({summary['grid']['roi_voxels']} in the ROI) in {seconds['path_safety']:.1f} s -> {out_dir}", file=sys.stderr)
    return 0


def _breathing_path_safety(args, target, blockers, options: dict, kinds, compute, seconds: dict, stats=None) -> tuple:
    """Path safety over ``args.phases`` breathing phases (thesis 6.5.1), combined: safe only if safe in every phase.
    With ``--workers``: each phase one task on one cluster (glvol.batch.respiration_tasks)."""
    import numpy as np

    from glvol.access import classes, respiration

    motion = {}
    if args.amplitude is not None:
        motion["amplitude_mm"] = args.amplitude
    if args.falloff is not None:
        motion["falloff_mm"] = args.falloff
    breathing = respiration.Breathing(target.centroid_world, phases=args.phases, **motion)
    start = time.perf_counter()
    if args.workers is not None:
        from glvol.batch.cluster import ClusterSpec, note, open_cluster
        from glvol.batch.respiration_tasks import path_safety_breathing_tasks

        mode = {None: "auto", True: "bar", False: "quiet"}[args.progress]
        with open_cluster(ClusterSpec(workers=args.workers, backend=args.backend)) as cluster:
            note(f"path safety, {breathing.phases} phases as tasks: {cluster.description}", quiet=mode == "quiet")
            combined, per_phase = path_safety_breathing_tasks(
                target, blockers, breathing, kinds, cluster=cluster, backend=args.backend, progress=mode, stats=stats,
                chunk_seconds=args.chunk_seconds, **options)
    else:
        combined, per_phase = respiration.path_safety_breathing(target, blockers, breathing, kinds, compute=compute,
                                                                **options)
    seconds["phases"] = time.perf_counter() - start
    phases = []
    for k, result in enumerate(per_phase):
        entry = {"phase": k, "scale": breathing.scale(k)}
        if "svv" in result:
            entry["svv_classes"] = classes.class_counts(classes.svv_classes(result["svv"].values))
        phases.append(entry)
    first = next(iter(combined.values()))
    lost = int(np.count_nonzero(first.grid.in_roi() & ~first.in_roi))
    return combined, {"phases": breathing.phases, "roi_voxels_without_value": lost, "amplitude_mm": breathing.amplitude_mm,
                      "falloff_mm": breathing.falloff_mm, "direction": [float(v) for v in breathing.direction],
                      "centre_mm": [float(v) for v in breathing.centre_world], "per_phase": phases,
                      "combined": "worst of every phase (min SVV, max of the blocking kinds), warped back to the "
                                  "reference phase; NaN where a phase has no value"}


def _point(text: str) -> tuple:
    parts = text.replace(" ", "").split(",")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(abs(v) < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in mm (three numbers separated by commas), got {text!r}")
    return values


def _numbers(count: int, what: str):
    def parse(text: str) -> tuple:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return values

    parse.__name__ = what
    return parse


def _names(text: str) -> list:
    names = [t.strip() for t in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected NAME|ID[,NAME|ID...], got {text!r}")
    return names


def _planes(text: str) -> list:
    from glvol.access.mpr import ORIENTATIONS

    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    allowed = list(ORIENTATIONS) + ["oblique"]
    bad = [n for n in names if n not in allowed]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected planes from {','.join(allowed)} separated by commas, got {text!r}")
    return list(dict.fromkeys(names))


def _add_view_parsers(actions, number, backend_arg) -> None:
    """``area-safety``, ``trajectory``, ``mpr`` and ``view`` (thesis 6.2.3, 6.2.4, Table 6.2)."""
    from glvol.access import PRESETS, area, palette

    def path_safety_arg(q, required=True):
        q.add_argument("--path-safety", required=required, metavar="DIR",
                       help="the output folder of glvol access path-safety (<kind>.nii.gz, summary.json)")
        q.add_argument("--kind", default="svv", choices=["svv", "isbv", "ivbv", "bvv"],
                       help="which value kind to use (default svv)")

    def thresholds(q):
        q.add_argument("--safe-threshold", type=number(float, lo=0.0), default=None, metavar="V",
                       help="class threshold: SVV at and above it is safe (default 90); a blocking kind below it")
        q.add_argument("--unsafe-threshold", type=number(float, lo=0.0), default=None, metavar="V",
                       help="class threshold: SVV below it is unsafe (default 50); a blocking kind above it")

    q = actions.add_parser("area-safety", help="area-safety geometry (thesis 6.2.3) as PLY with per-vertex safety "
                                               "class, cluster and weight, and a JSON summary")
    q.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder: area_safety.ply, "
                                                                       "area_safety.json")
    _input_arguments(q, number)
    crit = q.add_argument_group("safety criterion (one of)")
    crit.add_argument("--path-safety", metavar="DIR", help="stop where this path-safety volume leaves the safe "
                                                           "class (the output folder of glvol access path-safety)")
    crit.add_argument("--kind", default="svv", choices=["svv", "isbv", "ivbv", "bvv"],
                      help="with --path-safety: the value kind (default svv)")
    crit.add_argument("--threshold", type=number(float, lo=0.0), default=None, metavar="V",
                      help="with --path-safety: SVV below it is unsafe (default 90); a blocking kind above it "
                           "(required for those)")
    crit.add_argument("--blocking", type=number(float, lo=0.0), default=None, metavar="B",
                      help=f"instead: stop where the blocking value b exceeds B (the fast preview; e.g. "
                           f"{area.BLOCKING_THRESHOLD})")
    geo = q.add_argument_group("geometry")
    geo.add_argument("--distance", type=number(float, lo=0.0, lo_open=True), default=None, metavar="MM",
                     help="extrusion distance (default: to the path-safety ROI's edge, or "
                          f"{area.DISTANCE_MM:g} mm with --blocking)")
    geo.add_argument("--spacing", type=number(float, lo=0.0, lo_open=True), default=None, metavar="MM",
                     help="longest extruded edge (default the path-safety spacing, or the blocking grid's)")
    geo.add_argument("--margin", type=number(float, lo=0.0), default=None, metavar="MM",
                     help="with --blocking: safety margin (default 5)")
    q.set_defaults(func=cmd_area_safety)

    q = actions.add_parser("trajectory", help="score a needle (thesis Table 6.2): path safety at the entry point "
                                              "and relative area safety")
    path_safety_arg(q)
    q.add_argument("--area", metavar="PLY", help="area-safety geometry (glvol access area-safety)")
    q.add_argument("--entry", type=_point, required=True, metavar="X,Y,Z", help="entry point, mm (patient frame)")
    q.add_argument("--target", type=_point, required=True, metavar="X,Y,Z", help="target point in the tumor, mm")
    q.add_argument("--json", metavar="FILE", help="also write the scores as JSON")
    q.set_defaults(func=cmd_trajectory)

    q = actions.add_parser("mpr", help="axial, coronal, sagittal and oblique slices with path and area safety "
                                       "(thesis 6.2.4, Fig. 6.1b) as PNG")
    q.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder: <plane>.png")
    path_safety_arg(q, required=False)
    thresholds(q)
    q.add_argument("--area", metavar="PLY", help="area-safety geometry: drawn as thick lines")
    q.add_argument("--ct", metavar="FILE", help="grey-value volume (the CT)")
    q.add_argument("--window", type=_numbers(2, "CENTRE,WIDTH"), default=None, metavar="CENTRE,WIDTH",
                   help="grey window (default 40,400 HU: soft tissue)")
    q.add_argument("--labels", action="append", default=[], metavar="FILE", help="a label map to overlay (repeatable)")
    q.add_argument("--planes", type=_planes, default=None, metavar="P[,P...]",
                   help="axial, coronal, sagittal, oblique (default all four; oblique needs --entry/--target "
                        "or --area)")
    q.add_argument("--entry", type=_point, metavar="X,Y,Z", help="needle entry: the oblique plane contains the needle")
    q.add_argument("--target", type=_point, metavar="X,Y,Z", help="needle target point")
    q.add_argument("--centre", type=_point, metavar="X,Y,Z",
                   help="where the standard planes cross (default the needle's target, else the ROI centre)")
    q.add_argument("--size", type=number(float, lo=0.0, lo_open=True), default=160.0, metavar="MM",
                   help="side of each slice (default 160)")
    q.add_argument("--pixel", type=number(float, lo=0.0, lo_open=True), default=0.5, metavar="MM",
                   help="pixel size (default 0.5)")
    q.add_argument("--preset", choices=sorted(palette.PRESETS), default="traffic",
                   help="colours: traffic (green/yellow/red) or blue_yellow (colour-blind)")
    q.set_defaults(func=cmd_mpr)

    q = actions.add_parser("view", help="3D view (thesis 6.2.4, Fig. 6.1a): a glvol render scene file with the "
                                        "path-safety volume as an emission-only leaf, and its image")
    q.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="output folder: view.toml, safety.nii.gz (the volume it renders), view.png")
    path_safety_arg(q)
    thresholds(q)
    q.add_argument("--ct", metavar="FILE", help="the CT (bone shaded, faint soft tissue)")
    q.add_argument("--area", metavar="PLY", help="area-safety geometry: a translucent surface")
    q.add_argument("--labels", metavar="FILE", help="label map for --label-meshes")
    q.add_argument("--label-meshes", type=_names, default=None, metavar="NAME|ID[,...]",
                   help="labels of --labels drawn as translucent surfaces (marching cubes, within the view radius)")
    q.add_argument("--label-preset", choices=sorted(PRESETS), default=None,
                   help="the level preset whose structure names --label-meshes may use (else label numbers)")
    q.add_argument("--preset", choices=sorted(palette.PRESETS), default="traffic",
                   help="colours: traffic (green/yellow/red) or blue_yellow (colour-blind)")
    q.add_argument("--opacity", type=_numbers(3, "SAFE,MEDIUM,UNSAFE"), default=None, metavar="S,M,U",
                   help="class opacities per voxel edge (default 0.02,0.04,0: safe and medium paths only)")
    q.add_argument("--view-radius", type=number(float, lo=0.0, lo_open=True), default=None, metavar="MM",
                   help="half the height the camera frames (default 1.5 x the ROI radius)")
    q.add_argument("--width", type=number(int, lo=1, hi=16384), default=384)
    q.add_argument("--height", type=number(int, lo=1, hi=16384), default=384)
    q.add_argument("--render", action=argparse.BooleanOptionalAction, default=True,
                   help="render view.png (default) or only write the scene file")
    backend_arg(q)
    q.set_defaults(func=cmd_view)


def cmd_area_safety(args):
    import numpy as np

    from glvol import access, io
    from glvol.access import area
    from glvol.access.files import load_path_safety
    from glvol.errors import ValidationError

    if (args.path_safety is None) == (args.blocking is None):
        raise ValidationError("give one safety criterion: --path-safety DIR or --blocking B")
    if args.blocking is not None and args.threshold is not None:
        raise ValidationError("--threshold applies to --path-safety; --blocking B is its own threshold")
    if args.path_safety is not None and args.margin is not None:
        raise ValidationError("--margin applies to --blocking; the path-safety volume carries its own margin")
    out_dir = Path(args.output)
    paths = [out_dir / "area_safety.ply", out_dir / "area_safety.json"]
    for p in paths:
        io.check_output_path(p)
    start = time.perf_counter()
    labels, blockers, target, lesion = _inputs(args)
    if args.path_safety is not None:
        result = load_path_safety(args.path_safety, [args.kind])[args.kind]
        offset = float(np.linalg.norm(result.grid.centre_world - target.centroid_world))
        if offset > float(np.min(result.grid.spacing)):
            from glvol.errors import AccessError

            raise AccessError(f"{args.path_safety} was computed for a target centred {offset:.1f} mm away from this "
                              "one; give the same target arguments as to glvol access path-safety")
        criterion = area.path_safety_criterion(result, args.threshold)
        if args.spacing is not None:
            criterion = dataclasses.replace(criterion, spacing_mm=args.spacing)
    else:
        distance = area.DISTANCE_MM if args.distance is None else args.distance
        reach = max(float(area.target_ellipsoid(target).semi_axes_mm.max()), target.radius_mm())
        options = {"roi_radius_mm": distance + reach + 1.0}  # b is needed wherever a vertex can be extruded
        if args.margin is not None:
            options["margin_mm"] = args.margin
        case = access.prepare(target, blockers, **options)
        criterion = area.blocking_criterion(case.blocking, args.blocking, target, args.spacing)
    geometry = area.area_safety(target, criterion, args.distance)
    seconds = time.perf_counter() - start
    summary = {"format": "glvol.access.area_safety/1", "target": target.name, "seconds": seconds,
               **geometry.summary(), "ply": paths[0].name,
               "ply_vertex_attributes": {
                   "safety_class": "0 safe (extruded the full distance), 2 unsafe",
                   "cluster": "safe cluster, largest first; -1 for unsafe vertices",
                   "weight": "cluster volume / largest cluster volume (0..1)",
                   "cluster_volume_mm3": "the cluster's volume (divergence theorem)",
                   "extrusion_mm": "how far the vertex got", "nx, ny, nz": "the extrusion direction"}}
    if lesion is not None:
        summary["lesion"] = {"diameter_mm": lesion.diameter_mm, "seed": lesion.seed,
                             "centre_mm": [float(v) for v in lesion.centre_world]}
    with io.files.atomic_outputs(paths) as (ply, js):
        geometry.save_ply(ply)
        js.write_text(json.dumps(summary, indent=2) + "\n")
    volumes = ", ".join(f"{v:.0f}" for v in geometry.cluster_volumes_mm3[:5])
    print(f"glvol: area safety ({criterion.name}, {geometry.distance_mm:.1f} mm): {len(geometry.cluster)} vertices, "
          f"{int(geometry.safe.sum())} safe, {len(geometry.cluster_volumes_mm3)} clusters "
          f"({volumes}{' ...' if len(geometry.cluster_volumes_mm3) > 5 else ''} mm3) in {seconds:.1f} s -> {out_dir}",
          file=sys.stderr)
    return 0


def cmd_trajectory(args):
    from glvol.access import area, trajectory
    from glvol.access.files import load_path_safety

    if args.json is not None:
        from glvol import io

        io.check_output_path(args.json)
    results = load_path_safety(args.path_safety)
    geometry = area.load_area_safety(args.area) if args.area else None
    score = trajectory.trajectory_score(args.entry, args.target, results, geometry)
    values = ", ".join(f"{name} {v:.4g}{' %' if name == 'svv' else ''}" for name, v in score.path_safety.items())
    line = f"glvol: trajectory {score.length_mm:.1f} mm: path safety {values}"
    if score.area_safety_percent is not None:
        where = f"cluster {score.cluster}" if score.cluster >= 0 else "an unsafe area"
        line += f"; relative area safety {score.area_safety_percent:.1f} % ({where})"
    print(line, file=sys.stderr)
    print(json.dumps(score.summary()))
    if args.json is not None:
        from glvol.io.files import atomic_output

        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(score.summary(), indent=2) + "\n")
    return 0


def cmd_mpr(args):
    from glvol import io
    from glvol.access import area, mpr
    from glvol.access.files import load_path_safety
    from glvol.errors import ValidationError

    if (args.entry is None) != (args.target is None):
        raise ValidationError("--entry and --target give the needle together")
    planes = args.planes or ["axial", "coronal", "sagittal", "oblique"]
    if "oblique" in planes and args.entry is None and args.area is None:
        if args.planes is not None:
            raise ValidationError("the oblique plane follows a needle (--entry/--target) or a safe area (--area)")
        planes = [p for p in planes if p != "oblique"]
        print("glvol: note: no oblique plane (it follows --entry/--target or the largest safe area of --area)",
              file=sys.stderr)
    if args.path_safety is None and args.ct is None and not args.labels and args.area is None:
        raise ValidationError("nothing to show: give --path-safety, --ct, --labels or --area")
    out_dir = Path(args.output)
    paths = {name: out_dir / f"{name}.png" for name in planes}
    for p in paths.values():
        io.check_output_path(p, (".png",))
    safety = load_path_safety(args.path_safety, [args.kind])[args.kind] if args.path_safety else None
    geometry = area.load_area_safety(args.area) if args.area else None
    if safety is not None:
        mpr.palette.thresholds_for(safety.kind, args.safe_threshold, args.unsafe_threshold)
    grey = None
    if args.ct is not None:
        ct = io.load_volume(args.ct)
        grey = (ct.data, ct.object_from_voxel)
    label_maps = tuple((v.data, v.object_from_voxel) for v in (io.load_volume(p) for p in args.labels))
    centre = args.centre or args.target
    if centre is None:
        centre = safety.grid.centre_world if safety is not None else (
            geometry.ellipsoid.centre_world if geometry is not None else None)
    if centre is None:
        raise ValidationError("give --centre X,Y,Z (no path-safety volume or area-safety geometry to centre on)")
    layers = mpr.Layers(grey=grey, labels=label_maps, safety=safety, area=geometry,
                        trajectory=None if args.entry is None else (args.entry, args.target),
                        window=args.window or mpr.SOFT_TISSUE_WINDOW, preset=args.preset,
                        safe_threshold=args.safe_threshold, unsafe_threshold=args.unsafe_threshold)
    chosen = mpr.standard_planes(centre, args.size, args.pixel)
    if "oblique" in planes:
        chosen["oblique"] = (mpr.trajectory_plane(args.entry, args.target, args.size, args.pixel)
                             if args.entry is not None else mpr.area_plane(geometry, 0, args.size, args.pixel))
    start = time.perf_counter()
    images = {name: mpr.render_slice(chosen[name], layers) for name in planes}
    with io.files.atomic_outputs(list(paths.values())) as temps:
        for name, tmp in zip(planes, temps):
            mpr.write_slice(tmp, images[name])
    print(f"glvol: mpr {', '.join(planes)} ({chosen[planes[0]].width} px, {args.pixel:g} mm) in "
          f"{time.perf_counter() - start:.1f} s -> {out_dir}", file=sys.stderr)
    return 0


def cmd_view(args):
    from glvol import io
    from glvol.access import PRESETS, view
    from glvol.access.files import SUMMARY, load_path_safety, read_summary

    out_dir = Path(args.output)
    scene_path, image_path, volume_path = out_dir / "view.toml", out_dir / "view.png", out_dir / "safety.nii.gz"
    io.check_output_path(scene_path)
    io.check_output_path(volume_path)
    if args.render:
        io.check_output_path(image_path)
    summary = read_summary(args.path_safety)
    result = load_path_safety(args.path_safety, [args.kind])[args.kind]  # checks the volume before the render
    view.palette.thresholds_for(result.kind, args.safe_threshold, args.unsafe_threshold)
    for path, what in ((args.ct, "--ct"), (args.area, "--area"), (args.labels, "--labels")):
        if path is not None and not Path(path).is_file():
            from glvol.errors import GlvolError

            raise GlvolError(f"{what}: file not found: {path}")
    if (args.labels is None) != (args.label_meshes is None):
        from glvol.errors import ValidationError

        raise ValidationError("--labels and --label-meshes go together (the label map and the labels to mesh)")
    radius = args.view_radius or 1.5 * result.grid.radius_mm
    wanted = {}
    if args.labels is not None:
        table = PRESETS[args.label_preset]() if args.label_preset else None
        for text in args.label_meshes:
            label = _label(text, table, "--label-meshes")
            wanted[(table.names.get(label) if table is not None else None) or f"label{label}"] = label
        labels = io.load_volume(args.labels)
    out_dir.mkdir(parents=True, exist_ok=True)
    meshes = []
    if wanted:
        start = time.perf_counter()
        meshes = view.write_label_meshes(out_dir, labels, wanted, around=(result.grid.centre_world, radius))
        print(f"glvol: {len(meshes)} label mesh(es) in {time.perf_counter() - start:.1f} s -> "
              f"{', '.join(m.path.name for m in meshes)}", file=sys.stderr)
    source = Path(args.path_safety) / summary["kinds"][args.kind]["file"]
    frame = io.load_volume(source).patient_frame
    with io.files.atomic_output(volume_path) as tmp:  # nearest ROI values outside the ROI (glvol.access.view)
        io.save_volume(view.view_volume(result, patient_frame=frame), tmp)
    view.write_scene(scene_path, safety_path=volume_path, roi_radius_mm=result.grid.radius_mm,
                     kind=result.kind, centre_world=result.grid.centre_world, ct_path=args.ct, area_path=args.area,
                     preset=args.preset, opacity=args.opacity or view.OPACITY, view_radius_mm=radius,
                     width=args.width, height=args.height, safe=args.safe_threshold, unsafe=args.unsafe_threshold,
                     outside=summary["grid"].get("outside_roi_value", OUTSIDE_ROI), label_meshes=meshes)
    if not args.render:
        print(f"glvol: view scene -> {scene_path} (render it with glvol render {scene_path} -o view.png; "
              f"{SUMMARY} from {args.path_safety})", file=sys.stderr)
        return 0
    stats = view.render_scene(scene_path, image_path, backend=args.backend)
    for line in stats["warnings"]:
        print(f"glvol: warning: {line}", file=sys.stderr)
    print(f"glvol: view {args.width}x{args.height} in {stats['timings_ms']['total'] / 1000:.1f} s -> {scene_path}, "
          f"{image_path}", file=sys.stderr)
    return 0
