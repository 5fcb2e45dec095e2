"""View-dependent feature lines extracted on the GPU (thesis 4.6: the per-frame line terms on the GPU).

:class:`GpuFeatureLines` uploads a mesh's curvature once (:data:`glvol.gl.layout.LINE_VERTEX` per
vertex) and per frame evaluates the view-dependent terms of every vertex (``n . v``, the radial curvature and
its derivative along ``w``; ``glsl/features/vertex_terms.comp``) and then, in one compute pass over
the faces (``glsl/features/lines.comp``), their zero crossings and tests, exactly as
:class:`glvol.features.lines.FeatureLines` does on the host, appending the segments of
the :data:`GPU_KINDS` to a storage buffer (one region of ``capacity`` segments per kind, an atomic
counter each). A second pass (``glsl/features/line_commands.comp``) writes one indirect draw command
per kind, so :meth:`GpuFeatureLines.draw` draws the segments (``glsl/features/segments.vert``, which
reads them from the buffer) without reading anything back.

Segments past the capacity are counted, not kept: :meth:`GpuFeatureLines.counts` reads the requested
counts (a few bytes, after the frame's draws) and reports the overflow; with ``grow=True`` the
next :meth:`run` enlarges the regions to fit.

The host extractor stays the reference (tests/test_gpu_lines.py): the GPU works in float32, so
faces where a corner value lies within float32 rounding of zero (or a strength within rounding of
its threshold) may differ; every other face gives the same segment, endpoints within 1e-4 of the
face size.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GlvolError
from ..gl import layout
from ..gl.uniforms import set_uniforms
from .curvature import Curvature
from .lines import (SUGGESTIVE_CONTOUR_THRESHOLD, SUGGESTIVE_HIGHLIGHT_THRESHOLD, TANGENT_EPS, FeatureLines,
                    LineSet)

#: Line kinds the GPU pass extracts, in the order of their LINE_* kind indices (glvol.gl.layout).
GPU_KINDS = ("contours", "suggestive_contours", "suggestive_highlights")
_KIND_INDEX = {"contours": layout.CONSTANTS["LINE_CONTOURS"],
               "suggestive_contours": layout.CONSTANTS["LINE_SUGGESTIVE_CONTOURS"],
               "suggestive_highlights": layout.CONSTANTS["LINE_SUGGESTIVE_HIGHLIGHTS"]}
assert sorted(_KIND_INDEX.values()) == list(range(layout.CONSTANTS["LINE_KINDS"]))


def default_capacity(face_count: int) -> int:
    """Segments per kind reserved for a mesh of ``face_count`` faces: ``m / 4 + 1024`` (the CGAL armadillo
    at 20000 faces has ~2500 contour segments in some views; 8 sqrt(m) + 1024 overflowed there)."""
    return int(max(int(face_count), 0) // 4 + 1024)


def line_vertex_records(curv: Curvature) -> np.ndarray:
    """(n,) :data:`glvol.gl.layout.LINE_VERTEX` records of a mesh's curvature."""
    rec = np.zeros(len(curv.vertices), layout.LINE_VERTEX)
    rec["position_gaussian"][:, :3] = curv.vertices
    rec["position_gaussian"][:, 3] = curv.gaussian
    rec["normal"][:, :3] = curv.normals
    rec["pdir1_k1"][:, :3] = curv.pdir1
    rec["pdir1_k1"][:, 3] = curv.k1
    rec["pdir2_k2"][:, :3] = curv.pdir2
    rec["pdir2_k2"][:, 3] = curv.k2
    rec["dcurv"] = curv.dcurv
    return rec


@dataclass
class LineCounts:
    """Segments of one frame per kind: ``requested`` (found), ``kept`` (stored and drawn) and
    ``overflow`` (found past the capacity, not drawn)."""

    requested: dict
    capacity: int

    @property
    def kept(self) -> dict:
        return {k: min(n, self.capacity) for k, n in self.requested.items()}

    @property
    def overflow(self) -> dict:
        return {k: max(0, n - self.capacity) for k, n in self.requested.items()}


class GpuFeatureLines:
    """Per-frame contours, suggestive contours and highlights of one mesh on the GPU.

    Parameters
    ----------
    glctx : GLContext
    lines : FeatureLines or Curvature
        The host extractor (its curvature is uploaded; it stays the reference).
    capacity : int, optional
        Segments kept per kind per frame (default :func:`default_capacity`).
    grow : bool
        Enlarge the capacity after a frame that overflowed (the overflowed frame stays reported).
    """

    TERMS = "features/vertex_terms.comp"
    LINES = "features/lines.comp"
    COMMANDS = "features/line_commands.comp"
    VERTEX = "features/segments.vert"

    def __init__(self, glctx, lines, capacity: int = None, grow: bool = True):
        if isinstance(lines, FeatureLines):
            lines = lines.curvature
        if not isinstance(lines, Curvature):
            raise GlvolError(f"GpuFeatureLines needs a FeatureLines or a Curvature, got {type(lines).__name__}")
        self.glctx = glctx
        self.curvature = lines
        self.face_count = len(lines.faces)
        cap = default_capacity(self.face_count) if capacity is None else capacity
        if not (isinstance(cap, (int, np.integer)) and cap >= 1):
            raise GlvolError(f"GpuFeatureLines capacity must be an integer >= 1, got {capacity!r}")
        self.capacity = int(cap)
        self.grow = bool(grow)
        self._pending_capacity = None
        self._ran = False
        glctx.make_current()
        ctx = glctx.ctx
        self._vertices = ctx.buffer(line_vertex_records(lines).tobytes())
        self._terms = ctx.buffer(reserve=16 * max(len(lines.vertices), 1))
        self._faces = ctx.buffer(np.ascontiguousarray(lines.faces, np.uint32).tobytes() or b"\0" * 12)
        kinds = layout.CONSTANTS["LINE_KINDS"]
        self._counters = ctx.buffer(reserve=4 * kinds)
        self._commands = ctx.buffer(reserve=layout.LINE_DRAW_COMMAND.itemsize * kinds)
        # One indirect buffer per kind, copied from its command on the GPU: moderngl's render_indirect
        # addresses commands by its own stride, so each draw reads command 0 of its own buffer.
        self._draw_commands = [ctx.buffer(reserve=32) for _ in range(kinds)]
        self._segments = None
        self._allocate()

    def _allocate(self):
        if self._segments is not None:
            self._segments.release()
        size = layout.LINE_SEGMENT.itemsize * self.capacity * layout.CONSTANTS["LINE_KINDS"]
        self._segments = self.glctx.ctx.buffer(reserve=size)

    def _bind(self):
        b = layout.BINDINGS
        self._vertices.bind_to_storage_buffer(b["BINDING_LINE_VERTICES"])
        self._faces.bind_to_storage_buffer(b["BINDING_LINE_FACES"])
        self._terms.bind_to_storage_buffer(b["BINDING_LINE_TERMS"])
        self._segments.bind_to_storage_buffer(b["BINDING_LINE_SEGMENTS"])
        self._counters.bind_to_storage_buffer(b["BINDING_LINE_COUNTERS"])
        self._commands.bind_to_storage_buffer(b["BINDING_LINE_COMMANDS"])

    def run(self, view, kinds=GPU_KINDS, suggestive_threshold: float = SUGGESTIVE_CONTOUR_THRESHOLD,
            highlight_threshold: float = SUGGESTIVE_HIGHLIGHT_THRESHOLD) -> None:
        """Extract ``kinds`` for ``view`` (an eye position or a Camera, object frame) on the GPU; nothing
        is read back."""
        from .lines import _view
        unknown = sorted(set(kinds) - set(GPU_KINDS))
        if unknown:
            raise GlvolError(f"GPU feature lines: unknown kind(s) {unknown}; the GPU extracts {', '.join(GPU_KINDS)}")
        if self._pending_capacity is not None:
            self.capacity, self._pending_capacity = self._pending_capacity, None
            self._allocate()
        # The view as the host sees it (same checks: a Camera or a finite eye off the vertices).
        _, eye, forward, perspective = _view(view, self.curvature.vertices)
        direction = forward if forward is not None else np.array([0.0, 0.0, -1.0])  # only used orthographic
        glctx = self.glctx
        glctx.make_current()
        ctx = glctx.ctx
        self._counters.clear()
        self._bind()
        group = layout.WORK_GROUPS["LINE_GROUP_SIZE"]
        terms, _ = glctx.programs.compute(self.TERMS)
        n = len(self.curvature.vertices)
        set_uniforms(terms, {"vertexCount": n, "eye": tuple(float(x) for x in eye), "perspective": bool(perspective),
                             "viewDirection": tuple(float(x) for x in direction), "tangentEps": float(TANGENT_EPS)})
        terms.run(group_x=-(-n // group))
        ctx.memory_barrier()
        program, _ = glctx.programs.compute(self.LINES)
        mask = sum(1 << _KIND_INDEX[k] for k in kinds)
        set_uniforms(program, {"faceCount": self.face_count, "lineCapacity": self.capacity, "kindMask": mask,
                               "featureSize": float(self.curvature.feature_size),
                               "suggestiveThreshold": float(suggestive_threshold),
                               "highlightThreshold": float(highlight_threshold)})
        if self.face_count:
            program.run(group_x=-(-self.face_count // group))
        ctx.memory_barrier()
        commands, _ = glctx.programs.compute(self.COMMANDS)
        set_uniforms(commands, {"lineCapacity": self.capacity})
        commands.run(group_x=1)
        ctx.memory_barrier()
        size = layout.LINE_DRAW_COMMAND.itemsize
        for k, buffer in enumerate(self._draw_commands):
            ctx.copy_buffer(buffer, self._commands, size, read_offset=k * size)
        self._ran = True

    def counts(self) -> LineCounts:
        """Segments requested per kind in the last :meth:`run` (reads the counters back). With ``grow``,
        an overflow enlarges the capacity for the next run."""
        self._require_run()
        requested = np.frombuffer(self._counters.read(), np.uint32)
        counts = LineCounts({k: int(requested[_KIND_INDEX[k]]) for k in GPU_KINDS}, self.capacity)
        largest = max(counts.requested.values())
        if self.grow and largest > self.capacity:
            self._pending_capacity = max(largest + largest // 4, 2 * self.capacity)
        return counts

    def draw(self, program, kind: str, points: bool = False) -> None:
        """Draw ``kind``'s segments of the last :meth:`run` with ``program`` (built from :attr:`VERTEX`;
        its uniforms set by the caller) as GL lines, or their endpoints as points."""
        import moderngl
        self._require_run()
        self._bind()
        vao = self.glctx.ctx.vertex_array(program, [])
        try:
            vao.render_indirect(self._draw_commands[_KIND_INDEX[kind]], moderngl.POINTS if points else moderngl.LINES,
                                count=1)
        finally:
            vao.release()

    def line_sets(self) -> dict:
        """Kind -> :class:`LineSet` of the last :meth:`run`, read back (for tests and inspection; the
        frame itself never reads them). Kept segments only, in the GPU's (arbitrary) order."""
        counts = self.counts()
        raw = np.frombuffer(self._segments.read(), layout.LINE_SEGMENT)
        out = {}
        for kind in GPU_KINDS:
            start = _KIND_INDEX[kind] * self.capacity
            rec = raw[start:start + counts.kept[kind]]
            segments = np.stack([rec["p0"], rec["p1"]], axis=1).astype(np.float64).reshape(-1, 2, 3)
            out[kind] = LineSet(kind, segments, rec["strength"].astype(np.float64), rec["face"].astype(np.int64))
        return out

    def _require_run(self):
        if not self._ran:
            raise GlvolError("GPU feature lines: run() a view first")

    def release(self):
        for buffer in (self._vertices, self._terms, self._faces, self._counters, self._commands, self._segments,
                       *self._draw_commands):
            buffer.release()


def segment_program(glctx, fragment: str):
    """The graphics program that draws :class:`GpuFeatureLines` segments with ``fragment``."""
    program, _ = glctx.programs.graphics(GpuFeatureLines.VERTEX, fragment)
    return program


__all__ = ["GPU_KINDS", "GpuFeatureLines", "LineCounts", "default_capacity", "line_vertex_records",
           "segment_program"]
