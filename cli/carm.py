"""``glvol carm target|analyze|simulate|calibrate|pose``: the coded bead target from the command line (thesis Ch. 7).

A thin layer over :mod:`glvol.carm`; ``cli.main.build_parser`` calls :func:`add_carm_parser`.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

#: Errors of the uniqueness table printed by ``glvol carm analyze`` (the columns of docs/carm.md).
ANALYZE_ERRORS = (0, 1, 2, 3, 5, 10, 20)


def _target(args):
    from glvol.carm import BeadTarget, read_target

    if getattr(args, "target", None):
        return read_target(args.target)
    kwargs = {}
    if getattr(args, "bead_radius", None) is not None:
        kwargs["bead_radius_mm"] = args.bead_radius
    if getattr(args, "thickness", None) is not None:
        kwargs["thickness_mm"] = args.thickness
    return BeadTarget(**kwargs)


def cmd_target(args):
    from glvol.carm import write_bead_table, write_meshes
    from glvol.errors import GlvolError
    from glvol.io import check_output_path

    if not (args.table or args.plate or args.beads):
        raise GlvolError("carm target: name an output: --table holes.csv|target.json and/or --plate PATH --beads PATH")
    if bool(args.plate) != bool(args.beads):
        raise GlvolError("carm target: --plate and --beads go together (the plate and its beads as meshes)")
    for path in (args.table, args.plate, args.beads):
        if path:
            check_output_path(path)
    target = _target(args)
    written = []
    if args.table:
        written.append(write_bead_table(target, args.table))
    if args.plate:
        written.extend(write_meshes(target, args.plate, args.beads))
    print(f"glvol: {target.bead_count} beads on {target.lines} x {target.positions} positions -> "
          f"{', '.join(str(p) for p in written)}", file=sys.stderr)


def cmd_analyze(args):
    from glvol.carm import analyze, plot_uniqueness
    from glvol.carm.uniqueness import MODELS
    from glvol.io import check_output_path
    from glvol.io.files import json_text

    for path in (args.json, args.figure):
        if path:
            check_output_path(path)
    orientations = ("identity", "rotate180") if args.both_orientations else ("identity",)
    result = analyze(_target(args).code, max_size=args.max_size, samples=args.samples, seed=args.seed,
                     orientations=orientations, line_shift=args.line_shift)
    print(f"smallest window surviving e errors (positions), windows up to {args.max_size} positions, "
          f"{result.samples} samples per shape")
    print(f"{'errors e':<32}" + "".join(f"{e:>6}" for e in ANALYZE_ERRORS))
    rows = [(m, "mean") for m in MODELS] + [(m, "q01") for m in MODELS if m.startswith("random")]
    for model, statistic in rows:
        curve = result.curve(model, statistic)
        size = dict(zip(curve["errors"].tolist(), curve["size"].tolist()))
        label = model + (f", {statistic}" if model.startswith("random") else "")
        print(f"{label:<32}" + "".join(f"{size.get(e, '-'):>6}" for e in ANALYZE_ERRORS))
    smallest = result.smallest_unique()
    print("smallest unique window per number of lines: " + ", ".join(
        f"{w} x {u} = {n}" for w, u, n in zip(smallest["lines"], smallest["positions"], smallest["size"])))
    if args.json:
        json_text({"format": "glvol.carm.uniqueness/1", **result.to_dict()}, args.json)
    if args.figure:
        if plot_uniqueness(result, args.figure) is None:
            print("glvol: warning: matplotlib is not installed; no figure written", file=sys.stderr)


def cmd_simulate(args):
    from glvol.carm import write_bead_table
    from glvol.carm.distortion import Distortion
    from glvol.carm.simulate import DEFAULT_DISTORTION, XraySimulator, random_specs, write_view
    from glvol.drr.carm import CArm
    from glvol.io import check_output_path
    from glvol.io.files import json_text

    out = Path(args.output)
    check_output_path(out / "carm.json")
    ct = None
    if args.ct == "pelvis":
        from glvol.phantoms import pelvis_ct

        ct = pelvis_ct()
    elif args.ct != "none":
        import glvol.datasets

        ct = glvol.datasets.volume(args.ct)
    carm = CArm((args.size, args.size), (args.pixel_mm, args.pixel_mm), args.sdd, args.sid)
    target = _target(args)
    distortion = Distortion() if args.no_distortion else DEFAULT_DISTORTION
    simulator = XraySimulator(ct, carm=carm, distortion=distortion, target=target, supersampling=args.supersampling)
    try:
        carm.to_json(out / "carm.json")
        json_text(simulator.distortion.to_dict(), out / "distortion.json")
        write_bead_table(target, out / "target.json")
        for k, spec in enumerate(random_specs(args.views, seed=args.seed)):
            view = simulator.simulate(spec, noise=not args.no_noise)
            exr, _, _ = write_view(view, out / f"view_{k:03d}")
            print(f"{exr}: lateral {spec.lateral_deg:+.1f} deg, craniocaudal {spec.craniocaudal_deg:+.1f} deg, "
                  f"field {spec.field_fraction:.2f}, {int(view.beads['visible'].sum())} beads visible"
                  f"{', probe' if spec.probe else ''}{', needle' if spec.needle else ''}")
    finally:
        simulator.release()


def _distortion(values):
    """--distortion: four or five numbers, or one JSON file (a distortion JSON, or any JSON with a
    ``distortion`` object: a simulated view's ground truth)."""
    from glvol import validation
    from glvol.carm.distortion import Distortion
    from glvol.errors import ValidationError

    if values is None:
        return None
    if len(values) == 1:
        data = validation.parse_json(values[0], "--distortion JSON")
        if isinstance(data, dict) and isinstance(data.get("distortion"), dict):
            data = data["distortion"]
        return Distortion.from_dict(data)
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        raise ValidationError(f"--distortion: expected K1 K2 P1 P2 [K3] or one JSON file, got {' '.join(values)!r}") \
            from None
    return Distortion.from_coefficients(numbers)


def _rotation_deg(a, b) -> float:
    r = a[:3, :3] @ b[:3, :3].T
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def cmd_pose(args):
    from glvol.carm import read_target
    from glvol.carm.image_pose import pose_from_image
    from glvol.carm.simulate import read_truth
    from glvol.imageio import write_png
    from glvol.io import check_output_path
    from glvol.io.files import json_text
    from glvol.registration.io import load_xray

    from glvol.errors import GlvolError

    if bool(args.registration_xray) != bool(args.registration_carm):
        raise GlvolError("carm pose: --registration-xray and --registration-carm go together (the X-ray for glvol "
                         "register and its C-arm)")
    for path in (args.output, args.carm_output, args.mask, args.registration_xray, args.registration_carm):
        if path:
            check_output_path(path)
    carm, distortion = _carm_and_distortion(args.carm, args.distortion)
    truth = read_truth(args.truth) if args.truth else None
    target = read_target(args.target) if args.target else (truth["target"] if truth else None)
    image = load_xray(args.image)
    orientations = ("identity", "rotate180") if args.both_orientations else ("identity",)
    result = pose_from_image(image, carm, target, distortion,
                             world_from_target=truth["world_from_target"] if truth else None,
                             bead_radius_px=args.bead_radius_px, orientations=orientations,
                             denoise_iterations=args.denoise_iterations)
    report = result.to_dict()
    summary = (f"glvol: pose from {result.detections.count} beads, {result.pose.inlier_count} inliers of "
               f"{result.pose.correspondences} correspondences, RMS {result.pose.rms_px:.2f} px, "
               f"{result.times_s['total']:.2f} s")
    if truth is not None:
        true_carm = truth["carm"]
        error = {"source_mm": float(np.linalg.norm(result.carm.source_world - true_carm.source_world)),
                 "isocentre_mm": float(np.linalg.norm(result.carm.isocentre_world - true_carm.isocentre_world)),
                 "rotation_deg": _rotation_deg(result.world_from_carm, true_carm.world_from_carm)}
        report["error_against_truth"] = error
        summary += f"; against the truth: source {error['source_mm']:.2f} mm, rotation {error['rotation_deg']:.3f} deg"
    text = json_text(report, args.output)
    if args.carm_output:
        result.carm.to_json(args.carm_output)
    if args.mask:
        from glvol.io.files import atomic_output

        with atomic_output(args.mask) as tmp:
            write_png(tmp, result.bead_mask().astype(np.float64), bits=8)
    if args.registration_xray:
        _write_registration_xray(image, result, distortion, args.binning, args.registration_xray,
                                 args.registration_carm)
    if not args.output:
        print(text)
    print(summary + (f" -> {args.output}" if args.output else ""), file=sys.stderr)


def _write_registration_xray(image, result, distortion, binning, xray_path, carm_path):
    """The X-ray for ``glvol register`` (:func:`glvol.carm.registration.bead_free_xray`: undistorted, plate
    subtracted, beads inpainted, cut to the field) as EXR, and its C-arm JSON, both or neither."""
    from glvol.carm.distortion import Distortion
    from glvol.carm.registration import bead_free_xray
    from glvol.imageio import write_exr
    from glvol.io.files import atomic_outputs

    xray, carm = bead_free_xray(image, result, distortion if distortion is not None else Distortion(), binning)
    img = xray.astype(np.float32)
    with atomic_outputs([xray_path, carm_path]) as (exr, js):
        write_exr(exr, np.dstack([img, img, img, np.ones_like(img)]))
        js.write_text(carm.to_json() + "\n", encoding="utf-8")


def _carm_and_distortion(path, distortion_values):
    """--carm: a C-arm JSON (glvol.carm/1) or a calibration JSON (glvol.carm.calibration/1, whose distortion is the
    default of --distortion)."""
    from glvol import validation
    from glvol.carm.calibrate import CALIBRATION_FORMAT
    from glvol.carm.distortion import Distortion
    from glvol.drr.carm import CArm

    data = validation.parse_json(path, "--carm JSON")
    if isinstance(data, dict) and data.get("format") == CALIBRATION_FORMAT:
        carm = CArm.from_dict(data.get("carm"))
        distortion = Distortion.from_dict(data.get("distortion"))
    else:
        carm, distortion = CArm.from_dict(data), None
    given = _distortion(distortion_values)
    return carm, given if given is not None else distortion


def cmd_calibrate(args):
    from glvol.carm.calibrate import calibrate
    from glvol.drr.carm import CArm
    from glvol.io import check_output_path
    from glvol.io.files import json_text
    from glvol.registration.io import load_xray

    check_output_path(args.output)
    nominal = CArm.from_json(args.carm)
    images = [load_xray(p) for p in args.images]
    result = calibrate(images, nominal, _target(args), seed=args.seed,
                       bead_radius_px=args.bead_radius_px)
    json_text(result.to_dict(), args.output)
    d = result.distortion
    print(f"glvol: calibrated from {result.views} of {len(images)} views ({result.fit_points} points): SDD "
          f"{result.carm.source_to_detector_mm:.2f} mm, principal point ({result.carm.principal_point_px[0]:.2f}, "
          f"{result.carm.principal_point_px[1]:.2f}) px, k1 {d.k1:.4g}, k2 {d.k2:.4g}, p1 {d.p1:.4g}, p2 {d.p2:.4g}; "
          f"reprojection RMS {result.rms_px:.3f} px, cross-validated {result.cross_validated_px:.3f} px (mean of "
          f"{result.test_points} held-out points) -> {args.output}", file=sys.stderr)


def add_carm_parser(sub, number):
    """Declare ``glvol carm …`` on the top-level subparsers ``sub``; ``number`` is cli.main's argparse type factory."""
    carm = sub.add_parser("carm", help="C-arm pose from the coded bead target (thesis Ch. 7): target, analyze, "
                                       "simulate, calibrate, pose")
    actions = carm.add_subparsers(dest="carm_command", required=True)

    def target_args(p):
        p.add_argument("--bead-radius", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                       help="steel ball radius, mm (default 1)")
        p.add_argument("--thickness", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                       help="acrylic plate thickness, mm (default 10)")

    p = actions.add_parser("target", help="the bead table (CSV/JSON for a machine shop) and the meshes (PLY/STL)")
    p.add_argument("--table", metavar="PATH", help="bead table: .csv or .json")
    p.add_argument("--plate", metavar="PATH", help="plate mesh: .ply or .stl (with --beads)")
    p.add_argument("--beads", metavar="PATH", help="beads mesh: .ply or .stl (with --plate)")
    target_args(p)
    p.set_defaults(func=cmd_target)

    p = actions.add_parser("analyze", help="uniqueness of the code (Eq. 7.1): smallest unique window against "
                                           "errors, the Fig. 7.4 twin")
    p.add_argument("--max-size", type=number(int, lo=1), default=40, help="largest window analysed, positions "
                                                                          "(default 40; docs/carm.md: 120)")
    p.add_argument("--samples", type=number(int, lo=1), default=64, help="windows per shape in the random models "
                                                                         "(default 64)")
    p.add_argument("--seed", type=number(int, lo=0), default=0)
    p.add_argument("--both-orientations", action="store_true", help="competitors also turned by 180 degrees")
    p.add_argument("--line-shift", type=number(int, lo=0), default=0, help="competitors' face offset, positions")
    p.add_argument("--json", metavar="PATH", help="write the full table as JSON")
    p.add_argument("--figure", metavar="PNG", help="write the Fig. 7.4 twin (needs matplotlib)")
    target_args(p)
    p.set_defaults(func=cmd_analyze)

    p = actions.add_parser("simulate", help="X-rays of the target below a CT with ground truth "
                                            "(DIR/view_NNN.exr|png|json, carm.json, distortion.json, target.json)")
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    p.add_argument("--views", type=number(int, lo=1), default=10)
    p.add_argument("--seed", type=number(int, lo=0), default=0)
    p.add_argument("--ct", default="pelvis", help="pelvis (the phantom, default), none, or a dataset name "
                                                  "(glvol datasets), e.g. chest_ct")
    p.add_argument("--size", type=number(int, lo=16), default=512, help="detector pixels a side (default 512)")
    p.add_argument("--pixel-mm", type=number(float, lo=0.0, lo_open=True), default=0.45,
                   help="pixel spacing, mm (default 0.45: a 9-inch image intensifier at 512)")
    p.add_argument("--sdd", type=number(float, lo=0.0, lo_open=True), default=1000.0, help="source to detector, mm")
    p.add_argument("--sid", type=number(float, lo=0.0, lo_open=True), default=750.0, help="source to isocentre, mm")
    p.add_argument("--supersampling", type=number(int, lo=1), default=3, help="samples per pixel side (default 3)")
    p.add_argument("--no-distortion", action="store_true", help="an ideal pinhole detector (default: the image "
                                                                  "intensifier's pincushion, glvol.carm.simulate)")
    p.add_argument("--no-noise", action="store_true", help="no quantum noise")
    target_args(p)
    p.set_defaults(func=cmd_simulate)

    p = actions.add_parser("calibrate", help="the C-arm's 7 intrinsics (focal length, principal point, k1, k2, p1, "
                                             "p2) from ~30 X-rays of the target (cv2.calibrateCamera)")
    p.add_argument("images", nargs="+", help="X-rays of the target at different poses (.exr, .png, .dcm)")
    p.add_argument("--carm", required=True, help="nominal C-arm JSON (glvol.carm/1): detector, pixel spacing, SDD")
    p.add_argument("-o", "--output", required=True, metavar="JSON",
                   help="calibration JSON (glvol.carm.calibration/1; glvol carm pose --carm takes it)")
    p.add_argument("--target", metavar="JSON", help="the target (bead table JSON of glvol carm target)")
    p.add_argument("--bead-radius-px", type=number(float, lo=0.0, lo_open=True), metavar="PX",
                   help="projected bead radius (default: from the plate 640 mm from the source)")
    p.add_argument("--seed", type=number(int, lo=0), default=0, help="of the 75/25 %% cross-validation split")
    p.set_defaults(func=cmd_calibrate)

    p = actions.add_parser("pose", help="the C-arm pose from one X-ray of the target (JSON; --carm-output for "
                                        "glvol register --carm)")
    p.add_argument("image", help="X-ray (.exr, .png, .dcm), attenuation-bright")
    p.add_argument("--carm", required=True, help="C-arm JSON (glvol.carm/1): the intrinsics; or a calibration JSON "
                                                 "(glvol carm calibrate), which brings its distortion")
    p.add_argument("--distortion", nargs="+", metavar="K", help="K1 K2 P1 P2 [K3], or a JSON file with the "
                                                                "distortion (distortion.json, a view's truth)")
    p.add_argument("--target", metavar="JSON", help="the target (bead table JSON of glvol carm target)")
    p.add_argument("--truth", metavar="JSON", help="a simulated view's ground truth: the pose in its world, "
                                                   "and its error")
    p.add_argument("-o", "--output", metavar="JSON", help="pose JSON (default: stdout)")
    p.add_argument("--carm-output", metavar="JSON", help="the C-arm with the solved pose (glvol.carm/1)")
    p.add_argument("--mask", metavar="PNG", help="bead mask for the registration (white: beads)")
    p.add_argument("--registration-xray", metavar="EXR", help="the X-ray for glvol register: undistorted, the plate "
                   "subtracted, the beads inpainted, cut to the field (with --registration-carm)")
    p.add_argument("--registration-carm", metavar="JSON", help="the solved C-arm of --registration-xray "
                   "(glvol.carm/1, for glvol register --carm)")
    p.add_argument("--binning", type=number(int, lo=1), default=1, help="binning of --registration-xray (default 1)")
    p.add_argument("--bead-radius-px", type=number(float, lo=0.0, lo_open=True), metavar="PX",
                   help="projected bead radius (default: from the plate 640 mm from the source)")
    p.add_argument("--denoise-iterations", type=number(int, lo=0), default=10, help="TV-L1 iterations (default 10)")
    p.add_argument("--both-orientations", action="store_true", help="the plate may be turned by 180 degrees")
    p.set_defaults(func=cmd_pose)
    return carm

