"""``glvol bench adaptive``: feature-guided adaptive sampling vs regular subsampling (thesis 4.5, 4.7).

Section "quality" (thesis 4.5, Fig. 4.4): for each scene and ray fraction (``FRACTIONS``, of the
viewport's pixels; 100 % traces every ray and must equal the full render), the same number of
rays is spent several ways, each compared with the full-resolution render of the same renderer
by AAPD, RMSE, SSIM and FLIP (:func:`glvol.adaptive.image_errors`; FLIP is empty without
``flip-evaluator``) and timed (median ms; the step times of Table 4.1: feature buffer, ray
cast, reconstruction). Methods (the ``method`` column):

- ``guided``: feature-guided sampling with the default priority table (every feature kind;
  feature buffer, Eq. 4.2 priorities in sorted mode, diamond-square reconstruction;
  :mod:`glvol.adaptive`);
- ``guided: <kind>``: one row per kind of :data:`glvol.adaptive.FEATURE_KINDS`, that kind alone
  at its default priority (the per-feature curves of Fig. 4.4; the exterior silhouette is
  drawn since contours are off);
- ``regular``: regular subsampling (a lower-resolution render with bilinear upscaling).

``SSIM win`` / ``FLIP win`` are the shares of views where a guided method beats regular (for
regular: 1 - those of ``guided``). Scenes: opaque synthetic meshes with sharp silhouettes on a
slab that fills the frame; a synthetic volume; the CGAL bunny, armadillo and fandisk (simplified
to at most 20000 faces; ``--quick``: fandisk alone, 5000 faces); the chest CT (soft tissue +
bone, and bone alone) and the MNI152 T1 (the brain, and its white matter), two transfer
functions each, shaded (Phong and a headlight), block-averaged to an edge of 128 voxels (256
``--full``; not in ``--quick``), their feature mesh an iso-surface simplified to 20000 faces.
Meshes that are not installed are skipped with a note row; volumes fall back to phantoms (the
``source`` of each record says which). Each scene is seen from ``views`` cameras evenly spaced
on a turn (2 / 4 / 8 for ``--quick`` / default / ``--full``: a subset of the 200 frames of the
thesis's rotating camera). The rows ``mean of N`` average the scenes' medians per method and
fraction (the averaged curves of Fig. 4.4); plot them against the log of ``rays``. Records also
carry ``segments`` (feature lines drawn) and ``feature_pixels``: a kind that finds no lines on
a surface samples like the pattern alone.

Section "frame time" (thesis 4.4, Fig. 4.6, the deadline report): a rotating camera (1.8 degrees a
frame, the thesis's 200 frames per turn; all 200, 8 in ``--quick``) and then a few frames at a still view,
rendered by :class:`glvol.adaptive.FrameScheduler` in hard and reactive mode for target frame times
given as fractions of the full render's median time (``x0.5`` is the "half the full frame time" of
the issue) and in ms. Per row: achieved median and worst frame time (wall clock), share of frames
over the target and the worst overrun, mean share of pixels traced per frame, the median fixed
cost of a frame (feature buffer, fragment lists, priorities) and of its reconstruction, median AAPD / SSIM
against the full render of each frame, and the SSIM of the last still frame (progressive
refinement). Baselines at the ray count of the first hard row that traced rays and met every
deadline: regular subsampling, frame
blending and warping (:mod:`glvol.adaptive.temporal`). Scenes: the synthetic meshes, the CGAL
bunny and armadillo, and the chest CT (shaded, block-averaged) where installed.
"""
from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from .. import datasets
from ..adaptive import (DEFAULT_PRIORITIES, FEATURE_KINDS, AdaptiveSampler, FrameScheduler, TemporalBaseline,
                        deadline_report, image_errors, render_regular, scene_feature_meshes)
from ..errors import GlvolError
from ..gl.context import shared_context
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from ..scene import Leaf, Light, Material, Mesh, Phong, Scene, Surface, TransferFunction, Volume, transform
from . import scenes as bench_scenes
from .scenes import orbit_cameras

COLUMNS = [("scene", "scene"), ("viewport", "viewport"), ("fraction", "ray %"), ("method", "method"),
           ("rays", "rays"), ("aapd", "AAPD"), ("rmse", "RMSE"), ("ssim", "SSIM"), ("win", "SSIM win"),
           ("flip", "FLIP"), ("flip_win", "FLIP win"),
           ("median_ms", "total ms"), ("features_ms", "features ms"), ("raycast_ms", "raycast ms"),
           ("reconstruct_ms", "reconstr. ms"), ("full_ms", "full render ms")]

#: Ray fractions of the quality section (1.0: every ray, equal to the full render).
FRACTIONS = (0.06, 0.10, 0.25, 0.5, 1.0)

FRAME_COLUMNS = [("scene", "scene"), ("viewport", "viewport"), ("frames", "frames"), ("method", "method"),
                 ("budget", "target"), ("target_ms", "target ms"), ("median_ms", "median ms"), ("max_ms", "max ms"),
                 ("over", "over %"), ("worst_overrun_ms", "worst overrun ms"), ("ray_percent", "rays %"),
                 ("fixed_ms", "fixed ms"), ("reconstruct_ms", "reconstr. ms"),
                 ("aapd", "AAPD"), ("ssim", "SSIM"), ("still_ssim", "still SSIM"), ("full_ms", "full render ms")]


def _opaque(color) -> Material:
    return Material(color, 0.0, Surface(color, 1.0, Phong(0.2, 0.7, 0.3, 24)))


def mesh_scene() -> Scene:
    """Opaque torus, sphere and boxes on a large slab: sharp silhouettes over a frame-filling object."""
    leaves = [
        Leaf(material=_opaque((0.9, 0.6, 0.3)), boundary=Mesh.torus(10, 3.5, 48),
             world_from_object=transform.translation((-4, 2, 4)) @ transform.rotation((1, 0, 0), 60), name="torus"),
        Leaf(material=_opaque((0.3, 0.6, 0.9)), boundary=Mesh.sphere(5.5, center=(-4, 2, 4), subdivisions=3), name="sphere"),
        Leaf(material=_opaque((0.9, 0.3, 0.4)), boundary=Mesh.box((6, -12, -6), (13, -5, 6)), name="block"),
        Leaf(material=_opaque((0.8, 0.8, 0.3)), boundary=Mesh.cylinder(3, 10, 32),
             world_from_object=transform.translation((9, 9, -1)), name="post"),
        Leaf(material=_opaque((0.5, 0.8, 0.45)), boundary=Mesh.box((-18, -18, -9), (18, 18, -6)), name="slab"),
    ]
    return Scene(leaves, lights=[Light("headlight"), Light("directional", direction=(0.4, 0.3, -1.0), intensity=0.5)])


def volume_scene(n: int = 48) -> Scene:
    """Two smooth blobs on an n^3 grid with a TF showing their surface, shaded; iso-surface feature mesh."""
    x = np.linspace(-1, 1, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    blob = np.exp(-4 * (X**2 + 1.4 * Y**2 + 0.8 * Z**2)) + 0.6 * np.exp(-30 * ((X - 0.35) ** 2 + Y**2 + (Z - 0.3) ** 2))
    v = Volume((blob * 200).astype(np.float32), spacing=1.0, name=f"blobs{n}")
    tf = TransferFunction([[0, 1, 0.8, 0.6, 0.0], [60, 1, 0.8, 0.6, 0.0], [80, 1, 0.7, 0.5, 0.5], [200, 1, 1, 1, 0.8]],
                          name="surface")
    return Scene([Leaf(volume=v, transfer_function=tf, shading=Phong(0.2, 0.7, 0.3, 20), name="blobs")],
                 lights=[Light("headlight")])


def zoomed_orbit(scene: Scene, size: int, views: int, zoom: float, elevation_deg: float = 45.0) -> list:
    """``orbit_cameras`` moved ``zoom`` times closer to the scene's centre (the object fills the frame)."""
    from ..scene import Camera

    out = []
    for c in orbit_cameras(scene, size, views, elevation_deg):
        eye = c.target + (c.eye - c.target) / zoom
        out.append(Camera(eye, c.target, c.up, c.fov_y, width=size, height=size))
    return out


def kind_priorities(kind: str) -> dict:
    """The priority table that enables feature ``kind`` alone, at its default priority.

    With contours at 0 the exterior silhouette is drawn (``FeatureBuffer._hidden`` skips it only
    under contours of at least its priority), so every kind of :data:`FEATURE_KINDS` gets lines.
    """
    if kind not in DEFAULT_PRIORITIES:
        raise GlvolError(f"unknown feature kind {kind!r}; known: {', '.join(FEATURE_KINDS)}")
    return {k: (DEFAULT_PRIORITIES[k] if k == kind else 0.0) for k in FEATURE_KINDS}


def quality_samplers(renderer, kinds=FEATURE_KINDS, simplify_faces: int = 20000, **options) -> dict:
    """Method name -> :class:`AdaptiveSampler` of the quality section, for one renderer.

    ``"guided"``: the default priority table (all kinds); ``"guided: <kind>"``: only that kind
    (:func:`kind_priorities`). The samplers share one list of feature meshes (the iso-surfaces
    are extracted and the curvature of each mesh computed once). ``options`` are further
    :class:`AdaptiveSampler` parameters.
    """
    meshes = scene_feature_meshes(renderer.scene, options.pop("iso_levels", None), simplify_faces)
    samplers = {"guided": AdaptiveSampler(renderer, feature_meshes=meshes, **options)}
    for kind in kinds:
        samplers[f"guided: {kind}"] = AdaptiveSampler(renderer, priorities=kind_priorities(kind),
                                                      feature_meshes=meshes, **options)
    return samplers


def _median(xs) -> float:
    return float(statistics.median(xs))


def _win_shares(errors, baseline) -> tuple:
    """(SSIM win, FLIP win): shares of views where ``errors`` beat ``baseline`` (ties at a perfect
    image count as wins); FLIP win None without FLIP values."""
    ssim = float(np.mean([e["ssim"] > b["ssim"] or e["ssim"] == b["ssim"] == 1.0 for e, b in zip(errors, baseline)]))
    if any(e["flip"] is None for e in errors + baseline):
        return ssim, None
    flip = float(np.mean([e["flip"] < b["flip"] or e["flip"] == b["flip"] == 0.0 for e, b in zip(errors, baseline)]))
    return ssim, flip


def _error_medians(errors) -> dict:
    out = {k: _median([e[k] for e in errors]) for k in ("aapd", "rmse", "ssim")}
    out["flip"] = _median([e["flip"] for e in errors]) if all(e["flip"] is not None for e in errors) else None
    return out


def compare(renderer, samplers: dict, regular_renderer, cameras, fractions, repeats: int = 1,
            warmup: bool = True) -> list:
    """Quality records of one scene: every sampler and regular subsampling per ray fraction.

    Parameters
    ----------
    renderer : FragmentListRenderer
        Gives the full-resolution reference of every camera (rendered twice, the second timed)
        and traces the samplers' rays.
    samplers : dict
        Method name -> :class:`AdaptiveSampler` over ``renderer`` (:func:`quality_samplers`).
    regular_renderer : FragmentListRenderer
        The same scene for :func:`render_regular` (its own buffers at the low viewports).
    cameras : list of Camera
        The views; records are medians over them.
    fractions : sequence of float
        Ray budgets as fractions of the viewport's pixels, in (0, 1].
    repeats : int
        Timed renders per method, view and fraction (errors from the last).
    warmup : bool
        One untimed render per method, view and fraction first (no first-use allocation in the
        times).

    Returns
    -------
    list of dict
        Per fraction: one record per sampler (``method`` its name), then ``"regular"``, with
        ``fraction`` (%), ``rays``, ``aapd``, ``rmse``, ``ssim``, ``flip`` (None without
        flip-evaluator), ``win`` / ``flip_win`` (share of views where the method beats
        regular; for regular: 1 - that of ``"guided"``), median step times (ms), ``full_ms``
        and ``views``.
    """
    if not samplers:
        raise GlvolError("compare needs at least one sampler")
    bad = [f for f in fractions if not 0.0 < f <= 1.0]
    if bad:
        raise GlvolError(f"ray fractions must lie in (0, 1], got {bad}")
    results = {(f, m): [] for f in fractions for m in [*samplers, "regular"]}  # -> [(errors, [timed results])]
    full_ms = []
    for camera in cameras:
        renderer.render(camera)
        full = renderer.render(camera)  # second render: no first-frame allocation in the time
        full_ms.append(full.timings_ms["total"])
        pixels = camera.width * camera.height
        for fraction in fractions:
            rays = max(1, int(round(fraction * pixels)))
            if warmup:
                render_regular(regular_renderer, camera, rays)
            regular = [render_regular(regular_renderer, camera, rays) for _ in range(repeats)]
            results[fraction, "regular"].append((image_errors(regular[-1][0], full.image), regular))
            for method, sampler in samplers.items():
                if warmup:
                    sampler.render(camera, budget_rays=rays)  # at this ray count and viewport
                guided = [sampler.render(camera, budget_rays=rays) for _ in range(repeats)]
                results[fraction, method].append((image_errors(guided[-1].image, full.image), guided))
    out = []
    for fraction in fractions:
        common = {"fraction": 100 * fraction, "full_ms": _median(full_ms), "views": len(cameras)}
        regular_errors = [e for e, _ in results[fraction, "regular"]]
        wins = {}
        for method in samplers:
            rows = results[fraction, method]
            errors = [e for e, _ in rows]
            wins[method] = _win_shares(errors, regular_errors)
            t = [r.timings_ms for _, rs in rows for r in rs]
            last = [rs[-1].stats for _, rs in rows]
            out.append({**common, "method": method, "rays": _median([st["rays"] for st in last]),
                        **_error_medians(errors), "win": wins[method][0], "flip_win": wins[method][1],
                        "segments": _median([sum(st["segments"].values()) for st in last]),
                        "feature_pixels": _median([st["feature_pixels"] for st in last]),
                        **{f"{step}_ms": _median([x[step] for x in t])
                           for step in ("features", "raycast", "reconstruct")},
                        "median_ms": _median([x["total"] for x in t])})
        rows = results[fraction, "regular"]
        t = [r[2] for _, rs in rows for r in rs]
        versus = wins.get("guided", next(iter(wins.values())))
        out.append({**common, "method": "regular", "rays": _median([rs[-1][1]["rays"] for _, rs in rows]),
                    **_error_medians(regular_errors), "win": 1 - versus[0],
                    "flip_win": None if versus[1] is None else 1 - versus[1],
                    **{f"{step}_ms": _median([x[step] for x in t]) for step in ("raycast", "reconstruct")},
                    "median_ms": _median([x["total"] for x in t])})
    return out


def mean_over_scenes(records: list) -> list:
    """Per method and ray fraction, the mean of the scenes' medians (the averaged curves of
    Fig. 4.4); ``scene`` is ``"mean of N"``."""
    groups = {}
    for r in records:
        if r.get("rays") is not None:
            groups.setdefault((r["viewport"], r["fraction"], r["method"]), []).append(r)
    out = []
    for (viewport, fraction, method), rows in groups.items():
        mean = {}
        for key in ("rays", "aapd", "rmse", "ssim", "win", "flip", "flip_win", "median_ms", "features_ms",
                    "raycast_ms", "reconstruct_ms", "full_ms"):
            values = [r.get(key) for r in rows]
            mean[key] = None if any(v is None for v in values) else float(np.mean(values))
        out.append({"section": "quality", "scene": f"mean of {len(rows)}", "viewport": viewport, "fraction": fraction,
                    "method": method, **mean, "source": ", ".join(r["scene"] for r in rows)})
    return out


def mesh_leaf_scene(mesh, name: str, extent_mm: float = 40.0) -> Scene:
    """An opaque, Phong-shaded mesh scaled to ``extent_mm`` and centred on the origin."""
    bounds = mesh.bounds()
    size = float(np.max(bounds[1] - bounds[0]))
    m = transform.scaling(extent_mm / size) @ transform.translation(-bounds.mean(axis=0))
    return Scene([Leaf(material=_opaque((0.85, 0.8, 0.7)), boundary=mesh, world_from_object=m, name=name)],
                 lights=[Light("headlight"), Light("directional", direction=(0.4, 0.3, -1.0), intensity=0.5)])


def frame_time_scenes(quick: bool, full: bool) -> list:
    """(name, scene, zoom, sampler options, source) of the frame-time section; real data where installed."""
    faces = 5000 if quick else 20000
    out = [("meshes", mesh_scene(), 1.7, {}, "synthetic")]
    for name in ("bunny",) if quick else ("bunny", "armadillo"):
        try:
            mesh = bench_scenes.simplified(datasets.mesh(name), faces, f"{name}-{faces}")
        except datasets.DatasetMissing:
            continue
        out.append((name, mesh_leaf_scene(mesh, name), 1.3, {}, f"{name}: real (CGAL), {faces} faces"))
    sources = []
    ct = bench_scenes.chest_ct(64 if quick else 256 if full else 128, sources)
    scene = Scene([Leaf(volume=ct, transfer_function=bench_scenes.ct_tf(), shading=Phong(0.3, 0.6, 0.2, 20),
                        name="chest")], lights=[Light("headlight")])
    out.append(("chest CT", scene, 1.3, {"simplify_faces": 5000 if quick else 20000},
                f"{sources[0]} -> {ct.shape}"))
    return out


def bone_tf() -> TransferFunction:
    """CT bone only (HU): transparent below 200 HU, opaque cortical bone from about 1000 HU."""
    return TransferFunction([[-1000, 1, 0.95, 0.85, 0.0], [200, 1, 0.95, 0.85, 0.0], [400, 1, 0.93, 0.82, 0.4],
                             [1000, 1, 1, 0.95, 0.9]], name="bone")


def white_matter_tf(color) -> TransferFunction:
    """T1 MRI, relative units: only the brightest band (white matter of the MNI152 template)."""
    return TransferFunction([[0.0, *color, 0.0], [0.75, *color, 0.0], [0.85, *color, 0.3], [1.0, *color, 0.5]],
                            relative=True, name="white matter")


def _shaded_volume(volume, tf, name) -> Scene:
    return Scene([Leaf(volume=volume, transfer_function=tf, shading=Phong(0.3, 0.6, 0.2, 20), name=name)],
                 lights=[Light("headlight")])


def quality_scenes(quick: bool, full: bool):
    """Yield (name, scene, zoom, sampler options, source) of the quality section.

    The synthetic meshes and volume; the CGAL bunny, armadillo and fandisk (``--quick``: fandisk
    alone), simplified to at most 20000 faces (5000 quick); the chest CT and the MNI152 T1, block-averaged
    to an edge of 128 voxels (256 ``--full``), each with two transfer functions (CT: soft tissue +
    bone and bone alone; T1: the brain and its white matter). A mesh that is not installed is
    skipped: its tuple has ``scene`` None and the install hint as ``source``. Volumes fall back to
    phantoms (:mod:`glvol.bench.scenes`), which their ``source`` says.
    """
    faces = 5000 if quick else 20000
    yield "meshes", mesh_scene(), 1.7, {}, "synthetic"
    yield "volume", volume_scene(48 if quick else 96), 1.5, {}, "synthetic"
    for name in ("fandisk",) if quick else ("bunny", "armadillo", "fandisk"):
        try:
            mesh = datasets.mesh(name)
        except datasets.DatasetMissing as exc:
            yield name, None, None, None, str(exc)
            continue
        if len(mesh.faces) > faces:  # never subdivided: fandisk's sharp edges would round off
            mesh = bench_scenes.simplified(mesh, faces, f"{name}-{faces}")
        yield name, mesh_leaf_scene(mesh, name), 1.3, {}, f"{name}: real (CGAL), {len(mesh.faces)} faces"
    if quick:
        return
    edge = 256 if full else 128
    options = {"simplify_faces": faces}
    color = bench_scenes.COLORS[0]
    volumes = (("chest CT", "chest", bench_scenes.chest_ct,
                (("soft tissue + bone", bench_scenes.ct_tf()), ("bone", bone_tf()))),
               ("MNI T1", "t1", lambda edge, sources: bench_scenes.mni("t1", edge, sources),
                (("brain", bench_scenes.mr_tf(color)), ("white matter", white_matter_tf(color)))))
    for title, leaf, load, tfs in volumes:
        sources = []
        volume = load(edge, sources)  # one volume, loaded once, for both transfer functions
        source = f"{sources[-1]} -> {volume.shape}"
        phantom = " (phantom)" if "phantom" in source else ""
        for label, tf in tfs:
            yield f"{title}{phantom} / {label}", _shaded_volume(volume, tf, leaf), 1.3, options, source


def run_quality(glctx, quick: bool, full: bool, scenes=None, size: int = None, views: int = None,
                kinds=FEATURE_KINDS, fractions=FRACTIONS) -> list:
    """Records of the quality section (see the module docstring).

    ``scenes`` replaces :func:`quality_scenes` (an iterable of its tuples); ``size`` (pixels),
    ``views``, ``kinds`` (the per-kind rows) and ``fractions`` replace the tier's values.
    """
    size = size or (128 if quick else 512 if full else 256)
    views = views or (2 if quick else 8 if full else 4)
    repeats = 1 if quick else 3
    records = []
    device = glctx.info.get("renderer")
    for name, scene, zoom, options, source in (quality_scenes(quick, full) if scenes is None else scenes):
        if scene is None:
            print(f"note: quality scene {name!r} skipped: {source}", file=sys.stderr)
            records.append({"section": "quality", "scene": name, "method": "skipped: not installed", "source": source,
                            "device": device})
            continue
        renderer = FragmentListRenderer(scene, RenderOptions(), glctx)
        regular_renderer = FragmentListRenderer(scene, RenderOptions(), glctx)
        samplers = quality_samplers(renderer, kinds, **options)
        feature_meshes = [f"{m.name}: {len(m.faces)} faces, weight {m.weight:.2f}"
                          for m in samplers["guided"].feature_buffer.feature_meshes]
        cameras = zoomed_orbit(scene, size, views, zoom)
        for r in compare(renderer, samplers, regular_renderer, cameras, fractions, repeats, warmup=repeats > 1):
            records.append({"section": "quality", "scene": name, "viewport": f"{size}x{size}", "source": source,
                            "feature_meshes": feature_meshes, "device": device, **r})
        for sampler in samplers.values():
            sampler.release()
        renderer.release()
        regular_renderer.release()
    return records + mean_over_scenes(records)


def _still_ssim(frames, camera, run_frame, reference) -> float:
    image = None
    for _ in range(frames):
        image, _ = run_frame(camera)
    return image_errors(image, reference)["ssim"]


def frame_time_rows(renderer, sampler, cameras, fulls, budgets, still_frames) -> list:
    """Hard and reactive rows per budget, then the baselines at the ray count of the first hard row
    (in ``budgets`` order) that traced rays and met every deadline."""
    rows = []
    pixels = cameras[0].width * cameras[0].height
    baseline_rays = None
    for label, target in budgets:
        for mode in ("hard", "reactive"):
            scheduler = FrameScheduler(renderer, target, mode, sampler=sampler)
            stats = []
            errors = []
            for camera, reference in zip(cameras, fulls):
                image, st = scheduler.frame(camera)
                stats.append(st)
                errors.append(image_errors(image, reference))
            still = _still_ssim(still_frames, cameras[-1], scheduler.frame, fulls[-1])
            report = deadline_report(stats, target)
            step = lambda *names: float(np.median([sum(st["timings_ms"].get(n, 0.0) for n in names) for st in stats]))
            rows.append({"method": mode, "budget": label, "target_ms": target,
                         "median_ms": report["median_ms"], "max_ms": report["max_ms"], "over": report["over_percent"],
                         "over_frames": report["over"], "worst_overrun_ms": report["worst_overrun_ms"],
                         "ray_percent": report["ray_percent"], "unresolved_frames": report["unresolved_frames"],
                         "fixed_ms": step("features", "fragments", "priority", "saliency"),
                         "reconstruct_ms": step("reconstruct"),
                         "aapd": float(np.median([e["aapd"] for e in errors])),
                         "ssim": float(np.median([e["ssim"] for e in errors])), "still_ssim": still})
            rays = float(np.mean([st["rays"] for st in stats]))
            if mode == "hard" and baseline_rays is None and rays >= 1 and not report["over"]:
                baseline_rays, baseline_label = int(round(rays)), label
    if baseline_rays is None:
        return rows
    methods = {"regular": lambda camera: (render_regular(renderer, camera, baseline_rays)[0], {}),
               "blend": TemporalBaseline(renderer, baseline_rays, "blend").frame,
               "warp": TemporalBaseline(renderer, baseline_rays, "warp").frame}
    for method, run_frame in methods.items():
        errors, times = [], []
        for camera, reference in zip(cameras, fulls):
            t0 = time.perf_counter()
            image, _ = run_frame(camera)
            times.append((time.perf_counter() - t0) * 1e3)
            errors.append(image_errors(image, reference))
        still = _still_ssim(still_frames, cameras[-1], run_frame, fulls[-1])
        rows.append({"method": method, "budget": f"rays of hard {baseline_label}", "median_ms": float(np.median(times)),
                     "max_ms": float(max(times)), "ray_percent": 100 * baseline_rays / pixels,
                     "aapd": float(np.median([e["aapd"] for e in errors])),
                     "ssim": float(np.median([e["ssim"] for e in errors])), "still_ssim": still})
    for m in methods.values():
        owner = getattr(m, "__self__", None)
        if owner is not None:
            owner.release()
    return rows


def run_frame_time(glctx, quick: bool, full: bool) -> list:
    size = 128 if quick else 512 if full else 256
    frames = 8 if quick else 200   # the thesis's rotating camera: 200 frames of 1.8 degrees
    still_frames = 2 if quick else 5
    absolute = (50.0, 200.0) if quick else (10.0, 25.0, 50.0, 100.0, 200.0)
    records = []
    for name, scene, zoom, options, source in frame_time_scenes(quick, full):
        renderer = FragmentListRenderer(scene, RenderOptions(), glctx)
        sampler = AdaptiveSampler(renderer, **options)
        cameras = zoomed_orbit(scene, size, 200, zoom)[:frames]
        renderer.render(cameras[0])
        full_renders = [renderer.render(c) for c in cameras]
        fulls = [r.image for r in full_renders]
        full_ms = float(statistics.median(r.timings_ms["total"] for r in full_renders))
        budgets = [("x0.5", 0.5 * full_ms), ("x1", full_ms)] + [(f"{t:g} ms", t) for t in absolute]
        for r in frame_time_rows(renderer, sampler, cameras, fulls, budgets, still_frames):
            records.append({"section": "frame time", "scene": name, "viewport": f"{size}x{size}", "frames": frames,
                            "full_ms": full_ms, "source": source, "device": glctx.info.get("renderer"), **r})
        sampler.release()
        renderer.release()
    return records


LINE_COST_COLUMNS = [("scene", "scene"), ("viewport", "viewport"), ("frames", "frames"), ("lines", "lines"),
                     ("full_ms", "full render ms"), ("lines_ms", "lines ms"), ("draw_ms", "draw ms"),
                     ("falloff_ms", "falloff ms"), ("features_ms", "feature buffer ms"),
                     ("fixed_ms", "fixed ms"), ("fixed_percent", "fixed % of full"), ("target_ms", "x0.5 target ms"),
                     ("median_ms", "median ms"), ("over", "late %"), ("ray_percent", "rays %"), ("ssim", "SSIM"),
                     ("segments", "segments"), ("overflow", "overflow")]


def run_line_cost(glctx, quick: bool, full: bool, frames: int = None) -> list:
    """Section "line cost" (thesis 4.6): the fixed per-frame cost of an adaptive frame (feature
    buffer, fragment lists, priorities, saliency; medians) with the view-dependent lines extracted
    on the host and on the GPU (:mod:`glvol.features.gpu_lines`), against the full render, and hard
    mode at x0.5 of the full render's median (measured first): late frames. Per camera the full
    render, the host-line frame and the GPU-line frame run one after the other, so all three see
    the same machine load. Bunny and armadillo (20000 faces; 5000 ``--quick``) at 256^2 (128
    ``--quick``), a rotating camera of ``frames`` frames."""
    size = 128 if quick else 512 if full else 256
    frames = frames or (6 if quick else 40)
    records = []
    for name, scene, zoom, options, source in frame_time_scenes(quick, full):
        if name not in ("bunny", "armadillo"):
            continue
        renderer = FragmentListRenderer(scene, RenderOptions(), glctx)
        cameras = zoomed_orbit(scene, size, 200, zoom)[:frames]
        renderer.render(cameras[0])
        target = 0.5 * float(statistics.median(renderer.render(c).timings_ms["total"] for c in cameras[:5]))
        runs = {}
        for lines in ("host", "gpu"):
            sampler = AdaptiveSampler(renderer, gpu_lines=lines == "gpu", **options)
            run = {"sampler": sampler, "scheduler": FrameScheduler(renderer, target, "hard", sampler=sampler),
                   "stats": [], "errors": [], "steps": [], "segments": [], "overflow": []}

            def timed_render(camera, run=run, render=sampler.feature_buffer.render):
                frame = render(camera)
                run["steps"].append(frame.timings_ms)
                run["segments"].append(sum(frame.segments.values()))
                run["overflow"].append(sum((frame.overflow or {}).values()))
                return frame
            sampler.feature_buffer.render = timed_render
            runs[lines] = run
        full_ms = []
        for camera in cameras:
            reference = renderer.render(camera)
            full_ms.append(reference.timings_ms["total"])
            for run in runs.values():
                image, st = run["scheduler"].frame(camera)
                run["stats"].append(st)
                run["errors"].append(image_errors(image, reference.image))
        full_median = _median(full_ms)
        for lines, run in runs.items():
            stats, steps = run["stats"], run["steps"][-frames:]
            report = deadline_report(stats, target)
            fixed = float(np.median([sum(st["timings_ms"].get(n, 0.0) for n in ("features", "fragments", "priority",
                                                                                 "saliency")) for st in stats]))
            records.append({"section": "line cost", "scene": name, "viewport": f"{size}x{size}", "frames": frames,
                            "lines": lines, "full_ms": full_median,
                            **{f"{k}_ms": _median([t[k] for t in steps]) for k in ("lines", "draw", "falloff")},
                            "features_ms": _median([sum(t.values()) for t in steps]), "fixed_ms": fixed,
                            "fixed_percent": 100.0 * fixed / full_median, "target_ms": target,
                            "median_ms": report["median_ms"], "over": report["over_percent"],
                            "ray_percent": report["ray_percent"],
                            "ssim": float(np.median([e["ssim"] for e in run["errors"]])),
                            "segments": _median(run["segments"][-frames:]), "overflow": int(sum(run["overflow"])),
                            "source": source, "device": glctx.info.get("renderer")})
            run["sampler"].release()
        renderer.release()
    return records


def run(quick=False, full=False, backend=None):
    glctx = shared_context(backend)
    glctx.make_current()
    records = run_quality(glctx, quick, full)
    records += run_frame_time(glctx, quick, full)
    records += run_line_cost(glctx, quick, full)
    return records, {"quality": COLUMNS, "frame time": FRAME_COLUMNS, "line cost": LINE_COST_COLUMNS}


def plot(records: list, out_dir) -> list:
    """``adaptive_quality.png``: SSIM against the ray fraction per sampling method (the mean over the
    scenes where it was taken, else each scene: the twin of thesis Fig. 4.4)."""
    from pathlib import Path

    from .report import pyplot, save_figure

    rows = [r for r in records if r.get("section") == "quality" and r.get("ssim") is not None
            and r.get("fraction") is not None]
    means = [r for r in rows if str(r.get("scene", "")).startswith("mean of")]
    rows = means or rows
    plt = pyplot("adaptive") if rows else None
    if plt is None:
        return []
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for key in dict.fromkeys((r["scene"], r["method"]) for r in rows):
        sel = sorted((r for r in rows if (r["scene"], r["method"]) == key), key=lambda r: r["fraction"])
        ax.plot([100.0 * r["fraction"] for r in sel], [r["ssim"] for r in sel], "o-",
                label=key[1] if means else f"{key[0]}: {key[1]}")
    ax.set(xscale="log", xlabel="rays traced (% of the pixels)", ylabel="SSIM against the full render",
           title="glvol bench adaptive: quality against rays")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return [save_figure(fig, Path(out_dir) / "adaptive_quality.png")]
