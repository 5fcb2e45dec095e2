"""Respiration phases as batch tasks (issue 18; thesis 6.5.1: path safety that holds in every breathing phase).

:func:`glvol.access.respiration.path_safety_breathing` computes the phases one after the other; each phase is
independent of the others until they are combined (warped back and the worst value kept), so here each phase is
one task (:func:`phase_path_safety`): it prepares its phase's case on the worker
(:func:`glvol.access.respiration.phase_case`, from the plan the client made with the reference case,
:func:`~glvol.access.respiration.phase_plan`) and runs the GPU brute force
(:func:`glvol.access.gpu.path_safety`) on the worker's GL context. The client puts the results in phase order and
combines them with :func:`glvol.access.respiration.combine`, as in one process.

**Bit for bit.** A phase's case is built by the same function from the same inputs in either place, and the
kernel's sums are the same float32 additions in any process, so the combined volumes equal the one-process
ones to the bit (tested on a 2-worker ``LocalCluster``).

**Workers.** The target, the blockers and the plan travel to each worker once (``run_tasks``' ``shared``); the
reference case (phase 0, prepared on the client for the plan) travels in its task. Each phase's case differs
(warped blockers and target), so nothing GPU-side is kept between tasks.

**Failures.** Breathing volumes with a phase missing are no result: a phase that fails (with the batch's report
of its phase and worker) makes :func:`path_safety_breathing_tasks` raise :class:`glvol.errors.AccessError` after
the other phases; Ctrl-C cancels the pending ones and raises KeyboardInterrupt.
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import validation
from ..errors import AccessError


@dataclass(frozen=True)
class PhaseTask:
    """Phase ``phase`` of a breathing cycle; ``case``: the reference case for phase 0 (None: prepared by the task)."""

    phase: int
    kinds: tuple
    case: object = None
    backend: str | None = None
    chunk_seconds: float = 0.25

    def describe(self) -> dict:
        return {"phase": self.phase, "kinds": list(self.kinds)}


def phase_path_safety(target, blockers, breathing, plan: dict, task: PhaseTask) -> dict:
    """One phase's path safety (a batch task; pure in its arguments): {"results": kind -> PathSafety, "stats"}."""
    from ..access.respiration import phase_case
    from .worker import run_gl

    case = task.case if task.case is not None else phase_case(target, blockers, breathing, task.phase, plan)
    return run_gl(_path_safety, case, task)


def _path_safety(case, task: PhaseTask) -> dict:
    from ..access.gpu import RunStats, path_safety
    from .worker import gl_context, gl_lock

    stats = RunStats()
    with gl_lock():
        results = path_safety(case, list(task.kinds), glctx=gl_context(task.backend), chunk_seconds=task.chunk_seconds,
                              progress=False, stats=stats)
    return {"results": results, "stats": stats}


def path_safety_breathing_tasks(target, blockers, breathing=None, kinds=None, *, cluster=None, backend: str = None,
                                progress: str = "auto", stats=None, chunk_seconds: float = None,
                                **prepare_options) -> tuple:
    """:func:`glvol.access.respiration.path_safety_breathing` (the GPU brute force per phase) with each phase a
    batch task.

    Parameters
    ----------
    target, blockers, breathing, kinds, **prepare_options
        As :func:`~glvol.access.respiration.path_safety_breathing`.
    cluster : glvol.batch.cluster.Cluster, optional
        Where the phases run (None or an in-process cluster: here, one after the other).
    backend : str, optional
        The workers' GL backend.
    progress : {"auto", "bar", "lines", "quiet"}
        :class:`glvol.batch.progress.Progress` of the phases.
    stats : glvol.access.gpu.RunStats, optional
        Gets the dispatches of every phase (count, summed time over all workers, samples, the last rate).
    chunk_seconds : float, optional
        Target duration of one GPU dispatch (default glvol.access.chunks.CHUNK_SECONDS).

    Returns
    -------
    combined, per_phase
        Equal, to the bit, to ``path_safety_breathing(target, blockers, breathing, kinds, **prepare_options)``.
    """
    from ..access.chunks import CHUNK_SECONDS
    from ..access.kinds import kinds_of
    from ..access.respiration import Breathing, combine, phase_plan
    from .engine import run_tasks
    from .progress import Progress

    if breathing is None:
        breathing = Breathing(target.centroid_world)
    validation.instance(breathing, "breathing", Breathing, "e.g. Breathing(target.centroid_world)")
    names = tuple(k.name for k in kinds_of(kinds))
    seconds = CHUNK_SECONDS if chunk_seconds is None else validation.number(chunk_seconds, "chunk seconds", lo=0.0,
                                                                            lo_open=True, unit="s")
    reference, plan = phase_plan(target, blockers, breathing, **prepare_options)
    tasks = [PhaseTask(k, names, reference if k == 0 else None, backend, seconds) for k in range(breathing.phases)]
    done = {}

    def keep(task, result):
        done[task.phase] = result["results"]
        if stats is not None:
            part = result["stats"]
            stats.chunks += part.chunks
            stats.seconds += part.seconds
            stats.samples += part.samples
            stats.seconds_per_sample = part.seconds_per_sample

    with Progress(len(tasks), "glvol access path-safety: phases", progress, unit="phases") as bar:
        batch = run_tasks(phase_path_safety, tasks, cluster=cluster, shared=(target, list(blockers), breathing, plan),
                          describe=PhaseTask.describe, on_result=keep, progress=bar)
    if batch.interrupted:
        raise KeyboardInterrupt
    if batch.failures:
        raise AccessError(f"path safety over breathing: {len(batch.failures)} of {len(tasks)} phases failed, the "
                          f"first: {batch.failures[0].line()}")
    per_phase = [done[k] for k in range(breathing.phases)]
    return combine(per_phase, breathing), per_phase
