"""What a batch worker process owns: one headless GL context and the GPU resources of recent scenes.

A Dask worker (or the client process itself, when a batch runs in-process) calls
:func:`gl_context` in every task: the first call creates the context
(:func:`glvol.gl.context.shared_context`, EGL then OSMesa), later calls return it.
:func:`scene_resource` keeps the GPU objects built from a scene (a :class:`glvol.drr.gpu.DrrRenderer`
with its uploaded CT texture) under the scene's content hash, so the tasks of one scene upload
it once per worker; the least recently used is released beyond :data:`MAX_SCENES`.

No Dask import here: the same task code runs in a worker and in a plain process. In a Dask worker
every GL call goes through :func:`run_gl`, on one thread the process keeps for it: an EGL context
is current on one thread at a time, and a worker calls functions from its task thread and from its
event loop (``Client.run``). In a plain process :func:`run_gl` calls on the caller's thread, where
the process's other GL work (``shared_context``) already lives.

llvmpipe reads ``LP_NUM_THREADS`` when the context is created; :func:`gl_context` reports the value
it was created with (:func:`context_threads`) so a later change is not silently ignored.
"""
from __future__ import annotations

import os
import socket
import sys
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

#: GPU resources (scenes) a worker keeps at once; the least recently used beyond it are released.
MAX_SCENES = 2
#: Environment variable of llvmpipe's rasterizer/compute thread count (Mesa).
LP_THREADS_ENV = "LP_NUM_THREADS"

_lock = threading.RLock()  # a Dask worker with several threads would otherwise share one GL context unguarded
_resources: OrderedDict = OrderedDict()
_context_env: dict = {}
_gl_thread: list = []  # the ThreadPoolExecutor of one thread that runs a Dask worker's GL calls


def _in_dask_worker() -> bool:
    """This process runs a Dask worker (from any of its threads: a task's, or the event loop's for Client.run)."""
    worker = sys.modules.get("distributed.worker")
    return worker is not None and len(worker.Worker._instances) > 0


def run_gl(function, *args):
    """``function(*args)`` on the thread that owns this process's GL context (module docstring)."""
    if not _in_dask_worker():
        return function(*args)
    with _lock:
        if not _gl_thread:
            _gl_thread.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="glvol-gl"))
    return _gl_thread[0].submit(function, *args).result()


def gl_lock() -> threading.RLock:
    """The lock every task holds while it uses the process's GL context."""
    return _lock


def gl_context(backend: str | None = None):
    """This process's GL context for ``backend`` (created on the first call)."""
    from ..gl.context import shared_context

    with _lock:
        key = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
        if key not in _context_env:
            _context_env[key] = os.environ.get(LP_THREADS_ENV)
        glctx = shared_context(backend)
        glctx.make_current()
        return glctx


def context_threads(backend: str | None = None) -> str | None:
    """``LP_NUM_THREADS`` as it was when this process's context for ``backend`` was created (None: unset or
    no context yet)."""
    key = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
    return _context_env.get(key)


def scene_resource(key, make, release=None):
    """The resource cached under ``key``, made by ``make()`` on a miss.

    Parameters
    ----------
    key : hashable
        Names the scene and whatever else the resource depends on (a content hash, the backend, the step).
    make : callable
        ``() -> resource``; called with the GL lock held.
    release : callable, optional
        ``(resource) -> None`` when it is evicted; default ``resource.release()``.
    """
    with _lock:
        if key in _resources:
            _resources.move_to_end(key)
            return _resources[key][0]
        resource = make()
        _resources[key] = (resource, release)
        while len(_resources) > MAX_SCENES:
            _, (old, old_release) = _resources.popitem(last=False)
            (old_release or (lambda r: r.release()))(old)
        return resource


def cached_scenes() -> list:
    """Keys of the resources this process holds, least recently used first."""
    with _lock:
        return list(_resources)


def release_scenes(predicate=None) -> None:
    """Release the cached resources whose key satisfies ``predicate`` (default: all of them)."""
    with _lock:
        for key in [k for k in _resources if predicate is None or predicate(k)]:
            old, old_release = _resources.pop(key)
            (old_release or (lambda r: r.release()))(old)


def worker_info(backend: str | None = None) -> dict:
    """Host, process, llvmpipe threads and GL renderer of this process (creates its context)."""
    info = run_gl(lambda: gl_context(backend).info)
    return {"host": socket.gethostname(), "pid": os.getpid(), "cores": len(os.sched_getaffinity(0)),
            LP_THREADS_ENV: context_threads(backend), "backend": info.get("backend"),
            "renderer": info.get("renderer")}
