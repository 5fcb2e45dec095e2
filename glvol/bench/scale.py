"""``glvol bench scale``: batch throughput on 1 process, 1 and 2 local Dask workers (docs/scale.md).

For each setup — "1 process" (no Dask: the tasks run in this process, llvmpipe with its default
threads), "1 worker" and "2 workers" (a ``LocalCluster`` of worker processes, ``LP_NUM_THREADS``
by the rule of :func:`glvol.batch.cluster.local_layout`):

* **DRRs per second**: :func:`glvol.batch.write_dataset` of the chest CT (the pelvis phantom when it
  is not installed) into a fresh folder — rendering, noise and the shard files, as ``glvol drr
  dataset`` does it — after one warm-up batch that uploads the CT and compiles the kernel on every
  worker; median of ``repeats`` batches, each timed from its first task on (sending the CT to the
  workers, which every batch repeats and a long batch pays once, is ``ct_to_workers_s``). Per
  worker: the setup's rate / its workers.
* **Task overhead**: (batch wall time × workers − Σ the tasks' own time) / tasks, the time a task
  costs beyond its work (scheduling, transfers, idle workers at the end of a batch); and the
  round trip of a no-op task (``noop_ms``: the batch time of 200 no-op tasks / 200), the
  scheduler's own cost per task.
* **Registrations per minute**: the starts of the tiny registration study
  (:func:`glvol.bench.registration.tiny_config`: pelvis 24³, 16² views; AD trilinear on the independent
  targets) as tasks (:func:`glvol.bench.registration.register_start`), after one warm-up start per worker
  (its kernels compile); one timed batch.

Sizes: ``--quick`` CT /(4, 4, 2), 64² DRRs, 24 per batch in shards of 4, 2 repeats, 4 registrations;
default CT /(2, 2, 1) at 128² (the ``glvol drr dataset`` run of docs/scale.md), 128 DRRs per batch in
shards of 16, 3 repeats, 16 registrations (2 bins × 8 starts); ``--full`` 512 DRRs in shards of 32,
5 repeats, 64 registrations.
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from .report import pyplot, save_figure

COLUMNS = {
    "throughput": [("setup", "setup"), ("workers", "workers"), ("lp_threads", "LP_NUM_THREADS"),
                   ("drr_per_s", "DRRs/s"), ("drr_per_s_per_worker", "DRRs/s per worker"),
                   ("speedup", "vs 1 process"), ("task_overhead_ms", "overhead ms/task"), ("noop_ms", "no-op ms/task"),
                   ("ct_to_workers_s", "CT to workers s"),
                   ("registrations_per_min", "registrations/min"), ("cluster_start_s", "start s")],
    "case": [("ct", "CT"), ("detector", "detector"), ("drrs_per_batch", "DRRs/batch"), ("shard_size", "shard"),
             ("repeats", "repeats"), ("registrations", "registrations/run"), ("cores", "cores"),
             ("load_average", "load average (1, 5, 15 min)")],
}

#: (label, workers): workers 0 = this process, no Dask.
SETUPS = (("1 process", 0), ("1 worker", 1), ("2 workers", 2))
NOOP_TASKS = 200


def config_for(quick: bool, full: bool) -> dict:
    if quick:
        return dict(downsample=(4, 4, 2), size=64, count=24, shard=4, repeats=2, per_bin=2)
    if full:
        return dict(downsample=(2, 2, 1), size=128, count=512, shard=32, repeats=5, per_bin=32)
    return dict(downsample=(2, 2, 1), size=128, count=128, shard=16, repeats=3, per_bin=8)


def _noop(i):
    return i


def _volume(config):
    from .. import datasets
    from ..drr import AttenuationVolume
    from ..phantoms import pelvis_ct

    if datasets.is_available("chest_ct"):
        vol = AttenuationVolume.from_hu(datasets.volume("chest_ct")).downsampled(config["downsample"])
        return vol, f"chest CT /{tuple(config['downsample'])} {vol.shape}"
    print(f"glvol bench scale: chest_ct is not installed ({datasets.install_command('chest_ct')}); using the pelvis "
          "phantom 128^3", file=sys.stderr)
    return AttenuationVolume.from_hu(pelvis_ct((128, 128, 128), 2.0)), "pelvis phantom 128^3"


def _drr_batches(volume, config, cluster, workers: int) -> dict:
    from ..batch import write_dataset

    def batch(count, folder):
        return write_dataset(volume, folder, count, size_px=config["size"], shard_size=config["shard"], photons=1e4,
                             seed=1, cluster=cluster, progress="quiet")

    with tempfile.TemporaryDirectory(prefix="glvol-scale-") as tmp:
        batch(config["shard"] * max(1, workers), Path(tmp) / "warm-up")  # every worker: CT upload, kernel compile
        rates, overheads, shared = [], [], []
        for r in range(config["repeats"]):
            report = batch(config["count"], Path(tmp) / f"run{r}")
            if report.failures:
                raise RuntimeError(f"glvol bench scale: {report.failures[0].line()}")
            tasks_s = report.elapsed_s - report.shared_s  # the CT is sent once per batch; a long batch pays it once
            rates.append(report.rendered / tasks_s)
            own = sum(t["render_s"] + t["write_s"] for t in report.results)
            overheads.append((tasks_s * max(1, workers) - own) / len(report.results))
            shared.append(report.shared_s)
    return {"drr_per_s": statistics.median(rates), "drr_per_s_runs": rates,
            "task_overhead_ms": 1e3 * statistics.median(overheads), "ct_to_workers_s": statistics.median(shared)}


def _noop_ms(cluster) -> float | None:
    from ..batch import run_tasks

    if cluster.client is None:
        return None
    times = []
    for _ in range(3):
        report = run_tasks(_noop, list(range(NOOP_TASKS)), cluster=cluster)
        times.append(report.elapsed_s / NOOP_TASKS)
    return 1e3 * statistics.median(times)


def _registration_study(glctx, config):
    """(Study, tasks) of the tiny registration study: its starts for AD trilinear on the independent targets."""
    from ..drr import sample_starts
    from ..drr.mtre import roi_centre, roi_points
    from . import registration

    study_config = dict(registration.tiny_config(), per_bin=config["per_bin"])
    case = registration.build_case(study_config, glctx)
    starts = sample_starts(case.truth, study_config["edges_mm"], study_config["per_bin"], study_config["seed"],
                           points=roi_points(roi_centre(case.volume)))
    study = registration.Study(case, study_config["levels"], study_config["ct_sigma_mm"], "bench-scale")
    tasks = [registration.StartTask(f"bench-scale|{i}", "independent", "AD trilinear", i, int(starts.bin[i]),
                                    tuple(float(v) for v in x)) for i, x in enumerate(starts.x)]
    return study, tasks


def _registrations_per_min(study, tasks, cluster, workers: int) -> float:
    from ..batch import run_tasks
    from ..batch.worker import release_scenes
    from .registration import register_start

    run_tasks(register_start, tasks[:max(1, workers)], cluster=cluster, shared=(study,))  # warm-up: kernel compiles
    report = run_tasks(register_start, tasks, cluster=cluster, shared=(study,))
    if cluster.client is None:
        release_scenes(lambda key: key[0] == "registration")
    if report.failures:
        raise RuntimeError(f"glvol bench scale: {report.failures[0].line()}")
    return 60.0 * len(report.results) / report.elapsed_s


def run(quick=False, full=False, backend=None, json_path=None, quiet=False):
    from ..batch.cluster import ClusterSpec, cpu_cores, local_layout, open_cluster
    from ..batch.worker import LP_THREADS_ENV, gl_context
    from .report import machine

    config = config_for(quick, full)
    glctx = gl_context(backend)
    volume, label = _volume(config)
    study, tasks = _registration_study(glctx, config)
    records, base = [], None
    for name, workers in SETUPS:
        t0 = time.perf_counter()
        with open_cluster(ClusterSpec(workers=workers, backend=backend)) as cluster:
            start_s = time.perf_counter() - t0
            if not quiet:
                print(f"glvol bench scale: {name}: {cluster.description}", file=sys.stderr, flush=True)
            row = {"section": "throughput", "setup": name, "workers": max(1, workers),
                   "lp_threads": (os.environ.get(LP_THREADS_ENV, f"default ({cpu_cores()})") if workers == 0
                                  else local_layout(workers)["lp_threads"]),
                   "cluster_start_s": start_s if workers else None}
            row.update(_drr_batches(volume, config, cluster, workers))
            row["noop_ms"] = _noop_ms(cluster)
            row["registrations_per_min"] = _registrations_per_min(study, tasks, cluster, workers)
        row["drr_per_s_per_worker"] = row["drr_per_s"] / row["workers"]
        base = base or row["drr_per_s"]
        row["speedup"] = row["drr_per_s"] / base
        records.append(row)
        if not quiet:
            print(f"glvol bench scale: {name}: {row['drr_per_s']:.2f} DRRs/s, {row['registrations_per_min']:.1f} "
                  "registrations/min", file=sys.stderr, flush=True)
    n = config["size"]
    records.append({"section": "case", "ct": label, "detector": f"{n}x{n}", "drrs_per_batch": config["count"],
                    "shard_size": config["shard"], "repeats": config["repeats"], "registrations": len(tasks),
                    "cores": cpu_cores(), "load_average": tuple(round(v, 1) for v in machine()["load_average"] or ()),
                    "renderer": glctx.info.get("renderer")})
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """DRRs per second and registrations per minute per setup (bars), as ``scale.png``."""
    plt = pyplot("scale")
    if plt is None:
        return []
    rows = [r for r in records if r.get("section") == "throughput"]
    if not rows:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    names = [r["setup"] for r in rows]
    for ax, key, title in ((axes[0], "drr_per_s", "DRRs per second"),
                           (axes[1], "registrations_per_min", "registrations per minute")):
        ax.bar(names, [r[key] for r in rows], color=["tab:grey", "tab:blue", "tab:green"][:len(rows)])
        ax.set(title=title)
        if key == "drr_per_s":
            for i, r in enumerate(rows):
                runs = r["drr_per_s_runs"]
                ax.plot([i] * len(runs), runs, "k.", ms=4)
    case = next((r for r in records if r.get("section") == "case"), {})
    fig.suptitle(f"glvol bench scale: {case.get('ct', '')}, {case.get('detector', '')}, "
                 f"load {case.get('load_average', '')}", fontsize=9)
    fig.tight_layout()
    path = out_dir / "scale.png"
    save_figure(fig, path)
    return [path]
