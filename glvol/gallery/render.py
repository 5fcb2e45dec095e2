"""Rendering behind the gallery: one frame of a set of layers, and the server's render worker.

:func:`render_layers` draws :func:`.model.build_scene` with the fragment-list renderer (the
multi-volume renderer, thesis Ch. 3). :class:`RenderWorker` owns the server's one GL context:
GL contexts are bound to the thread that made them current, so the worker creates its context
on its own thread and renders every request there, one at a time, from a bounded queue;
HTTP threads only enqueue jobs and wait for their results.
"""
from __future__ import annotations

import queue
import threading
from concurrent.futures import Future

from ..errors import GlvolError
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from .model import build_scene

#: Jobs waiting for the worker at most; a request beyond them is answered 503 (busy).
QUEUE_LIMIT = 16


def render_layers(layers, volumes: dict, camera, step_factor: float, glctx=None, backend: str = None):
    """(H, W, 4) float32 premultiplied RGBA of ``layers`` seen by ``camera``, and the render's log lines."""
    scene = build_scene(layers, volumes)
    renderer = FragmentListRenderer(scene, RenderOptions(step_factor=step_factor), glctx=glctx, backend=backend)
    try:
        result = renderer.render(camera)
    finally:
        renderer.release()
    return result.image, list(result.log)


class Busy(GlvolError):
    """The render queue is full."""


class RenderWorker:
    """One thread with one GL context; :meth:`submit` queues ``fn(glctx)`` and returns a Future."""

    def __init__(self, backend: str = None, start_timeout: float = 60.0):
        self.backend = backend
        self._jobs = queue.Queue(maxsize=QUEUE_LIMIT)
        self._ready = threading.Event()
        self._error = None
        self._thread = threading.Thread(target=self._run, name="glvol-gallery-render", daemon=True)
        self._thread.start()
        if not self._ready.wait(start_timeout):
            raise GlvolError(f"gallery server: the render thread made no GL context in {start_timeout:g} s")
        if self._error is not None:
            raise self._error

    def _run(self):
        from ..gl.context import create_context

        try:
            glctx = create_context(self.backend)
        except GlvolError as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        while True:
            job = self._jobs.get()
            if job is None:
                break
            fn, future = job
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(glctx))
            except BaseException as exc:  # the worker outlives any one job: the error goes to its request
                future.set_exception(exc)
        glctx.make_current()
        glctx.release()

    def submit(self, fn) -> Future:
        future = Future()
        try:
            self._jobs.put_nowait((fn, future))
        except queue.Full:
            raise Busy(f"the render queue is full ({QUEUE_LIMIT} requests waiting); try again shortly") from None
        return future

    @property
    def waiting(self) -> int:
        return self._jobs.qsize()

    def close(self):
        self._jobs.put(None)
        self._thread.join(timeout=10)
