"""Path-safety volumes split by output chunks as batch tasks (issue 18; thesis 6.3, Algorithm 4).

Algorithm 4 computes every output voxel x₁ independently of the others (its rays start on the
target's surface elements and end at x₁), so the ROI voxels of a case's output grid split into
chunks that workers compute apart: a task (:func:`chunk_sums`) takes one chunk — a contiguous run of
ROI voxels in brick order (:func:`brick_order`: a slab of 4³ bricks) — and returns the AccessSums of
its voxels by :meth:`glvol.access.gpu.PathSafetyKernel.list_sums` (the kernel in voxel-list mode).
The client puts the sums back on the grid and finishes the values in float64 as
:func:`glvol.access.gpu.path_safety` does (:func:`glvol.access.gpu.finished`).

**Bit for bit.** A voxel's sums are the same float32 additions, element after element, whatever the
mode (grid or list), the dispatch ranges (tests/test_access_gpu.py) or the process, so the chunked
volume equals the one-process volume to the bit (tested on a 2-worker ``LocalCluster``).

**Workers.** The case travels to each worker once (``run_tasks``' ``shared``); each worker keeps one
:class:`~glvol.access.gpu.PathSafetyKernel` (the case's textures and element buffer) under the case's
content hash (:func:`case_digest`, :func:`glvol.batch.worker.scene_resource`). In this process
(no cluster) the kernel is released after the run.

**Failures.** A volume with holes is no result: a chunk that fails (with the batch's report of its
input and worker) makes :func:`path_safety_tasks` raise :class:`glvol.errors.AccessError` after the
other chunks; Ctrl-C cancels the pending chunks and raises KeyboardInterrupt.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import AccessError
from .store import task_key

#: Chunks per worker when the count is not given (several, so that a fast worker takes more).
CHUNKS_PER_WORKER = 4


@dataclass(frozen=True)
class ChunkTask:
    """One output chunk of a case: ``voxels`` (C-order flat indices of ROI voxels of the case's grid)."""

    case_key: str
    number: int
    voxels: np.ndarray
    kinds: tuple
    skip_empty: bool = False
    backend: str | None = None
    chunk_seconds: float = 0.25  # the kernel's dispatch length (glvol.access.chunks.CHUNK_SECONDS)

    def describe(self) -> dict:
        return {"chunk": self.number, "voxels": int(len(self.voxels)),
                "first_voxel": int(self.voxels[0]) if len(self.voxels) else None,
                "last_voxel": int(self.voxels[-1]) if len(self.voxels) else None}


def case_digest(case) -> str:
    """SHA-256 of everything of an :class:`~glvol.access.AccessCase` the kernel reads (the workers' cache key)."""
    target, blocking, grid = case.target, case.blocking, case.grid
    return task_key("access-case", {
        "b": blocking.b, "blocking_world_from_voxel": blocking.world_from_voxel,
        "occupancy": target.occupancy, "target_world_from_voxel": target.world_from_voxel, "level": target.level,
        "elements": np.ascontiguousarray(target.surface.packed()),
        "grid_shape": list(grid.shape), "grid_world_from_voxel": grid.world_from_voxel,
        "roi_centre": grid.centre_world, "roi_radius": grid.radius_mm,
        "step": case.step_mm, "epsilon": case.svv_epsilon, "clear_target": case.clear_target})


#: Side of the voxel bricks the chunks list their voxels by: 4³ = 64 = one work group of the list mode.
BRICK = 4


def brick_order(shape, flat: np.ndarray) -> np.ndarray:
    """C-order flat voxel indices sorted by :data:`BRICK`³ bricks (bricks in C order, then C order inside), so
    that each work group of the voxel-list kernel holds one compact brick, as the grid mode's 8³ groups do:
    neighbouring rays (coherent loops on SIMD lanes, tighter loop-limit caps). Measured on the 31³ chest-CT liver
    case, SVV, in this process on llvmpipe (docs/scale.md): C order 2,909 dispatches and 15.1 s in the kernel,
    bricks 2,797 and 10.4 s (the grid mode: 406 and 8.3 s)."""
    ijk = np.stack(np.unravel_index(flat, shape))
    brick, inner = ijk // BRICK, ijk % BRICK
    return flat[np.lexsort((inner[2], inner[1], inner[0], brick[2], brick[1], brick[0]))]


def output_chunks(case, count: int) -> list:
    """The kernel's ROI voxels of ``case.grid`` in :func:`brick_order`, cut into ``count`` contiguous runs of
    nearly equal size (slabs of bricks; fewer runs when the ROI has fewer voxels)."""
    from ..access.gpu import _gpu_roi

    count = validation.integer(count, "output chunks", lo=1)
    roi = brick_order(case.grid.shape, np.flatnonzero(_gpu_roi(case.grid).reshape(-1)))
    return [piece for piece in np.array_split(roi, min(count, max(1, len(roi)))) if len(piece)]


def chunk_sums(case, task: ChunkTask) -> dict:
    """The AccessSums of one output chunk (a batch task; pure in ``case`` and ``task``), float64 per field."""
    from .worker import run_gl

    return run_gl(_chunk_sums, case, task)


def _chunk_sums(case, task: ChunkTask) -> dict:
    from ..access.gpu import PathSafetyKernel, RunStats
    from .worker import gl_context, gl_lock, scene_resource

    stats = RunStats()
    with gl_lock():
        kernel = scene_resource(("access", task.case_key, task.backend),
                                lambda: PathSafetyKernel(case, gl_context(task.backend)))
        rate = (task.kinds, task.skip_empty)  # the rate this worker measured in its earlier chunks: no new probe
        known = getattr(kernel, "_task_rates", {}).get(rate)
        sums = kernel.list_sums(case.grid, task.voxels, list(task.kinds), progress=False,
                                skip_empty=task.skip_empty, stats=stats, chunk_seconds=task.chunk_seconds,
                                seconds_per_sample=known)
        if np.isfinite(stats.seconds_per_sample) and stats.seconds_per_sample > 0:
            kernel._task_rates = {**getattr(kernel, "_task_rates", {}), rate: stats.seconds_per_sample}
    return {"sums": sums, "stats": stats}


def path_safety_tasks(case, kinds=None, *, cluster=None, chunks: int = None, skip_empty: bool = False,
                      backend: str = None, progress: str = "auto", stats=None, chunk_seconds: float = None) -> dict:
    """:func:`glvol.access.gpu.path_safety` with the output voxels split into chunks run as batch tasks.

    Parameters
    ----------
    case : AccessCase
    kinds : str or sequence of str, optional
        Default all four.
    cluster : glvol.batch.cluster.Cluster, optional
        Where the chunks run (None: in this process, one after the other).
    chunks : int, optional
        Output chunks (tasks); default :data:`CHUNKS_PER_WORKER` per worker.
    skip_empty : bool
        Empty-space skipping in the kernel (the same sums, glvol.access.gpu).
    backend : str, optional
        The workers' GL backend.
    progress : {"auto", "bar", "lines", "quiet"}
        :class:`glvol.batch.progress.Progress` of the chunks.
    stats : glvol.access.gpu.RunStats, optional
        Gets the dispatches of every chunk: their count, their summed time (over all workers) and ray
        samples, and the rate last measured.
    chunk_seconds : float, optional
        Target duration of one GPU dispatch within a task (default glvol.access.chunks.CHUNK_SECONDS).

    Returns
    -------
    dict str -> PathSafety
        Equal, to the bit, to ``glvol.access.gpu.path_safety(case, kinds)``.
    """
    from ..access.case import AccessCase
    from ..access.gpu import finished
    from ..access.kinds import kinds_of
    from ..gl import layout
    from .engine import run_tasks
    from .progress import Progress
    from .worker import release_scenes

    validation.instance(case, "case", AccessCase, "build one with glvol.access.prepare")
    names = tuple(k.name for k in kinds_of(kinds))
    workers = getattr(cluster, "workers", 1) if getattr(cluster, "client", None) is not None else 1
    count = CHUNKS_PER_WORKER * workers if chunks is None else validation.integer(chunks, "output chunks", lo=1)
    key = case_digest(case)
    from ..access.chunks import CHUNK_SECONDS

    seconds = CHUNK_SECONDS if chunk_seconds is None else validation.number(chunk_seconds, "chunk seconds", lo=0.0,
                                                                            lo_open=True, unit="s")
    tasks = [ChunkTask(key, i, voxels, names, bool(skip_empty), backend, seconds)
             for i, voxels in enumerate(output_chunks(case, count))]
    sums = {name: np.zeros(case.grid.shape) for name in layout.ACCESS_SUMS.names}
    flat = {name: array.reshape(-1) for name, array in sums.items()}

    def keep(task, result):
        for name in flat:
            flat[name][task.voxels] = result["sums"][name]
        if stats is not None:
            done = result["stats"]
            stats.chunks += done.chunks
            stats.seconds += done.seconds
            stats.samples += done.samples
            stats.seconds_per_sample = done.seconds_per_sample

    try:
        with Progress(len(tasks), "glvol access path-safety", progress, unit="chunks") as bar:
            batch = run_tasks(chunk_sums, tasks, cluster=cluster, shared=(case,), describe=ChunkTask.describe,
                              on_result=keep, progress=bar)
    finally:
        if getattr(cluster, "client", None) is None:  # this process: do not keep the case's textures
            release_scenes(lambda k: k[:2] == ("access", key))
    if batch.interrupted:
        raise KeyboardInterrupt
    if batch.failures:
        raise AccessError(f"path safety: {len(batch.failures)} of {len(tasks)} output chunks failed, the first: "
                          f"{batch.failures[0].line()}")
    return finished(sums, list(names), case.grid.in_roi(), case.grid)


def cluster_compute(workers: int, method: str, run: dict, backend: str = None):
    """``glvol access path-safety --workers N``: a ``compute(case, kinds)`` that runs the brute force's output
    chunks on N local Dask workers (0: as tasks in this process), with ``run``'s ``chunk_seconds``,
    ``progress`` (None/True/False) and ``stats``. A cluster is started for each call (with ``--phases`` the
    command runs each phase as one task instead: glvol.batch.respiration_tasks)."""
    from .cluster import ClusterSpec, note, open_cluster

    if method != "brute":
        raise validation.ValidationError(f"--workers splits the brute force's output chunks; --method {method} runs "
                                         "in this process only (leave out --workers)")
    spec = ClusterSpec(workers=validation.integer(workers, "workers", lo=0), backend=backend)
    mode = {None: "auto", True: "bar", False: "quiet"}[run.get("progress")]

    def compute(case, kinds):
        with open_cluster(spec) as cluster:
            note(f"path safety: {cluster.description}", quiet=mode == "quiet")
            return path_safety_tasks(case, kinds, cluster=cluster, backend=backend, progress=mode,
                                     stats=run.get("stats"), chunk_seconds=run.get("chunk_seconds"))

    return compute
