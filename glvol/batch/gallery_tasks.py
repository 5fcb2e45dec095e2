"""TF gallery thumbnails as batch tasks (issue 18; thesis 8.1-8.2: one thumbnail per TF found and per AND/OR pair).

Every thumbnail of :func:`glvol.gallery.build.build_gallery` is a frame of its entry's layers from the one view
that frames all the volumes: a pure function of the layers, the volumes, the camera and the step factor. A task
(:func:`thumbnail`) renders one with :func:`glvol.gallery.render.render_layers` on the worker's GL context
(:func:`glvol.batch.worker.gl_context`); the client puts the images back in entry order, so the gallery written
(thumbnail PNGs, contact sheet) is the in-process one to the byte (tested on a 2-worker ``LocalCluster``).

**Workers.** The volumes travel to each worker once (``run_tasks``' ``shared``, keyed on the client by their
content hash, :func:`volumes_digest`, which every task names). The GPU scene of a thumbnail (its TF textures,
shading, AND groups) is built per thumbnail as in-process: entries differ in their TFs, so there is nothing of
one GpuScene another entry could reuse.

**Failures.** A gallery with a missing thumbnail is no gallery: a thumbnail that fails (with the batch's report
of its entry and worker) makes :func:`render_thumbnails` raise :class:`glvol.errors.GlvolError` after the others;
Ctrl-C cancels the pending ones and raises KeyboardInterrupt. Nothing is written then.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GlvolError
from .store import task_key


@dataclass(frozen=True)
class ThumbnailTask:
    """One thumbnail: entry ``number`` (``entry_id``) of a gallery whose volumes hash to ``volumes_key``."""

    volumes_key: str
    number: int
    entry_id: str
    layers: tuple
    camera: object
    step_factor: float
    backend: str | None = None

    def describe(self) -> dict:
        return {"thumbnail": self.number, "entry": self.entry_id,
                "volumes": sorted({layer.volume for layer in self.layers})}


def volumes_digest(volumes: dict) -> str:
    """SHA-256 of a gallery's volumes (name, voxels, grid): the key every task of the batch names."""
    return task_key("gallery-volumes", {name: {"data": np.ascontiguousarray(v.data),
                                               "object_from_voxel": np.asarray(v.object_from_voxel)}
                                        for name, v in sorted(volumes.items())})


def thumbnail(volumes: dict, task: ThumbnailTask) -> tuple:
    """(image, log lines) of one thumbnail (a batch task; pure in ``volumes`` and ``task``)."""
    from .worker import run_gl

    return run_gl(_thumbnail, volumes, task)


def _thumbnail(volumes: dict, task: ThumbnailTask) -> tuple:
    from ..gallery.render import render_layers
    from .worker import gl_context, gl_lock

    with gl_lock():
        return render_layers(task.layers, volumes, task.camera, task.step_factor, glctx=gl_context(task.backend),
                             backend=task.backend)


def render_thumbnails(entries, volumes: dict, camera, step_factor: float, *, cluster=None, backend: str = None,
                      progress: str = "auto") -> tuple:
    """The thumbnails of ``entries`` rendered as batch tasks.

    Parameters
    ----------
    entries : sequence of glvol.gallery.model.Entry
    volumes : dict str -> Volume
        Every layer's volume.
    camera : Camera
    step_factor : float
    cluster : glvol.batch.cluster.Cluster, optional
        Where the thumbnails run (None or an in-process cluster: here, one after the other).
    backend : str, optional
        The workers' GL backend.
    progress : {"auto", "bar", "lines", "quiet"}

    Returns
    -------
    images : dict entry id -> (H, W, 4) float32
    render_log : list of str
        ``"ID: line"`` for every renderer log line, in entry order (as in-process).
    """
    from .engine import run_tasks
    from .progress import Progress

    key = volumes_digest(volumes)
    tasks = [ThumbnailTask(key, i, e.id, tuple(e.layers), camera, step_factor, backend) for i, e in enumerate(entries)]
    done = {}
    with Progress(len(tasks), "glvol gallery: rendering", progress, unit="thumbnails") as bar:
        batch = run_tasks(thumbnail, tasks, cluster=cluster, shared=(volumes,), describe=ThumbnailTask.describe,
                          on_result=lambda task, result: done.__setitem__(task.number, result), progress=bar)
    if batch.interrupted:
        raise KeyboardInterrupt
    if batch.failures:
        raise GlvolError(f"gallery: {len(batch.failures)} of {len(tasks)} thumbnails failed, the first: "
                         f"{batch.failures[0].line()}; nothing written")
    images, render_log = {}, []
    for task in tasks:  # entry order, whatever order the workers finished in
        image, lines = done[task.number]
        images[task.entry_id] = image
        render_log += [f"{task.entry_id}: {line}" for line in lines]
    return images, render_log
