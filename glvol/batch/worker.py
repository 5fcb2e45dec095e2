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

GPU nodes (docs/scale.md, "GPU nodes"): a Dask worker's context is created on EGL device
:func:`assign_device` of its slot on the node (its Dask name's number: ``LocalCluster`` names workers
0 … W−1, ``dask worker --name N --nworkers G`` names them N-0 … N-(G−1)): with
``GLVOL_GPUS_PER_NODE`` = G (``--gpus-per-node``), device = slot mod G; without it, the slot modulo the
node's hardware EGL devices when there are two or more, else EGL's default device.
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
#: Environment variable of a worker's GPUs per node (``--gpus-per-node``; module docstring).
GPUS_ENV = "GLVOL_GPUS_PER_NODE"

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


def assign_device(slot, gpus_per_node, devices: list):
    """The EGL device index of the worker in ``slot`` of its node (module docstring), or None for EGL's default.

    Parameters
    ----------
    slot : int or None
        The worker's number on its node (None: unknown, the default device).
    gpus_per_node : int or None
        ``--gpus-per-node``; None: automatic, from ``devices``.
    devices : list of dict
        :func:`glvol.gl.context.egl_devices` of this process (``index``, ``software``).
    """
    if slot is None:
        return None
    if gpus_per_node is not None:
        return slot % gpus_per_node
    hardware = [d["index"] for d in devices if not d.get("software")]
    return hardware[slot % len(hardware)] if len(hardware) >= 2 else None


def worker_slot():
    """This Dask worker's number on its node from its name (``3`` or ``NAME-3``), or None (not a worker, or a
    name without a number)."""
    worker = sys.modules.get("distributed.worker")
    if worker is None or not worker.Worker._instances:
        return None
    name = next(iter(worker.Worker._instances)).name
    if isinstance(name, int):
        return name
    tail = str(name).rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else None


def worker_device():
    """The EGL device this process's batch context is created on (None: EGL's default; module docstring)."""
    from .. import validation
    from ..gl.context import egl_devices

    gpus = os.environ.get(GPUS_ENV)
    if gpus is not None:
        try:
            gpus = validation.integer(int(gpus), GPUS_ENV, lo=1)
        except (ValueError, validation.ValidationError):
            raise validation.ValidationError(f"{GPUS_ENV}={gpus!r}: expected an integer >= 1") from None
    from ..errors import UnsupportedContextError

    if sys.modules.get("distributed.worker") is None or not sys.modules["distributed.worker"].Worker._instances:
        return None  # not a Dask worker: EGL's default device
    slot, devices = worker_slot(), egl_devices()
    if slot is None:
        name = next(iter(sys.modules["distributed.worker"].Worker._instances)).name
        if gpus is not None:
            raise UnsupportedContextError(f"--gpus-per-node {gpus}: the worker named {name!r} has no slot number; "
                                          "start GPU workers with dask worker --name NODE --nworkers G (NODE-0 ...)")
        if sum(not d["software"] for d in devices) >= 2:  # reported, not silent: every such worker shares device 0
            import logging

            logging.getLogger("glvol.batch").warning(
                "worker %r has no slot number in its name: EGL's default device, not one GPU per worker", name)
        return None
    if gpus is not None and gpus > len(devices):
        raise UnsupportedContextError(f"--gpus-per-node {gpus}, but worker {slot} on {socket.gethostname()} sees "
                                      f"{len(devices)} EGL device(s) (glvol info lists them)")
    return assign_device(slot, gpus, devices)


def gl_context(backend: str | None = None):
    """This process's GL context for ``backend`` (created on the first call, on :func:`worker_device`)."""
    from ..gl.context import shared_context

    with _lock:
        key = (backend or os.environ.get("GLVOL_BACKEND") or "auto").lower()
        if key not in _context_env:
            device = worker_device()
            _context_env[("device", key)], _context_env[key] = device, os.environ.get(LP_THREADS_ENV)
        glctx = shared_context(backend, _context_env[("device", key)])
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
            LP_THREADS_ENV: context_threads(backend), "backend": info.get("backend"), "device": info.get("device"),
            "slot": worker_slot(), "renderer": info.get("renderer")}
