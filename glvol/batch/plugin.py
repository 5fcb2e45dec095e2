"""The Dask worker plugin of glvol's batches: ``LP_NUM_THREADS`` before the worker's GL context exists."""
from __future__ import annotations

import logging
import os
import socket

from distributed import WorkerPlugin

from .worker import LP_THREADS_ENV


class GLWorkerPlugin(WorkerPlugin):
    """Sets ``LP_NUM_THREADS`` on every worker (also restarted ones) before its first task creates the
    GL context: ``threads_by_host[host]``, or the rule from the worker's cores when its host is not listed.
    A value already in the worker's environment (set by whoever started it) is kept."""

    name = "glvol-gl"

    def __init__(self, threads_by_host: dict, workers_by_host: dict):
        self.threads_by_host = dict(threads_by_host)
        self.workers_by_host = dict(workers_by_host)

    def setup(self, worker):
        from .worker import context_threads

        host = socket.gethostname()
        if host in self.threads_by_host:
            threads = self.threads_by_host[host]
        else:
            threads = _rule(self.workers_by_host.get(host, 1))
        os.environ.setdefault(LP_THREADS_ENV, str(threads))
        if context_threads() is not None and context_threads() != os.environ[LP_THREADS_ENV]:
            logging.getLogger("glvol.batch").warning("GL context already created with %s=%s", LP_THREADS_ENV,
                                                     context_threads())


def _rule(workers: int) -> int:
    from .cluster import local_layout

    return local_layout(workers)["lp_threads"]
