"""The Dask worker plugin of glvol's batches: ``LP_NUM_THREADS`` (and ``GLVOL_GPUS_PER_NODE``) before the worker's GL
context exists."""
from __future__ import annotations

import logging
import os
import socket

from distributed import WorkerPlugin

from .worker import GPUS_ENV, LP_THREADS_ENV


class GLWorkerPlugin(WorkerPlugin):
    """Sets ``LP_NUM_THREADS`` on every worker (also restarted ones) before its first task creates the
    GL context: ``threads_by_host[host]``, or the rule from the worker's cores when its host is not listed.
    A value already in the worker's environment (set by whoever started it) is kept."""

    name = "glvol-gl"

    def __init__(self, threads_by_host: dict, workers_by_host: dict, gpus_per_node: int | None = None):
        self.threads_by_host = dict(threads_by_host)
        self.workers_by_host = dict(workers_by_host)
        self.gpus_per_node = gpus_per_node  # --gpus-per-node: GLVOL_GPUS_PER_NODE where the worker has none

    def setup(self, worker):
        from .worker import context_threads

        host = socket.gethostname()
        if host in self.threads_by_host:
            threads = self.threads_by_host[host]
        else:
            threads = _rule(self.workers_by_host.get(host, 1))
        os.environ.setdefault(LP_THREADS_ENV, str(threads))
        if self.gpus_per_node is not None:
            os.environ.setdefault(GPUS_ENV, str(self.gpus_per_node))
        if context_threads() is not None and context_threads() != os.environ[LP_THREADS_ENV]:
            logging.getLogger("glvol.batch").warning("GL context already created with %s=%s", LP_THREADS_ENV,
                                                     context_threads())


def _rule(workers: int) -> int:
    from .cluster import local_layout

    return local_layout(workers)["lp_threads"]
