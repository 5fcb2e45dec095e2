"""``glvol bench drr``: the differentiable DRR on this device (thesis 5.4, Tables 5.2–5.3).

Per volume, detector size and step d, on the pelvis phantom (AP view, a pose 4 mm / 2° off
the truth, log target rendered at the truth; medians of interleaved runs, see :func:`case`):

* ``drr_ms``: the DRR kernel alone (glsl/drr/drr.comp, Alg. 3), to ``glFinish``;
* ``f_ms``: one evaluation of E(x) (DRR, two NCC reduction passes, read-back of the sums);
* ``ad_<mode>_ms``: E and dE/dx by the generated adjoint (forward, NCC, seed, one fused
  adjoint pass), with the volume gradient "central" (on the fly), "precomputed" (gradient
  texture) and "trilinear";
* ``na_ms``: E and dE/dx by central differences on the GPU (1 + 12 evaluations of E);
* ``ad_tangent_<mode>_ms``: E and dE/dx by the tangent pass (DRR and its six pose tangents in
  one generated forward-mode kernel, NCC, one reduction; docs/drr.md, "Tangent mode"), with the
  volume gradient "trilinear" (exact, 8 texel fetches), "gather" (the same exact gradient from 2
  textureGather of a 2D-array copy of μ) and "precomputed" (one RGBA fetch);
* ``ad_over_f`` = ad_central_ms / f_ms and ``na_over_ad`` = na_ms / ad_central_ms (the
  thesis's AD/f 4.98–5.63 and NA/AD 2.1–2.4), and the same for "precomputed", AD/f for
  "trilinear", and ``ad_over_f_tangent_<mode>``, ``na_over_ad_tangent_<mode>`` for the tangent
  pass (the issue's AD/f ≤ 2, NA/AD ≥ 6), all from the same interleaved rounds.

Sizes: ``--quick`` 64³ and 128³ at 64² and 128² (d = voxel); default 128³ and 256³ at 128² and
256², d = voxel and voxel / 2; ``--full`` adds 512² detectors and the chest CT of
``glvol.datasets`` (512 × 512 × 133) when installed. Times are medians of several runs.

Sections (records carry ``section``):

* ``timing``: the times and ratios above.
* ``accuracy``: accuracy against time (the issue's table). For each volume, detector size and
  step d, the error of dE/dx against the float64 gradient of the same discretization
  (:func:`glvol.drr.contributions.gradient`, mode "trilinear": the exact derivative of E as
  discretized, which float64 central differences approach) for AD with each volume gradient and
  for NA (GPU central differences) at h = 10⁻¹ … 10⁻⁵ mm (angles h / 50 rad), with the time of
  each. ``error`` = max_k |ĝ_k − ĝ_ref,k| / max_k |ĝ_ref,k| on ĝ = (g_t, g_angle / 50 mm) (per mm
  of motion at 50 mm, the registration's scaling); ``error_own`` compares an AD mode with the
  float64 chain rule of its own volume gradient (the implementation error; "central" and
  "precomputed" are smoothed gradients, so their ``error`` is the smoothing);
  ``cos`` = cosine between ĝ and ĝ_ref (descent quality). Sizes: ``--quick`` pelvis 64³ (4 mm
  voxels) at 32² and 64² with d = 4 mm, 64² with d = 2 mm (see :func:`_accuracy_cases`); default
  the same with 128³ (2 mm) at 64² and 128², and the chest CT reduced to 128 × 128 × 66 (a real CT
  that ends in tissue) at 128² when installed; ``--full`` adds 256³ at 128².
* ``peers``: RTK's Joseph projector (``itk-rtk``) and plastimatch's ``drr -i exact``, when
  installed, on the case n³ → n² of each timing volume (``--quick`` 64³ → 64², 128³ → 128²;
  default 128³ → 128², 256³ → 256²): same μ, pose (truth + OFFSET) and detector, glvol at
  d = voxel; the peer's time, glvol's forward DRR time in the same rounds, their ratio and
  1 − NCC of the images (:func:`peer_case`, :mod:`glvol.bench.drr_peers`). A peer that cannot
  run (and DiffDRR, which needs PyTorch) gets an "n.p." row with the reason.

:func:`plot` also writes the per-pixel gradient contribution images of thesis Fig. 5.2
(``drr_fig_5_2_<case>.png``: the 6 components; ``drr_fig_5_2_<case>_<component>.png``: the
component the thesis shows, grey = 0, brighter positive) and, with matplotlib, error against
time (``drr_accuracy.png``).
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from ..drr import AttenuationVolume, CArm, Pose, carm_orientation, drr, ncc, simulate_xray
from ..drr import contributions
from ..drr.gpu import SAME_GRADIENT_AS, DrrRenderer
from ..gl.context import shared_context
from ..phantoms import pelvis_ct
from .report import pyplot, save_figure

TIMING_COLUMNS = [("volume", "volume"), ("detector", "detector"), ("step_mm", "d mm"), ("drr_ms", "DRR ms"),
           ("f_ms", "f = E ms"), ("ad_central_ms", "AD central ms"), ("ad_precomputed_ms", "AD precomp. ms"),
           ("ad_trilinear_ms", "AD trilin. ms"), ("na_ms", "NA ms"), ("ad_over_f", "AD/f"),
           ("na_over_ad", "NA/AD"), ("ad_over_f_precomputed", "AD/f precomp."),
           ("na_over_ad_precomputed", "NA/AD precomp."), ("ad_over_f_trilinear", "AD/f trilin."),
           ("ad_tangent_trilinear_ms", "TAN trilin. ms"), ("ad_tangent_gather_ms", "TAN gather ms"),
           ("ad_tangent_precomputed_ms", "TAN precomp. ms"),
           ("ad_over_f_tangent_trilinear", "TAN/f trilin."), ("na_over_ad_tangent_trilinear", "NA/TAN trilin."),
           ("ad_over_f_tangent_gather", "TAN/f gather"), ("na_over_ad_tangent_gather", "NA/TAN gather"),
           ("ad_over_f_tangent_precomputed", "TAN/f precomp."), ("na_over_ad_tangent_precomputed", "NA/TAN precomp.")]
ACCURACY_COLUMNS = [("volume", "volume"), ("detector", "detector"), ("step_mm", "d mm"), ("method", "method"),
                    ("h", "h mm"), ("error", "error vs float64"), ("error_own", "vs own float64"), ("cos", "cos"),
                    ("ms", "ms"), ("over_f", "ms / f")]
PEER_COLUMNS = [("peer", "peer"), ("volume", "volume"), ("detector", "detector"), ("status", "status"),
                ("ms", "peer ms"), ("glvol_ms", "glvol ms"), ("glvol_kernel_ms", "glvol kernel ms"),
                ("ratio", "peer / glvol"), ("one_minus_ncc", "1 - NCC"), ("threads", "threads"),
                ("own_ms", "own ms"), ("reason", "reason")]
COLUMNS = {"timing": TIMING_COLUMNS, "accuracy": ACCURACY_COLUMNS, "peers": PEER_COLUMNS}

#: Central-difference steps of the NA rows of the accuracy section (mm; angles h / ANGLE_SCALE_MM rad).
NA_STEPS_MM = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5)
#: mm of motion per rad at the ROI (the registration's scaling of the angles; 50 mm = half the mTRE ROI).
ANGLE_SCALE_MM = 50.0

#: Offset of the evaluated pose from the truth: t in mm, angles in rad.
OFFSET = np.array([4.0, -3.0, 2.0, 0.03, -0.02, 0.04])
#: Field of view of the detector at the isocentre is about this times the volume's largest extent.
FIELD_OF_VIEW = 1.2


def _view(n: int, extent_mm: float) -> CArm:
    """An AP view (1000 mm SDD, 750 mm SID) of n² pixels covering FIELD_OF_VIEW × extent at the isocentre."""
    spacing = FIELD_OF_VIEW * extent_mm * 1000.0 / 750.0 / n
    return CArm((n, n), (spacing, spacing), 1000.0, 750.0, world_from_carm=carm_orientation(0.0, 0.0))


def _volumes(quick: bool, full: bool):
    sizes = (64, 128) if quick else (128, 256)
    for n in sizes:
        yield f"pelvis {n}^3", AttenuationVolume.from_hu(pelvis_ct((n, n, n), 256.0 / n))
    if full:
        from .. import datasets

        if datasets.is_available("chest_ct"):
            yield "chest CT 512x512x133", AttenuationVolume.from_hu(datasets.volume("chest_ct"))


def case(renderer: DrrRenderer, view: CArm, step: float, repeats: int) -> dict:
    """Times of one (volume, detector, step) case; see the module docstring for the keys.

    The methods are timed in interleaved rounds (one call of each per round, after one warm-up
    call each) and the median over rounds is kept, so a change of load on a shared machine
    shifts all of them alike and the ratios stay comparable.
    """
    truth = Pose.centred(renderer.volume)
    pose = truth.with_x(truth.x + OFFSET)
    target = renderer.render(view, truth, step).line_integral
    views, targets = [view], [target]
    ctx = renderer.glctx.ctx

    def drr_kernel():
        renderer._forward(view, pose, step)
        ctx.finish()

    def evaluate(gradient):
        return lambda: renderer.similarity(views, targets, pose, step_mm=step, gradient=gradient)

    methods = {"drr_ms": drr_kernel, "f_ms": evaluate(None), "ad_central_ms": evaluate("central"),
               "ad_precomputed_ms": evaluate("precomputed"), "ad_trilinear_ms": evaluate("trilinear"),
               "ad_tangent_trilinear_ms": evaluate("tangent-trilinear"), "ad_tangent_gather_ms": evaluate("tangent-gather"),
               "ad_tangent_precomputed_ms": evaluate("tangent-precomputed"), "na_ms": evaluate("numeric")}
    times = {k: [] for k in methods}
    for fn in methods.values():
        fn()  # warm-up: compiles, first-touch of textures
    for _ in range(repeats):
        for key, fn in methods.items():
            t0 = time.perf_counter()
            fn()
            times[key].append((time.perf_counter() - t0) * 1e3)
    out = {key: statistics.median(t) for key, t in times.items()}
    out["runs"] = repeats
    out["ad_over_f"] = out["ad_central_ms"] / out["f_ms"]
    out["na_over_ad"] = out["na_ms"] / out["ad_central_ms"]
    out["ad_over_f_precomputed"] = out["ad_precomputed_ms"] / out["f_ms"]
    out["na_over_ad_precomputed"] = out["na_ms"] / out["ad_precomputed_ms"]
    out["ad_over_f_trilinear"] = out["ad_trilinear_ms"] / out["f_ms"]
    for mode in ("trilinear", "gather", "precomputed"):
        out[f"ad_over_f_tangent_{mode}"] = out[f"ad_tangent_{mode}_ms"] / out["f_ms"]
        out[f"na_over_ad_tangent_{mode}"] = out["na_ms"] / out[f"ad_tangent_{mode}_ms"]
    return out


def _scaled(g) -> np.ndarray:
    """dE/dx per mm of motion: (g_t, g_angle / ANGLE_SCALE_MM)."""
    return np.asarray(g, np.float64) / np.array([1.0, 1.0, 1.0] + [ANGLE_SCALE_MM] * 3)


def _errors(g, g_ref) -> tuple:
    a, b = _scaled(g), _scaled(g_ref)
    return (float(np.max(np.abs(a - b)) / np.max(np.abs(b))),
            float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b))))


def accuracy(renderer: DrrRenderer, view: CArm, step: float, repeats: int) -> list:
    """Accuracy-against-time rows of one (volume, detector, step) case (module docstring).

    The target is the float64 DRR at the truth, log-converted; the pose is the truth + OFFSET.
    """
    volume = renderer.volume
    truth = Pose.centred(volume)
    pose = truth.with_x(truth.x + OFFSET)
    target = simulate_xray(drr(volume, view, truth, step).line_integral, log=True)
    views, targets = [view], [target]
    t0 = time.perf_counter()
    exact = contributions.gradient(volume, views, targets, pose, step, "trilinear")
    reference_ms = (time.perf_counter() - t0) * 1e3

    def timed(**kw):
        renderer.similarity(views, targets, pose, step_mm=step, **kw)  # warm-up (compiles)
        times, result = [], None
        for _ in range(repeats):
            t = time.perf_counter()
            result = renderer.similarity(views, targets, pose, step_mm=step, **kw)
            times.append((time.perf_counter() - t) * 1e3)
        return result, statistics.median(times)

    _, f_ms = timed(gradient=None)
    rows = [{"method": "float64 numpy (reference)", "h": None, "error": 0.0, "error_own": None, "cos": 1.0,
             "ms": reference_ms, "over_f": reference_ms / f_ms}]
    for mode in ("central", "precomputed", "trilinear", "tangent-trilinear", "tangent-gather", "tangent-precomputed"):
        result, ms = timed(gradient=mode)
        volume_gradient = SAME_GRADIENT_AS.get(mode, mode)
        own = exact if volume_gradient == "trilinear" else contributions.gradient(volume, views, targets, pose, step,
                                                                                  volume_gradient)
        error, cos = _errors(result.gradient, exact)
        rows.append({"method": f"AD {mode}", "h": None, "error": error, "error_own": _errors(result.gradient, own)[0],
                     "cos": cos, "ms": ms, "over_f": ms / f_ms})
    for h in NA_STEPS_MM:
        steps = (h,) * 3 + (h / ANGLE_SCALE_MM,) * 3
        result, ms = timed(gradient="numeric", steps=steps)
        error, cos = _errors(result.gradient, exact)
        rows.append({"method": "NA (GPU central differences)", "h": h, "error": error, "error_own": None, "cos": cos,
                     "ms": ms, "over_f": ms / f_ms})
    return rows


def truncated_chest_ct():
    """The chest CT of ``glvol.datasets`` block-averaged by (4, 4, 2) to 128 × 128 × 66 (2.8 × 2.8 × 5 mm), or None
    when it is not installed: a real CT cut off by its field of view (tissue on its first and last slices)."""
    from .. import datasets

    if not datasets.is_available("chest_ct"):
        return None
    return AttenuationVolume.from_hu(datasets.volume("chest_ct")).downsampled((4, 4, 2))


def _accuracy_cases(quick: bool, full: bool):
    """(label, volume, detector, step) of the accuracy section.

    The pelvis phantom has soft tissue up to its z faces (μ ≈ 0.045 mm⁻¹ there) and the chest CT
    (default and ``--full``, when installed) tissue on its first and last slices, like any CT cut by
    its field of view: both are sampled with their air border (docs/drr.md, "Volumes that end in
    tissue"), which makes E continuous, so NA converges towards the exact gradient as h falls until
    float32 cancellation takes over.
    """
    n, voxel = (64, 4.0) if quick else (128, 2.0)
    pelvis = AttenuationVolume.from_hu(pelvis_ct((n, n, n), voxel))
    small, large = (32, 64) if quick else (64, 128)
    for detector, step in ((small, voxel), (large, voxel), (large, voxel / 2.0)):
        yield f"pelvis {n}^3", pelvis, detector, step
    chest = None if quick else truncated_chest_ct()
    if chest is not None:
        yield "chest CT /(4,4,2) 128x128x66", chest, 128, min(chest.spacing)
    if full:
        yield "pelvis 256^3", AttenuationVolume.from_hu(pelvis_ct((256, 256, 256), 1.0)), 128, 1.0


def _own_ms(runner, repeats: int):
    """Median of a peer's self-reported times over the timed calls (plastimatch), else None."""
    own = [t for t in getattr(runner, "own_ms", [])[-repeats:] if t is not None]
    return statistics.median(own) if own else None


def peer_case(renderer: DrrRenderer, view: CArm, label: str, repeats: int, threads: int = None) -> list:
    """Peers rows of one (volume, detector) case: each installed peer against glvol's forward DRR.

    glvol renders at the truth + OFFSET with d = the smallest voxel edge; ``glvol_ms`` is
    :meth:`DrrRenderer.render` (kernel and read-back of I and Ω: the image in host memory, as
    the peers deliver it), ``glvol_kernel_ms`` the kernel alone to ``glFinish`` (the timing
    section's "DRR ms"). glvol and the peers are timed in interleaved rounds after a warm-up
    (:func:`glvol.bench.drr_peers.time_interleaved`), in this process (plastimatch as a
    subprocess per call). ``ratio`` = peer ms / glvol ms, ``one_minus_ncc`` = 1 − NCC between the
    peer's DRR and glvol's over the whole detector. A peer that cannot run gives no row here
    (see :func:`peers`).
    """
    from . import drr_peers

    volume = renderer.volume
    truth = Pose.centred(volume)
    pose = truth.with_x(truth.x + OFFSET)
    step = min(volume.spacing)
    ctx = renderer.glctx.ctx

    def kernel():
        renderer._forward(view, pose, step)
        ctx.finish()

    runners = {"glvol": lambda: renderer.render(view, pose, step).line_integral, "glvol_kernel": kernel}
    made, rows = [], []
    for key, make in (("rtk", drr_peers.RtkJoseph), ("plastimatch", drr_peers.PlastimatchDrr)):
        try:
            runner = make(volume, view, pose, threads=threads)
        except drr_peers.PeerUnavailable:
            continue  # not installed: reported once by peers()
        try:
            runner()  # a first run: a peer that is installed but fails gets an "n.p." row here
        except drr_peers.PeerUnavailable as exc:
            name, _ = drr_peers.PEERS[key]
            rows.append({"section": "peers", "peer": name, "volume": label, "status": "n.p.", "reason": str(exc)})
            continue
        runners[key] = runner
        made.append(key)
    if not made:
        return rows
    times = drr_peers.time_interleaved(runners, repeats)
    glvol_ms, reference = times["glvol"][0], times["glvol"][2]
    for key in made:
        ms, _, image = times[key]
        name, what = drr_peers.PEERS[key]
        agreement = ncc(reference, image)
        rows.append({"section": "peers", "peer": name, "what": what, "volume": label,
                     "detector": f"{view.width}x{view.height}", "status": "run", "ms": ms, "glvol_ms": glvol_ms,
                     "glvol_kernel_ms": times["glvol_kernel"][0], "ratio": ms / glvol_ms,
                     "ncc": agreement, "one_minus_ncc": 1.0 - agreement,
                     "scale": float(image.sum() / reference.sum()), "threads": runners[key].threads,
                     "own_ms": _own_ms(runners[key], repeats), "runs": repeats,
                     "reason": "" if key == "rtk" else "ms: subprocess incl. start and file I/O; own ms: its "
                     "'Total time'"})
        if hasattr(runners[key], "close"):
            runners[key].close()
    return rows


def peers() -> list:
    """"n.p." rows of the peers section: each peer that cannot run here, with the reason."""
    from . import drr_peers

    rows = []
    for key, reason in (("rtk", drr_peers.rtk_status()), ("plastimatch", drr_peers.plastimatch_status()),
                        ("diffdrr", drr_peers.diffdrr_status())):
        if reason:
            name, what = drr_peers.PEERS[key]
            rows.append({"section": "peers", "peer": name, "what": what, "status": "n.p.", "reason": reason})
    return rows


def run(quick=False, full=False, backend=None):
    glctx = shared_context(backend)
    glctx.make_current()
    repeats = 9 if quick else 7
    detectors = (64, 128) if quick else (128, 256, 512) if full else (128, 256)
    records, peer_rows = [], []
    for label, volume in _volumes(quick, full):
        voxel = min(volume.spacing)
        steps = (voxel,) if quick else (voxel, voxel / 2.0)
        extent = float(np.max(np.asarray(volume.shape) * np.asarray(volume.spacing)))
        renderer = DrrRenderer(volume, glctx)
        try:
            for n in detectors:
                view = _view(n, extent)
                for step in steps:
                    rec = {"section": "timing", "volume": label, "detector": f"{n}x{n}", "step_mm": round(step, 3),
                           "device": glctx.info["renderer"]}
                    rec.update(case(renderer, view, step, repeats))
                    records.append(rec)
            n_vol = max(volume.shape)
            if n_vol in detectors:  # the peer cases: n³ -> n² (128³ -> 128², 256³ -> 256²)
                peer_rows += peer_case(renderer, _view(n_vol, extent), label, 3 if quick else 5)
        finally:
            renderer.release()
    for label, volume, n, step in _accuracy_cases(quick, full):
        extent = float(np.max(np.asarray(volume.shape) * np.asarray(volume.spacing)))
        renderer = DrrRenderer(volume, glctx)
        try:
            for row in accuracy(renderer, _view(n, extent), step, 3 if quick else 5):
                records.append({"section": "accuracy", "volume": label, "detector": f"{n}x{n}", "step_mm": step,
                                "device": glctx.info["renderer"], **row})
        finally:
            renderer.release()
    records += peer_rows + peers()
    return records, COLUMNS


#: The component thesis Fig. 5.2 shows for each case: (index into x, name).
FIG_5_2_COMPONENTS = {"translation": (0, "t_x"), "rotation": (3, "phi")}


def plot(records: list, out_dir) -> list:
    """Fig. 5.2 contribution images (PNG, always) and error against time (matplotlib, if installed)."""
    from pathlib import Path

    from ..imageio import write_image

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    volume, view, target, truth = contributions.fig_5_2_problem()
    renderer = DrrRenderer(volume, shared_context(), step_mm=contributions.FIG_5_2_STEP_MM)
    try:
        for case, offset in contributions.FIG_5_2_OFFSETS.items():
            c = renderer.gradient_contributions(view, target, truth.with_x(offset), gradient="central")
            k, name = FIG_5_2_COMPONENTS[case]
            zoom = np.ones((6, 6, 1))
            written.append(write_image(out_dir / f"drr_fig_5_2_{case}.png",
                                       np.kron(contributions.contribution_image(c.per_pixel, c.mask), zoom)))
            written.append(write_image(out_dir / f"drr_fig_5_2_{case}_{name}.png",
                                       np.kron(contributions.component_image(c.per_pixel[k], c.mask), zoom)))
    finally:
        renderer.release()
    rows = [r for r in records if r.get("section") == "accuracy" and r.get("h") is not None or
            r.get("section") == "accuracy" and str(r.get("method", "")).startswith("AD")]
    plt = pyplot("DRR")
    if plt is None:
        return written
    if rows:
        fig, ax = plt.subplots(figsize=(6, 4))
        for key in sorted({(r["volume"], r["detector"], r["step_mm"]) for r in rows}):
            sel = [r for r in rows if (r["volume"], r["detector"], r["step_mm"]) == key]
            na = [r for r in sel if r["h"] is not None]
            line, = ax.plot([r["ms"] for r in na], [r["error"] for r in na], "o-", label=f"NA {key[0]}, {key[1]}, d {key[2]} mm")
            for r in sel:
                if r["h"] is None:
                    ax.plot(r["ms"], max(r["error"], 1e-8), "s", color=line.get_color())
                    ax.annotate(r["method"][3:], (r["ms"], max(r["error"], 1e-8)), fontsize=7)
        ax.set(xscale="log", yscale="log", xlabel="time for E and dE/dx (ms)", ylabel="error vs float64 gradient",
               title="DRR gradient: accuracy against time (squares: AD)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(out_dir / "drr_accuracy.png")
        save_figure(fig, written[-1])
    return written
