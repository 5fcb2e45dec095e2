"""GPU memory of a scene: the estimate made before anything is uploaded, its check against the
device's limits (those ``glvol info`` reports: :attr:`GLContext.memory_bytes
<glvol.gl.context.GLContext.memory_bytes>` and ``max_ssbo_size``), and allocations that turn a
driver's GL_OUT_OF_MEMORY into a :class:`~glvol.errors.DeviceLimitError`.

What is estimated is :meth:`GpuScene.estimate_memory <glvol.render.gpu_scene.GpuScene.estimate_memory>`:
the volume atlas, the gradient atlas, the transfer-function table, the meshes, the leaf and CSG
records, the empty-space brick tables and boundaries, and the first frame's fragment pool. The
per-viewport buffers (heads, output image, depth-peeling state: a few bytes per pixel) are not
in it; they are checked against ``max_ssbo_size`` where they are made.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import DeviceLimitError


def format_bytes(n: int) -> str:
    """``1536`` -> ``"1.5 KiB"``: bytes in the largest binary unit that keeps the number >= 1."""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class MemoryEstimate:
    """GPU memory a scene's resources will take, by resource.

    Attributes
    ----------
    parts : dict of str -> int
        Bytes per resource (``"volume atlas"``, ``"fragment pool"``, ...), all of them resident.
    storage_buffers : dict of str -> int
        The storage buffers among them (each must fit the device's ``max_ssbo_size``).
    """

    parts: dict
    storage_buffers: dict

    @property
    def total(self) -> int:
        return int(sum(self.parts.values()))

    def summary(self) -> str:
        """The non-zero parts, largest first: ``"volume atlas 2.0 GiB, fragment pool 16.0 MiB"``."""
        parts = sorted(((n, b) for n, b in self.parts.items() if b), key=lambda p: -p[1])
        return ", ".join(f"{name} {format_bytes(b)}" for name, b in parts)

    def against(self, memory_bytes: int | None, memory_source: str | None) -> str:
        """``"an estimated 2.0 GiB (volume atlas 2.0 GiB, ...) against the 23.5 GiB the device has (source)"``."""
        limit = (f"the {format_bytes(memory_bytes)} the device has ({memory_source}; glvol info: memory_bytes)"
                 if memory_bytes is not None else "a device that does not tell its memory")
        return f"an estimated {format_bytes(self.total)} of GPU memory ({self.summary()}) against {limit}"

    def check(self, scene_name: str, memory_bytes: int | None, memory_source: str | None, max_ssbo_size: int) -> None:
        """Raise :class:`DeviceLimitError` with the estimate and the limit when the scene cannot fit.

        ``memory_bytes`` None (the driver does not tell) checks only the storage buffers.
        """
        for name, size in self.storage_buffers.items():
            if size > max_ssbo_size:
                raise DeviceLimitError(
                    f"scene {scene_name!r}: {name} needs {format_bytes(size)}, above the device's storage-block limit "
                    f"of {format_bytes(max_ssbo_size)} (glvol info: max_ssbo_size); use smaller volumes or a larger "
                    "brick_size, or turn empty_space_skipping off")
        if memory_bytes is not None and self.total > memory_bytes:
            raise DeviceLimitError(
                f"scene {scene_name!r} does not fit: {self.against(memory_bytes, memory_source)}; crop or downsample the "
                "volumes, use gradients='central', or a smaller initial_fragment_capacity")


def allocate(ctx, what: str, nbytes: int, make):
    """``make()`` a GL object, raising :class:`DeviceLimitError` if the driver ran out of memory.

    moderngl does not raise on GL_OUT_OF_MEMORY: the object exists, empty, and the frame would
    come out black (or fail later with an unrelated message). ``what`` names the object in the
    message, ``nbytes`` is its size.
    """
    _ = ctx.error  # glGetError: clear what earlier calls left
    obj = make()
    error = ctx.error
    if error == "GL_OUT_OF_MEMORY":
        obj.release()
        raise DeviceLimitError(f"{what}: the driver could not allocate {format_bytes(nbytes)} (GL_OUT_OF_MEMORY); "
                               "crop or downsample the volumes, or render fewer of them at once")
    return obj
