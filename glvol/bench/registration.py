"""``glvol bench registration``: accuracy, capture range and speed of 2D/3D registration (thesis 5.5).

The experiment of thesis 5.5 on simulated X-rays, so that the error is known exactly:

1. A CT and three views (AP, lateral, 45° oblique tilted 20°); X-ray images simulated at the
   ground-truth pose by a projector that shares no projection code with glvol's DRR
   (:func:`glvol.bench.drr_peers.independent_drr`: Siddon's exact path lengths in float64 numpy,
   :mod:`glvol.bench.siddon`, or on request RTK's Joseph projector on the CT with its air border) and Eq. 5.2
   (log-converted, Poisson noise, I0 = 10⁴ photons per unattenuated pixel, fixed seeds): the
   "independent" targets, which every method registers. The "inverse crime" control: the line
   integrals of glvol's own GPU DRR at the truth, without noise — the model that registers made
   the images, so only the optimizer's and the pyramid's errors are left — registered from the
   same starts by :data:`INVERSE_CRIME_METHODS` (``register()``'s default, AD trilinear; one
   method keeps the runtime). Section "targets" says which projector ran and how far each
   target set is from glvol's DRR (1 − NCC); section "inverse crime" puts the two final mTREs
   side by side.
2. Start poses drawn per initial-mTRE bin (:func:`glvol.drr.sample_starts`, fixed seed; mTRE
   after van de Kraats on 1000 points in a 10 cm cube at the CT centre).
3. Every start registered by each of :data:`REGISTRATION_METHODS` on the same optimizer (nlopt
   L-BFGS, five-level pyramids): **AD** (gradient by the generated adjoint, volume gradient
   "central" as in the thesis), **AD trilinear** (the exact derivative of the trilinear samples),
   **TAN trilinear** (the same gradient by the tangent pass, ``"tangent-gather"``, docs/drr.md)
   and **NA** (central differences of E on the GPU). Success: final mTRE < 1.5 mm.
4. Tables (twins of thesis Tables 5.1–5.3, on the independent targets; Table 5.1 also on the
   inverse-crime ones): final mTRE of the successful runs, success %,
   capture range (largest initial mTRE up to which ≥ 90 % succeed), the share below 1 mm of
   the starts within 10 mm; mean gradient time (one E-and-gradient evaluation on the finest
   level during the runs), mean registration time, their NA/AD ratios and AD/f; and the
   gradient methods timed at one pose (NA, AD central, AD precomputed, AD trilinear, TAN trilinear,
   f = one evaluation of E),
   absolute and relative to f. The scatter plot of initial vs final mTRE with the success curve
   (Figures 5.3–5.4) is written as ``registration_scatter.png`` next to ``--json``.
5. Peer: DiffDRR's autograd gradient driven by the same nlopt L-BFGS needs torch; it is
   reported "n.p." (not present) when torch or diffdrr is not installed.

Resumable: every registration is appended as one JSON line to ``<json stem>.runs.jsonl``
next to ``--json`` (default ``results/registration.runs.jsonl``) and skipped on a rerun with
the same configuration (a hash of it is stored with each line); progress is printed per run.
The registrations are tasks (:func:`register_start`) of :func:`glvol.batch.run_tasks`: in this
process by default, on a Dask cluster with ``--workers N``, ``--scheduler`` or ``--scheduler-file``
(docs/scale.md).

Sizes: ``--quick`` the pelvis phantom 32³ at 8 mm, 32² views, 4 bins × 1 start (51 s here);
default the chest CT (``glvol.datasets.volume("chest_ct")``, 512 × 512 × 133) block-averaged by
(4, 4, 2) to 128 × 128 × 66 at 2.8 × 2.8 × 5 mm (the pelvis phantom 128³ when the CT is not
installed), 128² views, initial mTRE 0–30 mm in 15 bins × 4 starts: 240 registrations, of which
the inverse-crime control is 60 and +12 % of the time (NA is two thirds of it); the same with
1 start per bin took 29 min on llvmpipe at load 4–9, so the default is about two hours on a
busy machine (docs/registration.md); ``--full`` the full-resolution chest CT, 512² views, the
thesis's 70 bins of 1 mm × 10 starts.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import validation
from ..drr import AttenuationVolume, CArm, Pose, carm_orientation, ncc, sample_starts, simulate_xray
from ..drr.gpu import DrrRenderer
from ..drr.mtre import SUCCESS_MTRE_MM, capture_range, roi_centre, roi_points
from ..gl.context import shared_context
from ..phantoms import pelvis_ct
from ..registration import Registration, RegistrationError, RegistrationOptions
from .drr_peers import PEERS, independent_drr
from .report import pyplot, save_figure

COLUMNS = {
    "targets": [("targets", "targets"), ("made_by", "made by"), ("noise", "noise"), ("views", "views"),
                ("one_minus_ncc_noise_free", "1 - NCC to glvol DRR, noise-free"),
                ("one_minus_ncc_target", "1 - NCC to glvol DRR, target"), ("projector_s", "projector s / view")],
    "Table 5.1": [("dataset", "dataset"), ("targets", "targets"), ("method", "method"), ("registrations", "runs"),
                  ("mtre_success_mm", "mTRE mm (successes)"), ("median_final_mtre_mm", "median final mTRE mm"),
                  ("success_percent", "success %"),
                  ("capture_range_mm", "capture range mm"), ("within_10mm_below_1mm_percent", "≤10 mm start: <1 mm %")],
    "inverse crime": [("dataset", "dataset"), ("method", "method"), ("projector", "independent projector"),
                      ("mtre_inverse_crime_mm", "mTRE mm, glvol DRR targets"),
                      ("mtre_independent_mm", "mTRE mm, independent + Poisson"),
                      ("median_inverse_crime_mm", "median mm, glvol DRR"),
                      ("median_independent_mm", "median mm, independent"),
                      ("success_inverse_crime_percent", "success %, glvol DRR"),
                      ("success_independent_percent", "success %, independent")],
    "Table 5.2": [("dataset", "dataset"), ("xray_size", "X-ray size"), ("method", "method"),
                  ("gradient_s", "gradient s"), ("registration_s", "registration s"), ("evaluations", "evaluations"),
                  ("ad_over_f", "AD/f")],
    "Table 5.3": [("dataset", "dataset"), ("method", "gradient"), ("time_s", "time s"), ("relative_to_f", "relative to f")],
    "peer": [("peer", "peer"), ("status", "status"), ("reason", "reason")],
    "failed run": [("targets", "targets"), ("method", "method"), ("start", "start"), ("worker", "worker"),
                   ("error", "error")],
}

#: Views of the experiment: (primary, secondary) C-arm angles in degrees (carm_orientation).
VIEW_ANGLES = ((0.0, 0.0), (90.0, 0.0), (45.0, 20.0))
#: Detector field of view at the isocentre, times the CT's largest extent.
FIELD_OF_VIEW = 1.2
#: Photons per unattenuated pixel of the independent targets (Eq. 5.2 with Poisson noise).
I0 = 1.0e4
SEED = 20240611
#: Methods registered to the inverse-crime targets as well (every method registers the independent ones).
INVERSE_CRIME_METHODS = ("AD trilinear",)


def tiny_config() -> dict:
    """A few-second configuration (the tests use it): phantom 24³, 16² views, 2 bins × 1 start, 3 levels."""
    return dict(label="phantom 24^3 (tiny)", dataset="phantom", phantom_n=24, detector=16, edges_mm=[2.0, 6.0, 10.0],
                per_bin=1, levels=3, seed=SEED, ct_sigma_mm=0.0, timing_repeats=2)


def config_for(quick: bool, full: bool) -> dict:
    """The configuration of ``--quick``, the default or ``--full`` (module docstring, "Sizes").

    Besides these keys a configuration may name ``methods`` (some of :data:`REGISTRATION_METHODS`:
    a shorter study) and ``projector`` (``"rtk"`` or ``"siddon"``, the projector of the independent
    targets; default Siddon on every machine, so that the figure does not depend on what is installed).
    """
    if quick:
        return dict(label="pelvis phantom 32^3", dataset="phantom", phantom_n=32, detector=32,
                    edges_mm=[0.0, 5.0, 10.0, 15.0, 20.0], per_bin=1, levels=5, seed=SEED, ct_sigma_mm=0.0,
                    timing_repeats=3)
    if full:
        return dict(label="chest CT 512x512x133", dataset="chest_ct", downsample=(1, 1, 1), detector=512,
                    edges_mm=list(np.arange(0.0, 71.0, 1.0)), per_bin=10, levels=5, seed=SEED, ct_sigma_mm=0.0,
                    timing_repeats=5)
    return dict(label="chest CT /(4,4,2) 128x128x66", dataset="chest_ct", downsample=(4, 4, 2), detector=128,
                edges_mm=list(np.arange(0.0, 31.0, 2.0)), per_bin=4, levels=5, seed=SEED, ct_sigma_mm=0.0,
                timing_repeats=5)


def _config_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=float).encode()).hexdigest()[:12]


@dataclass(frozen=True)
class Case:
    """The registration problem of a configuration (module docstring, step 1).

    Attributes
    ----------
    volume : AttenuationVolume
    views : list of CArm
    truth : Pose
    targets : dict str -> list of (rows, columns) float64
        One X-ray per view for each target set: "independent" (the independent projector's line
        integrals, Poisson noise, log-converted) and "inverse crime" (glvol's GPU DRR line
        integrals, no noise).
    label : str
        The dataset's name in the tables.
    projector : str
        Key in :data:`glvol.bench.drr_peers.PEERS` of the projector of the independent targets.
    rows : list of dict
        The "targets" section.
    """

    volume: AttenuationVolume
    views: list
    truth: Pose
    targets: dict
    label: str
    projector: str
    rows: list


def _one_minus_ncc(images, references) -> float:
    """Mean over the views of 1 − NCC over the whole detector."""
    return float(np.mean([1.0 - ncc(a, b) for a, b in zip(images, references)]))


def build_case(config: dict, glctx) -> Case:
    """The :class:`Case` of a configuration (module docstring, step 1)."""
    label = config["label"]
    if config["dataset"] == "chest_ct":
        from .. import datasets

        if datasets.is_available("chest_ct"):
            vol = AttenuationVolume.from_hu(datasets.volume("chest_ct"))
            if tuple(config["downsample"]) != (1, 1, 1):
                vol = vol.downsampled(tuple(config["downsample"]))
        else:
            print(f"glvol bench registration: chest_ct is not installed ({datasets.install_command('chest_ct')}); "
                  "using the pelvis phantom 128^3", file=sys.stderr)
            vol, label = AttenuationVolume.from_hu(pelvis_ct((128, 128, 128), 2.0)), "pelvis phantom 128^3"
    else:
        n = config["phantom_n"]
        vol = AttenuationVolume.from_hu(pelvis_ct((n, n, n), 256.0 / n))
    extent = float(np.max(np.asarray(vol.shape) * np.asarray(vol.spacing)))
    n = config["detector"]
    spacing = FIELD_OF_VIEW * extent * 1000.0 / 750.0 / n
    views = [CArm((n, n), (spacing, spacing), 1000.0, 750.0, world_from_carm=carm_orientation(p, s))
             for p, s in VIEW_ANGLES]
    truth = Pose.centred(vol)
    renderer = DrrRenderer(vol, glctx)
    try:
        own = [renderer.render(v, truth).line_integral for v in views]
    finally:
        renderer.release()
    t0 = time.perf_counter()
    # Siddon by default, on every machine: the study's figure must not depend on whether an optional
    # package is installed, and μ constant per voxel is the discretization furthest from glvol's.
    # RTK integrates between the outer voxel centres, half a voxel short of the box glvol's DRR and
    # Siddon take the CT to fill: it gets the CT with its air border, so all image the same object.
    projector = config.get("projector", "siddon")
    source = vol.with_air_border() if projector == "rtk" else vol
    peer = [independent_drr(source, v, truth, peer=projector) for v in views]
    projector_s = (time.perf_counter() - t0) / len(views)
    projector = peer[0][1]
    noise_free = [image for image, _ in peer]
    independent = [simulate_xray(image, i0=I0, log=True, noise=True, seed=config["seed"] + i)
                   for i, image in enumerate(noise_free)]
    n = len(views)
    rows = [{"section": "targets", "targets": "independent", "made_by": PEERS[projector][0], "projector": projector,
             "noise": f"Poisson, I0 = {I0:g} photons/pixel", "photons_per_pixel": I0, "views": n,
             "one_minus_ncc_noise_free": _one_minus_ncc(noise_free, own),
             "one_minus_ncc_target": _one_minus_ncc(independent, own), "projector_s": projector_s},
            {"section": "targets", "targets": "inverse crime", "made_by": "glvol GPU DRR", "projector": "glvol",
             "noise": "none", "photons_per_pixel": None, "views": n, "one_minus_ncc_noise_free": 0.0,
             "one_minus_ncc_target": 0.0}]
    return Case(vol, views, truth, {"independent": independent, "inverse crime": own}, label, projector, rows)


def _load_runs(path: Path) -> dict:
    runs = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                runs[rec["key"]] = rec
    return runs


def _gradient_timings(problem: Registration, pose: Pose, repeats: int) -> dict:
    """Seconds per call at the finest level: f, AD central / precomputed / trilinear, TAN trilinear, NA (interleaved,
    medians)."""
    renderer, level = problem.renderers[-1], problem.levels[-1]
    methods = {"f": None, "AD central": "central", "AD precomputed": "precomputed", "AD trilinear": "trilinear",
               "TAN trilinear": "tangent-gather", "NA": "numeric"}
    times = {k: [] for k in methods}
    for g in methods.values():
        renderer.similarity(level.carms, level.xrays, pose, gradient=g)  # warm-up
    for _ in range(repeats):
        for key, g in methods.items():
            t0 = time.perf_counter()
            renderer.similarity(level.carms, level.xrays, pose, gradient=g)
            times[key].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def runs_of(methods=None) -> list:
    """The (targets, method) pairs the study registers: each method (default all of
    :data:`REGISTRATION_METHODS`) on the independent targets, then those of :data:`INVERSE_CRIME_METHODS`
    on the inverse-crime ones."""
    methods = list(REGISTRATION_METHODS) if methods is None else [
        validation.choice(m, "registration study method", REGISTRATION_METHODS) for m in methods]
    return ([("independent", m) for m in methods]
            + [("inverse crime", m) for m in INVERSE_CRIME_METHODS if m in methods])


@dataclass(frozen=True, eq=False)
class Study:
    """What every registration task of a study shares (sent once to each worker): the case, the pyramid
    options and the configuration's hash."""

    case: Case
    levels: int
    ct_sigma_mm: float
    digest: str
    backend: str | None = None


@dataclass(frozen=True)
class StartTask:
    """One registration of a study: start ``start`` (x0, in initial-mTRE bin ``bin``) by ``method`` on ``targets``."""

    key: str
    targets: str
    method: str
    start: int
    bin: int
    x0: tuple

    def describe(self) -> dict:
        return {"targets": self.targets, "method": self.method, "start": self.start, "x0": list(self.x0)}


def register_start(study: Study, task: StartTask) -> dict:
    """Register one start (a batch task, pure but for its times); returns its record (a line of the runs file)."""
    from ..batch.worker import run_gl

    return run_gl(_register_start, study, task)


def _register_start(study: Study, task: StartTask) -> dict:
    from ..batch.worker import gl_context, scene_resource

    case = study.case
    options = RegistrationOptions(gradient=REGISTRATION_METHODS[task.method], levels=study.levels,
                                  ct_sigma_mm=study.ct_sigma_mm)
    problem = scene_resource(("registration", study.digest, task.targets, task.method),
                             lambda: Registration(case.volume, case.targets[task.targets], case.views, options,
                                                  gl_context(study.backend)))
    try:
        result = problem.run(case.truth.with_x(np.asarray(task.x0)), case.truth)
        status = "ok"
    except RegistrationError as exc:  # a NaN gradient: recorded as a failed run
        result, status = exc.result, f"stopped: {exc}"
    return {"key": task.key, "config": study.digest, "dataset": case.label, "targets": task.targets,
            "projector": case.projector if task.targets == "independent" else "glvol", "method": task.method,
            "start": task.start, "bin": task.bin, "x0": list(task.x0),
            "initial_mtre_mm": result.initial_mtre_mm, "final_mtre_mm": result.final_mtre_mm,
            "time_s": result.time_s, "evaluations": result.evaluations,
            "evaluation_time_s": result.evaluation_time_s,
            "e_per_level": [lv.e_final for lv in result.levels], "status": status}


def experiment(config: dict, glctx, runs_path, progress: bool = True, cluster=None, backend=None) -> list:
    """Run (or resume) the experiment of a configuration; returns the records of every section.

    The registrations are tasks (:func:`register_start`) of :func:`glvol.batch.run_tasks`: in this process
    (``cluster`` None, the default), or on a :class:`glvol.batch.cluster.Cluster`'s workers. Each finished
    run is appended to ``runs_path`` as it arrives; a run that raises is reported (section "failed run")
    and retried by the next resume; Ctrl-C keeps the finished runs and raises KeyboardInterrupt.
    """
    from ..batch import Progress, run_tasks
    from ..batch.worker import release_scenes

    runs_path = Path(runs_path)
    runs_path.parent.mkdir(parents=True, exist_ok=True)
    done = _load_runs(runs_path)
    case = build_case(config, glctx)
    vol, views, truth, label = case.volume, case.views, case.truth, case.label
    # the independent targets depend on the projector found here: a rerun with another one starts afresh
    digest = _config_hash(dict(config, projector=case.projector, i0=I0))
    points = roi_points(roi_centre(vol))
    starts = sample_starts(truth, config["edges_mm"], config["per_bin"], config["seed"], points=points)
    plan = runs_of(config.get("methods"))  # a configuration may name fewer methods (a short study)
    keys = [(f"{digest}|{targets}|{method}|{i}", targets, method, i) for targets, method in plan
            for i in range(len(starts.x))]
    tasks = [StartTask(key, targets, method, i, int(starts.bin[i]), tuple(float(v) for v in starts.x[i]))
             for key, targets, method, i in keys if key not in done]
    in_process = getattr(cluster, "client", None) is None
    study = Study(case, config["levels"], config["ct_sigma_mm"], digest,  # in this process: glctx's backend
                  backend if in_process else cluster.spec.backend)
    records, problems = [], {}
    total, count = len(keys), [len(keys) - len(tasks)]

    def keep(task, rec):
        done[task.key] = rec
        count[0] += 1
        with runs_path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        bar.write(f"[{task.targets}, {task.method} {count[0]}/{total}] start {task.start}: mTRE "
                  f"{rec['initial_mtre_mm']:.2f} -> {rec['final_mtre_mm']:.3f} mm, {rec['time_s']:.1f} s, "
                  f"{rec['evaluations']} evaluations")

    try:
        with Progress(len(tasks), "glvol bench registration", "auto" if progress else "quiet",
                      unit="registrations") as bar:
            batch = run_tasks(register_start, tasks, cluster=cluster, shared=(study,), describe=StartTask.describe,
                              on_result=keep, progress=bar)
        if in_process:
            release_scenes(lambda key: key[0] == "registration")  # this process's GPU memory, as before
        if batch.interrupted:
            print(f"glvol bench registration: interrupted; {count[0]} of {total} runs kept in {runs_path}, rerun "
                  "to resume", file=sys.stderr)
            raise KeyboardInterrupt
        records += [dict(done[key], section="run") for key, *_ in keys if key in done]
        records += [dict(f.task, section="failed run", error=f.error, worker=f.worker) for f in batch.failures]
        records.append({"section": "batch", "registrations": len(batch.results), "failed": len(batch.failures),
                        "elapsed_s": batch.elapsed_s, "cluster": getattr(cluster, "description", "this process")})
        timing_key = ("independent", "AD")
        if timing_key not in problems:
            problems[timing_key] = Registration(vol, case.targets["independent"], views,
                                                RegistrationOptions(levels=config["levels"]), glctx)
        timings = _gradient_timings(problems[timing_key], truth.with_x(starts.x[len(starts.x) // 2]),
                                    config["timing_repeats"])
    finally:
        for p in problems.values():
            p.release()
    records = case.rows + records
    records += summarize(records, label, f"{views[0].width}x{views[0].height}", timings)
    return records


#: registration variants: method -> gradient mode. "AD" is the thesis's (the adjoint with
#: central-difference volume gradients); "AD trilinear" differentiates the trilinear
#: interpolation exactly; "NA" is central differences of E.
#: "TAN trilinear" is the same gradient as "AD trilinear" by the tangent pass (forward mode fused with
#: the DRR, texels by textureGather; docs/drr.md "Tangent mode").
REGISTRATION_METHODS = {"AD": "central", "AD trilinear": "trilinear", "TAN trilinear": "tangent-gather",
                        "NA": "numeric"}


def _table_51(mine: list, label: str, targets: str, method: str) -> dict:
    """The Table 5.1 row of one (targets, method)'s runs."""
    initial = np.array([r["initial_mtre_mm"] for r in mine])
    final = np.array([r["final_mtre_mm"] for r in mine])
    ok = final < SUCCESS_MTRE_MM
    near = initial <= 10.0
    return {"section": "Table 5.1", "dataset": label, "targets": targets, "method": method, "registrations": len(mine),
            "mtre_success_mm": float(final[ok].mean()) if ok.any() else None,
            "median_final_mtre_mm": float(np.median(final)),
            "success_percent": 100.0 * float(ok.mean()), "capture_range_mm": capture_range(initial, final),
            "within_10mm_below_1mm_percent": 100.0 * float((final[near] < 1.0).mean()) if near.any() else None}


def summarize(records: list, label: str, xray_size: str, timings: dict) -> list:
    """The Table 5.1–5.3 twins, the inverse-crime comparison and the peer row from the per-run records and the
    gradient timings (Tables 5.2–5.3 on the independent targets)."""
    out = []
    runs = [r for r in records if r.get("section") == "run"]
    t51 = {}
    for targets, method in runs_of():
        mine = [r for r in runs if r["targets"] == targets and r["method"] == method]
        if mine:
            t51[targets, method] = _table_51(mine, label, targets, method)
    out += list(t51.values())
    projector = next((r["projector"] for r in runs if r["targets"] == "independent"), None)
    for method in INVERSE_CRIME_METHODS:
        crime, independent = t51.get(("inverse crime", method)), t51.get(("independent", method))
        if crime and independent:
            out.append({"section": "inverse crime", "dataset": label, "method": method, "projector": projector,
                        "mtre_inverse_crime_mm": crime["mtre_success_mm"],
                        "mtre_independent_mm": independent["mtre_success_mm"],
                        "median_inverse_crime_mm": crime["median_final_mtre_mm"],
                        "median_independent_mm": independent["median_final_mtre_mm"],
                        "success_inverse_crime_percent": crime["success_percent"],
                        "success_independent_percent": independent["success_percent"]})
    t52 = {}
    for method in REGISTRATION_METHODS:
        mine = [r for r in runs if r["targets"] == "independent" and r["method"] == method]
        if not mine:
            continue
        t52[method] = {"section": "Table 5.2", "dataset": label, "xray_size": xray_size, "method": method,
                       "gradient_s": float(np.mean([r["evaluation_time_s"] for r in mine])),
                       "registration_s": float(np.mean([r["time_s"] for r in mine])),
                       "evaluations": float(np.mean([r["evaluations"] for r in mine]))}
    if "AD" in t52:
        t52["AD"]["ad_over_f"] = timings["AD central"] / timings["f"]
    if "AD" in t52 and "NA" in t52:
        t52["NA/AD"] = {"section": "Table 5.2", "dataset": label, "xray_size": xray_size, "method": "NA/AD",
                        "gradient_s": t52["NA"]["gradient_s"] / t52["AD"]["gradient_s"],
                        "registration_s": t52["NA"]["registration_s"] / t52["AD"]["registration_s"],
                        "evaluations": t52["NA"]["evaluations"] / t52["AD"]["evaluations"]}
    out += list(t52.values())
    for method in ("NA", "AD central", "AD precomputed", "AD trilinear", "TAN trilinear", "f"):
        out.append({"section": "Table 5.3", "dataset": label, "method": method, "time_s": timings[method],
                    "relative_to_f": timings[method] / timings["f"]})
    missing = [m for m in ("torch", "diffdrr") if importlib.util.find_spec(m) is None]
    out.append({"section": "peer", "peer": "DiffDRR autograd + nlopt L-BFGS", "status": "n.p.",
                "reason": f"{' and '.join(missing)} not installed" if missing else "peer run not implemented"})
    return out


def run(quick=False, full=False, backend=None, json_path=None, cluster=None, quiet=False):
    """The study of ``config_for(quick, full)``; its registrations on ``cluster`` (a
    :class:`glvol.batch.cluster.ClusterSpec`) when given, else in this process."""
    glctx = shared_context(backend)
    glctx.make_current()
    config = config_for(quick, full)
    base = Path(json_path) if json_path else Path("results") / "registration.json"
    runs_path = base.with_name(base.stem + ".runs.jsonl")
    print(f"glvol bench registration: {config['label']}, runs appended to {runs_path}", file=sys.stderr)
    if cluster is None:
        return experiment(config, glctx, runs_path, progress=not quiet, backend=backend), COLUMNS
    from dataclasses import replace

    from ..batch.cluster import open_cluster

    with open_cluster(replace(cluster, backend=cluster.backend or backend)) as opened:
        print(f"glvol bench registration: {opened.description}", file=sys.stderr)
        return experiment(config, glctx, runs_path, progress=not quiet, cluster=opened, backend=backend), COLUMNS


def plot(records: list, out_dir) -> list:
    """Scatter of initial vs final mTRE and the success curve per (targets, method) (Figures 5.3–5.4) as PNG."""
    plt = pyplot("registration")
    if plt is None:
        return []
    runs = [r for r in records if r.get("section") == "run"]
    columns = [(t, m) for t, m in runs_of() if any(r["targets"] == t and r["method"] == m for r in runs)]
    if not columns:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, len(columns), figsize=(5 * len(columns), 7), squeeze=False)
    for col, (targets, method) in enumerate(columns):
        mine = [r for r in runs if r["targets"] == targets and r["method"] == method]
        a = np.array([r["initial_mtre_mm"] for r in mine])
        b = np.array([r["final_mtre_mm"] for r in mine])
        ok = b < SUCCESS_MTRE_MM
        ax = axes[0, col]
        ax.scatter(a[ok], b[ok], s=12, c="tab:green", label="success")
        ax.scatter(a[~ok], b[~ok], s=12, c="tab:red", label="failure")
        ax.axhline(SUCCESS_MTRE_MM, color="grey", lw=0.8, ls="--")
        ax.set(yscale="log", xlabel="initial mTRE (mm)", ylabel="final mTRE (mm)",
               title=f"{method}, {targets} targets: {100.0 * ok.mean():.0f} % success")
        ax.legend(loc="upper left")
        order = np.argsort(a)
        curve = 100.0 * np.cumsum(ok[order]) / np.arange(1, a.size + 1)
        ax = axes[1, col]
        ax.plot(a[order], curve, "-", color="tab:blue")
        ax.axhline(90.0, color="grey", lw=0.8, ls="--")
        cr = capture_range(a, b)
        ax.axvline(cr, color="tab:orange", lw=0.8, label=f"capture range {cr:.1f} mm")
        ax.set(xlabel="initial mTRE upper bound x (mm)", ylabel="success within [0, x] (%)", ylim=(0, 105))
        ax.legend(loc="lower left")
    fig.suptitle(runs[0]["dataset"])
    fig.tight_layout()
    path = out_dir / "registration_scatter.png"
    save_figure(fig, path)
    return [path]
