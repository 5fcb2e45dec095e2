"""The ``glvol`` command: a thin layer over the public API in ``glvol/__init__.py``."""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import warnings
from pathlib import Path

import numpy as np


class _Parser(argparse.ArgumentParser):
    """argparse with glvol's error format: one line on stderr, exit code 2 (subcommands inherit it)."""

    def error(self, message):
        self.exit(2, f"glvol: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _number(kind, lo=None, hi=None, lo_open=False):
    """An argparse ``type``: an int or a finite float, optionally in [lo, hi] (lo excluded when lo_open)."""
    name = "an integer" if kind is int else "a finite number"
    bounds = "" if lo is None else f" {'>' if lo_open else '>='} {lo:g}"
    bounds += "" if hi is None else f"{' and' if bounds else ''} <= {hi:g}"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {name}{bounds}, got {text!r}") from None
        if (kind is float and not math.isfinite(value)) or (lo is not None and (value < lo or lo_open and value == lo)) \
                or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {name}{bounds}, got {text!r}")
        return value

    parse.__name__ = "integer" if kind is int else "number"  # what argparse names in its messages
    return parse


def _ray_budget(text: str) -> float:
    """``--rays N``: a share of the pixels in (0, 1], or a whole number of rays > 1."""
    value = _number(float, lo=0.0, lo_open=True)(text)
    if value > 1 and not value.is_integer():
        raise argparse.ArgumentTypeError(f"a ray count above 1 must be a whole number (or give a share <= 1), got {text!r}")
    return value


def _priorities(text: str) -> dict:
    """``--priorities KIND=P,...``: feature kinds and priorities in [0, 1], checked when given (not only
    in adaptive mode, where an invalid table was once the only place it failed)."""
    from glvol.adaptive.features import check_priorities
    from glvol.errors import GlvolError

    try:
        table = {k.strip(): float(v) for k, v in (item.split("=") for item in text.split(","))}
        check_priorities(table)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected KIND=P[,KIND=P...], got {text!r}") from None
    except GlvolError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return table


def _backend_arg(p):
    p.add_argument("--backend", choices=["auto", "egl", "osmesa"], default=None,
                   help="OpenGL backend (default: GLVOL_BACKEND or auto = EGL, then OSMesa)")


def _viewport_args(p):
    p.add_argument("--width", type=_number(int, lo=1), help="viewport width in pixels")
    p.add_argument("--height", type=_number(int, lo=1), help="viewport height in pixels")


def _render_args(p):
    p.add_argument("-o", "--output", required=True, help="output image (.png or .exr)")
    _viewport_args(p)
    p.add_argument("--renderer", choices=["fraglist", "depthpeel", "dualpeel"], default="fraglist",
                   help="single-pass fragment lists (default), or the depth-peeling baseline, single or dual")
    _render_option_args(p)
    p.add_argument("--repeat", type=_number(int, lo=1), default=1, help="render N times and report the median frame time")
    p.add_argument("--print-shader", action="store_true", help="write the final ray-kernel GLSL to stdout")
    p.add_argument("--bits", type=int, choices=[8, 16], default=8, help="PNG bits per channel")
    p.add_argument("--rays", type=_ray_budget, metavar="N",
                   help="adaptive sampling (thesis Ch. 4): trace only N rays (a share of the pixels if N <= 1), "
                        "highest feature/pattern priority first, and reconstruct the rest")
    p.add_argument("--threshold", type=_number(float), metavar="T",
                   help="adaptive sampling in threshold mode: rays with priority above T (-alpha_00) and every "
                        "primary feature pixel")
    p.add_argument("--feature-buffer", metavar="PATH", help="adaptive: also write the feature buffer image")
    _adaptive_args(p)
    _backend_arg(p)


def _render_option_args(p):
    """A flag per RenderOptions field declared ``command_line`` (glvol.render.options.OPTIONS), and
    ``--max-layers``, the per-pixel cap of either renderer."""
    from glvol.render.options import OPTIONS

    group = p.add_argument_group("render options", "RenderOptions fields, over the scene file's [render] table "
                                                   "(or the demo's options); the defaults are RenderOptions'")
    k, layers = OPTIONS["max_fragments"], OPTIONS["max_layers"]
    group.add_argument("--max-layers", type=_number(int),  # the range depends on the renderer: RenderOptions checks it
                       help=f"fraglist: K = max_fragments, fragments kept per pixel ({k.valid_values()}, default "
                            f"{k.default}); depthpeel, dualpeel: max_layers, layers peeled at most ({layers.valid_values()}, "
                            f"default {layers.default})")
    for spec in OPTIONS.values():
        if not spec.command_line:
            continue
        numeric = spec.kind in (int, float)
        help_text = f"{spec.help} (default {spec.default}{f'; {spec.valid_values()}' if numeric else ''})"
        help_text = help_text.replace("%", "%%")  # argparse formats help with %
        flag = "--" + spec.name.replace("_", "-")
        if spec.kind is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        elif spec.choices is not None:
            group.add_argument(flag, choices=spec.choices, help=help_text)
        else:
            group.add_argument(flag, type=_number(spec.kind), help=help_text)  # the range: RenderOptions checks it


def _adaptive_args(p):
    p.add_argument("--priorities", type=_priorities, metavar="KIND=P,...",
                   help="adaptive: feature priorities in [0, 1] over the defaults (contours, exterior_silhouette, "
                        "ridges, valleys, suggestive_contours, suggestive_highlights), e.g. ridges=0,valleys=0.5")
    p.add_argument("--falloff-radius", type=_number(float, lo=0.0, lo_open=True), help="adaptive: priority falloff around features, pixels (default 6)")
    p.add_argument("--iso-level", type=_number(float),
                   help="adaptive: iso-value of the volumes' feature meshes (default: from the histogram and TF)")
    p.add_argument("--simplify-faces", type=_number(int, lo=1), help="adaptive: faces of the simplified iso-surfaces (default 20000)")
    p.add_argument("--host-lines", action="store_true",
                   help="adaptive: extract the view-dependent feature lines on the host instead of the GPU (thesis 4.6)")


def _sampler_options(args) -> dict:
    options = {}
    if args.priorities is not None:  # parsed and checked by _priorities
        options["priorities"] = args.priorities
    for key in ("falloff_radius", "simplify_faces"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.iso_level is not None:
        options["iso_levels"] = args.iso_level
    if args.host_lines:
        options["gpu_lines"] = False
    return options


def _with_viewport(camera, args):
    if args.width or args.height:
        return camera.with_viewport(args.width or camera.width, args.height or camera.height)
    return camera


def _option_changes(args) -> dict:
    """The RenderOptions fields the command line sets (:func:`_render_option_args`; flags not given are left out)."""
    from glvol.render.options import OPTIONS

    changes = {name: getattr(args, name) for name, spec in OPTIONS.items()
               if spec.command_line and getattr(args, name, None) is not None}
    if getattr(args, "max_layers", None) is not None:
        peel = getattr(args, "renderer", "fraglist") in ("depthpeel", "dualpeel")
        changes["max_layers" if peel else "max_fragments"] = args.max_layers
    return changes


def _options_from(args, base: dict):
    """RenderOptions from ``base`` (field values, e.g. the demo's) with the command line's changes over them."""
    import glvol

    return glvol.RenderOptions().with_(**{**base, **_option_changes(args)})


def _render_and_write(scene, camera, options, args):
    import glvol
    from glvol.imageio import check_image_path

    check_image_path(args.output)  # before a long render, not after

    if args.rays is not None or args.threshold is not None:
        return _render_adaptive_and_write(scene, camera, options, args)
    from glvol.render.fraglist import renderer_class

    name = getattr(args, "renderer", "fraglist")
    peel = name in ("depthpeel", "dualpeel")
    renderer = renderer_class(name)(scene, options, backend=args.backend)
    try:
        if args.print_shader:
            sys.stdout.write(renderer.shader_source(camera))
        times = []
        for _ in range(args.repeat):
            result = renderer.render(camera)
            times.append(result.timings_ms["total"])
        glvol.write_image(args.output, result.image, scene.background, bits=args.bits)
    finally:
        renderer.release()
    for line in result.log:
        print(f"glvol: warning: {line}", file=sys.stderr)
    s, t = result.stats, result.timings_ms
    detail = (f"count {t['count']:.1f} ms, peel {t['peel']:.1f} ms, layers {t['layers']:.1f} ms), "
              f"{s['fragments']} fragments, {s['layers']} layers" if peel else
              f"fragments {t['fragments']:.1f} ms, ray cast {t['raycast']:.1f} ms), "
              f"{s['fragments']} fragments, max depth {s['max_depth']}")
    print(f"glvol: {camera.width}x{camera.height} frame {statistics.median(times):.1f} ms (median of {len(times)}; "
          f"{detail}, {s['samples']} samples -> {args.output}", file=sys.stderr)
    return result


def _render_adaptive_and_write(scene, camera, options, args):
    import glvol
    from glvol.adaptive import AdaptiveSampler
    from glvol.errors import GlvolError
    from glvol.imageio import check_image_path
    from glvol.io.files import atomic_outputs

    if args.renderer != "fraglist":
        raise GlvolError("adaptive sampling (--rays, --threshold) traces pixel lists: it needs --renderer fraglist")
    if args.rays is not None and args.threshold is not None:
        raise GlvolError("give one of --rays (sorted mode) and --threshold (threshold mode), not both")
    if args.feature_buffer:
        check_image_path(args.feature_buffer)
    pixels = camera.width * camera.height
    budget = None
    if args.rays is not None:  # > 0 and finite, a whole number when > 1: checked by _ray_budget
        budget = int(round(args.rays * pixels)) if args.rays <= 1 else int(args.rays)
    renderer = glvol.FragmentListRenderer(scene, options, backend=args.backend)
    sampler = AdaptiveSampler(renderer, **_sampler_options(args))
    try:
        results = [sampler.render(camera, budget_rays=budget, threshold=args.threshold)
                   for _ in range(args.repeat)]
        result = results[-1]
        outputs = [args.output] + ([args.feature_buffer] if args.feature_buffer else [])
        with atomic_outputs(outputs) as temps:  # the image and the feature buffer: both or neither
            glvol.write_image(temps[0], result.image, scene.background, bits=args.bits)
            if args.feature_buffer:
                frame = sampler.feature_buffer.render(camera)
                rgba = np.concatenate([frame.color / 255.0, np.ones(frame.color.shape[:2] + (1,))], axis=2)
                glvol.write_image(temps[1], rgba, bits=8)
    finally:
        sampler.release()
        renderer.release()
    st, t = result.stats, result.timings_ms
    print(f"glvol: {camera.width}x{camera.height} adaptive ({st['mode']}): {st['rays']} rays = "
          f"{100 * st['ray_fraction']:.1f} % of the pixels, {st['feature_pixels']} feature pixels; frame "
          f"{statistics.median(r.timings_ms['total'] for r in results):.1f} ms (median of {len(results)}; features "
          f"{t['features']:.1f}, priority {t['priority']:.1f}, fragments {t['fragments']:.1f}, ray cast "
          f"{t['raycast']:.1f}, reconstruction {t['reconstruct']:.1f} ms) -> {args.output}", file=sys.stderr)
    return result


def cmd_render(args):
    import glvol

    setup = glvol.load_scene(args.scene).render_setup(args.width, args.height, **_option_changes(args))
    _render_and_write(setup.scene, setup.camera, setup.options, args)


def cmd_orbit(args):
    import glvol
    from glvol.adaptive import deadline_report, image_errors
    from glvol.errors import GlvolError

    if (args.scene is None) == (not args.demo):
        raise GlvolError("orbit: give a scene file or --demo (one of them)")
    if args.demo:
        demo = glvol.demo_scene()
        scene, camera, options = demo.scene, _with_viewport(demo.camera, args), _options_from(args, demo.render_options)
    else:
        scene_file = glvol.load_scene(args.scene)
        scene, camera, options = scene_file.render_setup(args.width, args.height, **_option_changes(args))
    if not (args.every >= 0 and args.still >= 0):
        raise GlvolError(f"--every and --still must be >= 0, got {args.every} and {args.still}")
    out_dir = Path(args.output) if args.output else None
    cameras = glvol.orbit(camera, args.frames, args.step)
    renderer = glvol.FragmentListRenderer(scene, options, backend=args.backend)
    scheduler = glvol.frame_scheduler(renderer, args.target_ms, args.schedule, **_sampler_options(args))
    records = []
    try:
        for i, cam in enumerate(cameras + [cameras[-1]] * args.still):
            image, st = scheduler.frame(cam)
            record = {"frame": i, **{k: v for k, v in st.items() if k != "timings_ms"}, "timings_ms": st["timings_ms"]}
            if args.compare:
                record["ssim"] = image_errors(image, renderer.render(cam).image)["ssim"]
            records.append(record)
            if out_dir is not None and args.every and (i % args.every == 0 or i >= len(cameras)):
                glvol.write_image(out_dir / f"frame_{i:04d}.png", image, scene.background)
    finally:
        scheduler.release()
        renderer.release()
    report = deadline_report(records[:len(cameras)])
    ssim = f", median SSIM {np.median([r['ssim'] for r in records]):.4f} against full renders" if args.compare else ""
    print(f"glvol: orbit {len(cameras)} frames at {camera.width}x{camera.height}, {args.schedule} mode, target "
          f"{args.target_ms:g} ms: median {report['median_ms']:.1f} ms, max {report['max_ms']:.1f} ms, "
          f"{report['over']} over ({report['over_percent']:.1f} %), worst overrun {report['worst_overrun_ms']:.1f} ms, "
          f"{report['ray_percent']:.1f} % rays per frame{ssim}", file=sys.stderr)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"report": report, "frames": records}, indent=1, default=float))
    return 0


def cmd_demo(args):
    import glvol

    scene = glvol.demo_scene()
    for line in scene.notes:
        print(f"glvol: demo: {line}", file=sys.stderr)
    _render_and_write(scene.scene, _with_viewport(scene.camera, args), _options_from(args, scene.render_options), args)


def _print_fields(info: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(info, indent=2))
        return
    width = max(len(k) for k in info)
    for k, v in info.items():
        print(f"{k:<{width}}  {v}")


def cmd_info(args):
    import glvol

    if args.file is not None:
        from glvol import io

        _print_fields(io.describe_volume(io.load_volume(args.file, series=args.series),
                                         io.format_of(args.file).name), args.json)
        return
    from glvol.gl.context import describe_devices

    info = glvol.device_info(args.backend, args.device)
    devices = describe_devices()  # a context on each EGL device: its renderer (issue 18: one worker per GPU)
    info["egl_devices"] = len(devices)
    for d in devices:
        what = d.get("error") or (f"{d.get('gl_renderer')} ({d.get('gl_vendor')})"
                                  + (", software" if d["software"] else "")
                                  + (f", {d['drm_file']}" if "drm_file" in d else ""))
        info[f"egl_device_{d['index']}"] = d if args.json else what
    _print_fields(info, args.json)


def cmd_convert(args):
    from glvol import io

    io.check_output_path(args.output, io.write_suffixes())
    volume = io.load_volume(args.input, spacing=args.spacing, series=args.series)
    io.save_volume(volume, args.output)
    _print_fields(io.describe_volume(volume, f"{io.format_of(args.input).name} -> {io.format_of(args.output).name}"),
                  args.json)
    print(f"glvol: wrote {args.output}", file=sys.stderr)


def cmd_bench(args):
    import glvol.bench as bench

    if not args.name:
        for name, doc in bench.available().items():
            print(f"{name:<14} {doc}")
        return
    from cli.batch import INTERRUPTED, cluster_spec

    on_dask = args.workers is not None or args.scheduler or args.scheduler_file or args.gpus_per_node is not None
    try:
        bench.run(args.name, quick=args.quick, full=args.full, json_path=args.json, backend=args.backend,
                  cluster=cluster_spec(args) if on_dask else None, quiet=args.quiet)
    except KeyboardInterrupt:  # what a resumable benchmark finished is kept (its runs file)
        print("glvol: interrupted", file=sys.stderr)
        return INTERRUPTED


def cmd_datasets(args):
    import glvol.datasets

    print(glvol.datasets.describe())


def cmd_ad(args):
    import glvol.ad
    from glvol.errors import GlvolError

    if args.action == "emit":
        if args.file is None:  # a GlvolError: main prints it as one line and exits 2 (SystemExit escaped main)
            raise GlvolError("ad emit: name the kernel, e.g. glvol ad emit glsl/drr/drr.comp")
        if args.mode == "tangent":
            options = glvol.ad.TangentOptions(volume_gradient=args.volume_gradient)
            sys.stdout.write(glvol.ad.tangent_source(Path(args.file), options))
            return 0
        options = glvol.ad.ADOptions(volume_gradient=args.volume_gradient, partials=args.partials)
        sys.stdout.write(glvol.ad.adjoint_source(Path(args.file), options))
        return 0
    from glvol.ad import generated

    if args.check:  # glvol ad generate --check: fail when regeneration would change a committed file
        stale = generated.stale()
        for name in stale:
            print(f"stale: glsl/{name} (run glvol ad generate)")
        return 1 if stale else 0
    for name in generated.write():
        print(f"wrote glsl/{name}")
    return 0


def cmd_register(args):
    import glvol
    from glvol.drr import CArm, Pose
    from glvol.errors import SceneError
    from glvol.io import check_output_path, load_volume
    from glvol.registration.io import load_xray

    if len(args.xray) != len(args.carm):
        raise SceneError(f"register: give one --carm per --xray, got {len(args.xray)} X-rays and {len(args.carm)} C-arms")
    check_output_path(args.output)  # before the work, not after it
    ct = load_volume(args.ct, spacing=args.ct_spacing, series=args.ct_series)
    carms = [CArm.from_json(c) for c in args.carm]
    xrays = [load_xray(x, shape=c.shape if args.resample else None) for x, c in zip(args.xray, carms)]
    init = Pose.from_json(args.init)
    if args.init_centred:
        init = Pose.centred(ct, init.x)
    truth = Pose.from_json(args.truth) if args.truth else None
    if truth is not None and args.init_centred:
        truth = Pose.centred(ct, truth.x)
    result = glvol.register(ct, xrays, carms, init, truth=truth, overlay_dir=args.overlays, gradient=args.gradient,
                            levels=args.levels, ct_sigma_mm=args.ct_sigma, target_kind=args.target_kind)
    result.to_json(args.output)
    mtre = f", mTRE {result.initial_mtre_mm:.2f} -> {result.final_mtre_mm:.3f} mm" if truth is not None else ""
    print(f"glvol: registered in {result.time_s:.2f} s, {result.evaluations} evaluations, "
          f"E per level {[round(v, 5) for v in result.to_dict()['e_per_level']]}{mtre} -> {args.output}",
          file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="glvol", description="Ray-based medical image generation with OpenGL 4.3 compute shaders.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render a TOML scene file")
    p.add_argument("scene", help="scene file (.toml)")
    _render_args(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="render the built-in demo scene")
    _render_args(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("orbit", help="a rotating camera at a guaranteed frame time (adaptive sampling, thesis 4.4)")
    p.add_argument("scene", nargs="?", help="scene file (.toml); or --demo")
    p.add_argument("--demo", action="store_true", help="orbit the built-in demo scene")
    p.add_argument("--target-ms", type=_number(float, lo=0.0, lo_open=True), required=True, help="frame time to hold, ms")
    p.add_argument("--schedule", choices=["hard", "reactive"], default="hard",
                   help="hard: ray batches until the deadline; reactive: alpha_00 steered by the frame times")
    p.add_argument("--frames", type=_number(int, lo=1), default=200, help="frames of the orbit (default 200)")
    p.add_argument("--step", type=_number(float), default=1.8, help="degrees per frame about the camera's up (default 1.8)")
    p.add_argument("--still", type=_number(int, lo=0), default=0, help="frames at the last view afterwards (progressive refinement)")
    p.add_argument("-o", "--output", metavar="DIR", help="write frames as DIR/frame_NNNN.png")
    p.add_argument("--every", type=_number(int, lo=0), default=1, help="with -o: write every N-th frame (default 1; 0 none)")
    p.add_argument("--compare", action="store_true", help="also render each frame in full and report the SSIM")
    p.add_argument("--json", metavar="PATH", help="per-frame stats and the deadline report as JSON")
    _viewport_args(p)
    _adaptive_args(p)
    _backend_arg(p)
    p.set_defaults(func=cmd_orbit)

    p = sub.add_parser("info", help="OpenGL vendor, renderer, version and the limits glvol relies on; "
                                    "with FILE: shape, spacing, orientation and value range of a volume file")
    p.add_argument("file", nargs="?", help="a volume file or DICOM folder to describe instead")
    p.add_argument("--series", metavar="UID", help="SeriesInstanceUID, for a DICOM folder with several series")
    p.add_argument("--json", action="store_true")
    p.add_argument("--device", type=_number(int, lo=0), metavar="N",
                   help="EGL device index (default GLCONTEXT_DEVICE_INDEX or 0; the egl_device_N lines list them)")
    _backend_arg(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert a volume between formats (NIfTI, NRRD, MetaImage, DICOM folder, "
                                       "NumPy, ...), keeping its affine; prints what it wrote")
    p.add_argument("input", help="volume file or DICOM folder")
    p.add_argument("output", help="output volume: .nii, .nii.gz, .nrrd, .mha or .npz")
    p.add_argument("--spacing", type=_number(float, lo=0.0, lo_open=True), nargs=3, metavar=("DX", "DY", "DZ"),
                   help="voxel size in mm of an input without geometry (.npy)")
    p.add_argument("--series", metavar="UID", help="SeriesInstanceUID, for a DICOM folder with several series")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("bench", help="benchmarks (run without NAME to list them)")
    p.add_argument("name", nargs="?")
    p.add_argument("--quick", action="store_true", help="small sizes, under a minute")
    p.add_argument("--full", action="store_true", help="the thesis's full sizes")
    p.add_argument("--json", metavar="PATH", help="write the records as JSON")
    _backend_arg(p)
    from cli.batch import add_cluster_args  # registration: its starts as Dask tasks (docs/scale.md)

    add_cluster_args(p, _number, "in this process")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("ad", help="adjoint (reverse-mode) GLSL of a kernel: glvol ad emit FILE; "
                                  "glvol ad generate [--check] (the committed files under glsl/generated/)")
    p.add_argument("action", choices=["emit", "generate"])
    p.add_argument("file", nargs="?", help="emit: compute kernel (.comp) in the glvol.ad subset")
    p.add_argument("--volume-gradient", default="central", choices=["central", "precomputed", "trilinear"],
                   help="emit: adjoint of texture() (default central)")
    p.add_argument("--partials", default="group", choices=["group", "invocation"],
                   help="emit: one gradient row per work group (default) or per invocation")
    p.add_argument("--mode", default="adjoint", choices=["adjoint", "tangent"],
                   help="emit: reverse mode (default) or tangent (forward) mode: outputs and their derivatives")
    p.add_argument("--check", action="store_true", help="generate: only check, exit 1 if a file is stale")
    p.set_defaults(func=cmd_ad)

    p = sub.add_parser("register", help="2D/3D registration of a CT to X-rays (L-BFGS on image pyramids)")
    p.add_argument("--ct", required=True, help="CT in HU: any volume file glvol reads (glvol info FILE), or a DICOM folder")
    p.add_argument("--ct-spacing", type=_number(float, lo=0.0, lo_open=True), nargs=3, metavar=("DX", "DY", "DZ"),
                   help="voxel size in mm of a CT file without geometry (.npy)")
    p.add_argument("--ct-series", metavar="UID", help="SeriesInstanceUID, for a DICOM folder with several series")
    p.add_argument("--xray", action="append", required=True, help="X-ray image (.exr, .png, .dcm); repeat per view")
    p.add_argument("--carm", action="append", required=True, help="C-arm JSON (glvol.carm/1) of the matching --xray")
    p.add_argument("--init", required=True, help="initial pose JSON (glvol.pose/1)")
    p.add_argument("--init-centred", action="store_true",
                   help="take only x from --init (and --truth); the frame puts the CT box centre at the origin")
    p.add_argument("--truth", help="ground-truth pose JSON: report the mTRE")
    p.add_argument("-o", "--output", required=True, help="result JSON")
    p.add_argument("--overlays", metavar="DIR", help="write the final DRR over each X-ray as PNG into DIR")
    p.add_argument("--gradient", choices=["trilinear", "central", "precomputed", "tangent-trilinear", "tangent-gather",
                                          "tangent-precomputed", "numeric"], default="trilinear",
                   help="adjoint volume gradient (AD), the tangent pass (tangent-*) or numeric central differences "
                        "(NA); default trilinear")
    p.add_argument("--levels", type=_number(int, lo=1), default=5, help="pyramid levels (default 5)")
    p.add_argument("--ct-sigma", type=_number(float, lo=0.0), default=0.0, help="Gaussian smoothing of the CT in mm (default 0)")
    p.add_argument("--target-kind", choices=["log", "raw"], default="log",
                   help="log: attenuation-bright X-rays (D = 1 - NCC); raw: intensities (D = NCC + 1)")
    p.add_argument("--resample", action="store_true", help="resample each X-ray to its C-arm's detector size")
    p.set_defaults(func=cmd_register)

    from cli.carm import add_carm_parser  # glvol carm target|analyze|simulate|calibrate|pose (thesis Ch. 7)

    add_carm_parser(sub, _number)

    p = sub.add_parser("datasets", help="which real datasets are installed, and how to install the rest")
    p.set_defaults(func=cmd_datasets)

    from cli import access as access_cli  # glvol access ...: its arguments beside its commands (cli/access.py)

    access_cli.add_parser(sub, _number, _backend_arg)

    from cli import gallery as gallery_cli  # glvol gallery DATA... -o DIR | serve DIR (thesis Ch. 8, cli/gallery.py)

    gallery_cli.add_parser(sub, _number, _backend_arg)

    from cli import batch as batch_cli  # glvol drr dataset ...: batch work on Dask (cli/batch.py, docs/scale.md)

    batch_cli.add_parser(sub, _number, _backend_arg)
    return parser


def main(argv=None) -> int:
    from glvol.errors import GlvolError

    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error, already printed as one line (2)
        return exc.code
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = lambda m, *a, **k: print(f"glvol: warning: {m}", file=sys.stderr)
        try:
            rc = args.func(args)
        except GlvolError as exc:
            message = str(exc).replace("\r", "\\r").replace("\n", "\\n")  # one line, whatever a path or a library holds
            print(f"glvol: error: {message}", file=sys.stderr)
            return 2
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(main())
