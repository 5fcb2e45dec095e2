"""Where a batch runs: in this process, on a local Dask cluster (the default) or on a remote one.

:func:`open_cluster` gives a :class:`Cluster` whose ``client`` is a ``distributed.Client`` (None when
the batch runs in this process); the tasks and their code are the same in every case.

* **local** (``workers`` > 0, no scheduler): a ``distributed.LocalCluster`` of worker *processes*,
  one Dask thread each (a GL context is current on one thread), started with ``LP_NUM_THREADS`` from
  :func:`local_layout` in their environment.
* **remote** (``scheduler="tcp://HOST:PORT"`` or ``scheduler_file=PATH``): the workers are someone
  else's; :class:`glvol.batch.plugin.GLWorkerPlugin` sets ``LP_NUM_THREADS`` on each by the same rule from its host's
  cores and the workers on that host, before the worker's first task creates its context. The
  output folders of a batch must be on storage every worker sees (a shared file system).
* **in-process** (``workers=0``): no Dask at all; the tasks run one after the other here.

The CPU rule (llvmpipe, docs/scale.md): W worker processes on a host of C cores get
``LP_NUM_THREADS = max(1, C // W)`` each, so W × threads ≤ C whenever W ≤ C; the default is
W = C (one llvmpipe thread per worker: many small DRRs are faster as independent processes than as
threads of one, whose Python, upload and read-back are serial). W > C is allowed and reported as
oversubscribed. A worker on a GPU node ignores ``LP_NUM_THREADS``.
"""
from __future__ import annotations

import logging
import os
import socket
import sys
from dataclasses import dataclass

from .. import validation
from ..errors import GlvolError
from .worker import GPUS_ENV, LP_THREADS_ENV

#: Dask config of the clusters :func:`open_cluster` starts (no dashboard: it needs bokeh and a free port).
_LOCAL_KWARGS = dict(threads_per_worker=1, processes=True, dashboard_address=":0", worker_dashboard_address=None,
                     scheduler_kwargs={"dashboard": False}, host="127.0.0.1", silence_logs=logging.ERROR)


class ClusterError(GlvolError):
    """A Dask cluster could not be started or reached."""


def cpu_cores() -> int:
    """Cores this process may run on (its affinity mask, not the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def local_layout(workers: int | None = None, cores: int | None = None) -> dict:
    """Worker processes and llvmpipe threads per worker on a CPU-only host (module docstring, the rule).

    Returns
    -------
    dict
        ``workers``, ``lp_threads`` (``LP_NUM_THREADS`` of each), ``cores``, ``oversubscribed`` (bool).
    """
    cores = cpu_cores() if cores is None else validation.integer(cores, "cores", lo=1)
    workers = cores if workers is None else validation.integer(workers, "workers", lo=1)
    return {"workers": workers, "lp_threads": max(1, cores // workers), "cores": cores,
            "oversubscribed": workers > cores}


@dataclass(frozen=True)
class ClusterSpec:
    """How to run a batch.

    Parameters
    ----------
    workers : int, optional
        Local worker processes; None = :func:`local_layout`'s default (one per core), 0 = in this process.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``): use its workers.
    scheduler_file : str, optional
        A Dask scheduler file (``dask scheduler --scheduler-file PATH``): use its scheduler's workers.
    backend : str, optional
        GL backend of the workers (``auto``, ``egl``, ``osmesa``; default GLVOL_BACKEND or auto).
    gpus_per_node : int, optional
        EGL devices per node: worker slot i renders on device i mod G (:func:`glvol.batch.worker.assign_device`);
        default automatic (the node's hardware EGL devices when there are two or more, else EGL's default).
    """

    workers: int | None = None
    scheduler: str | None = None
    scheduler_file: str | None = None
    backend: str | None = None
    gpus_per_node: int | None = None

    def __post_init__(self):
        if self.gpus_per_node is not None:
            validation.integer(self.gpus_per_node, "gpus per node", lo=1)
        if self.scheduler is not None and self.scheduler_file is not None:
            raise ClusterError("give one of --scheduler and --scheduler-file, not both")
        if self.workers is not None:
            validation.integer(self.workers, "workers", lo=0)
            if self.remote:
                raise ClusterError("--workers starts a local cluster; with --scheduler or --scheduler-file the "
                                   "remote cluster's workers are used")

    @property
    def remote(self) -> bool:
        return self.scheduler is not None or self.scheduler_file is not None

    @property
    def in_process(self) -> bool:
        return self.workers == 0 and not self.remote


def _host_of_worker() -> tuple:
    return socket.gethostname(), cpu_cores()


class Cluster:
    """An open cluster (:func:`open_cluster`): ``client`` (None in-process), ``description``, ``workers``."""

    def __init__(self, spec: ClusterSpec):
        self.spec, self.client, self._local = spec, None, None
        self.workers, self.description, self.layout = 1, "this process", None
        if spec.in_process:
            return
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise ClusterError(f"Dask distributed is not installed ({exc}); pip install 'dask[distributed]', or run "
                               "in this process with --workers 0") from None
        try:
            if spec.remote:
                self.client = (Client(spec.scheduler, timeout="30s") if spec.scheduler is not None
                               else Client(scheduler_file=spec.scheduler_file, timeout="30s"))
                hosts = self.client.run(_host_of_worker)
                per_host: dict = {}
                for host, _ in hosts.values():
                    per_host[host] = per_host.get(host, 0) + 1
                cores = {host: c for host, c in hosts.values()}
                threads = {h: local_layout(per_host[h], cores[h])["lp_threads"] for h in per_host}
                from .plugin import GLWorkerPlugin

                self.client.register_plugin(GLWorkerPlugin(threads, per_host, spec.gpus_per_node))
                self.workers = len(hosts)
                where = spec.scheduler or spec.scheduler_file
                self.description = (f"Dask cluster at {where}: {self.workers} workers on {len(per_host)} hosts, "
                                    f"LP_NUM_THREADS {sorted(set(threads.values()))} where unset")
            else:
                self.layout = local_layout(spec.workers)
                env = {LP_THREADS_ENV: str(self.layout["lp_threads"])}
                if spec.backend:
                    env["GLVOL_BACKEND"] = spec.backend
                if spec.gpus_per_node is not None:
                    env[GPUS_ENV] = str(spec.gpus_per_node)
                self._local = LocalCluster(n_workers=self.layout["workers"], env=env, **_LOCAL_KWARGS)
                self.client = Client(self._local)
                self.workers = self.layout["workers"]
                over = " (oversubscribed: more workers than cores)" if self.layout["oversubscribed"] else ""
                self.description = (f"local Dask cluster: {self.workers} worker processes x 1 thread, "
                                    f"LP_NUM_THREADS={self.layout['lp_threads']}, {self.layout['cores']} cores{over}")
        except (OSError, TimeoutError) as exc:
            self.close()
            raise ClusterError(f"cannot reach the Dask scheduler {spec.scheduler or spec.scheduler_file}: {exc}") from None
        except RuntimeError as exc:
            self.close()
            raise ClusterError(f"the Dask cluster did not start: {validation.one_line(str(exc)) or type(exc).__name__}") \
                from None

    def worker_info(self) -> list:
        """:func:`glvol.batch.worker.worker_info` of every worker (creates their GL contexts: a worker without
        OpenGL fails here, before the batch)."""
        from .worker import worker_info

        if self.client is None:
            return [worker_info(self.spec.backend)]
        return list(self.client.run(worker_info, self.spec.backend).values())

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._local is not None:
            self._local.close()
            self._local = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_cluster(spec: ClusterSpec | None = None) -> Cluster:
    """Start or connect to the cluster of ``spec`` (default: a local cluster of one worker per core)."""
    spec = ClusterSpec() if spec is None else validation.instance(spec, "cluster spec", ClusterSpec)
    return Cluster(spec)


def note(text: str, quiet: bool = False) -> None:
    """A ``glvol:`` status line on stderr (not with ``quiet``)."""
    if not quiet:
        print(f"glvol: {text}", file=sys.stderr, flush=True)
