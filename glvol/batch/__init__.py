"""Batch work on Dask distributed: DRR training sets, registration studies (docs/scale.md).

* :mod:`~glvol.batch.cluster` — where a batch runs: :func:`open_cluster` (a local cluster by default,
  a remote scheduler, or this process), the worker-count / ``LP_NUM_THREADS`` rule.
* :mod:`~glvol.batch.worker` — what each worker process owns: one GL context, cached scene resources.
* :mod:`~glvol.batch.engine` — :func:`run_tasks`: pure tasks, failures reported, Ctrl-C keeps what is done.
* :mod:`~glvol.batch.store` — :func:`task_key`, the hash a result is stored under (reruns skip it).
* :mod:`~glvol.batch.progress` — :class:`Progress`: a bar on a terminal, lines elsewhere, or quiet.
* :mod:`~glvol.batch.drr_dataset` — ``glvol drr dataset``: :func:`write_dataset`, :func:`read_dataset`.
* :mod:`~glvol.batch.access_tasks`, :mod:`~glvol.batch.respiration_tasks` — path-safety chunks and breathing
  phases as tasks (``glvol access path-safety --workers N``).
* :mod:`~glvol.batch.gallery_tasks` — TF gallery thumbnails as tasks (``glvol gallery ... --workers N``).

Importing this package imports neither Dask nor OpenGL (reading a dataset needs only numpy).
"""
from .drr_dataset import (DatasetError, Detector, PoseDistribution, load_manifest, read_dataset, read_shards,
                          write_dataset)
from .engine import BatchReport, TaskFailure, run_tasks
from .progress import Progress
from .store import task_key

__all__ = ["write_dataset", "read_dataset", "read_shards", "load_manifest", "PoseDistribution", "Detector",
           "DatasetError", "run_tasks", "BatchReport", "TaskFailure", "Progress", "task_key", "open_cluster",
           "ClusterSpec"]


def __getattr__(name):  # the cluster module imports Dask: only when asked for
    if name in ("open_cluster", "ClusterSpec", "local_layout"):
        from . import cluster

        return getattr(cluster, name)
    raise AttributeError(f"module 'glvol.batch' has no attribute {name!r}")
