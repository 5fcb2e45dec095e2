"""Empty-space skipping by tight boundary geometry (thesis 3.2.4).

A volume is cut into bricks of ``brick_size``³ voxels. Per brick the range of normalized
values its trilinear samples can see is computed once per volume (:func:`brick_ranges`).
Whenever a transfer function is set, :class:`EmptySpacePass` marks on the GPU the bricks over
whose range the TF is fully transparent (``glsl/ess/classify.comp``) and generates the
polygons between full and empty bricks (``glsl/ess/boundary.comp``, no duplicate faces).
Those polygons replace the volume leaf's box as its boundary, so the fragment lists skip
exterior and interior empty space by the same mechanism as any other boundary: a ray's
segments then cover only full bricks.

The image equals the one without skipping up to the positions of the midpoint samples
(segments are split at brick faces); where the TF is zero nothing is lost, because a
brick is skipped only when no table entry its values can reach is non-zero.

Limits: only volume leaves whose boundary is their own box are skipped (a leaf with a
boundary mesh of its own keeps it, and the render log says so); MIP renders never skip
(the maximum along a ray may lie in a transparent brick).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..gl import layout
from ..gl.uniforms import mat4_uniform, set_uniforms
from .atlas import normalized_values
from .memory import allocate

DEFAULT_BRICK_SIZE = 8


def brick_ranges(w: np.ndarray, brick_size: int) -> np.ndarray:
    """Per-brick (min, max) of ``w`` over each brick and a one-voxel apron.

    Parameters
    ----------
    w : (nx, ny, nz) array of any real dtype
        Voxel values (reduced in their own dtype; the result is float32).
    brick_size : int

    Returns
    -------
    (nbz, nby, nbx, 2) float32
        Indexed [k, j, i] so that its C order is the GPU's brick index (k * nby + j) * nbx + i.
    """
    if brick_size < 1:
        raise ValueError(f"brick_size must be >= 1, got {brick_size}")
    w = np.asarray(w)
    # A box minimum (maximum) is separable: reduce x, then y, then z; each step shrinks the array.
    lo, hi = w, w
    for axis in range(3):
        lo = _reduce_bricks(lo, axis, brick_size, np.minimum)
        hi = _reduce_bricks(hi, axis, brick_size, np.maximum)
    out = np.stack([lo, hi], axis=-1)  # (nbx, nby, nbz, 2)
    return np.ascontiguousarray(out.transpose(2, 1, 0, 3), np.float32)


def _reduce_bricks(a: np.ndarray, axis: int, brick_size: int, op) -> np.ndarray:
    """``op`` over voxels [b * B - 1, (b + 1) * B] (clamped) along ``axis``, per brick b: the
    brick's own voxels and the one-voxel apron its trilinear samples touch."""
    n = a.shape[axis]
    count = -(-n // brick_size)
    pad = [(0, 0)] * a.ndim
    pad[axis] = (0, count * brick_size - n)
    padded = np.pad(a, pad, mode="edge")
    shape = a.shape[:axis] + (count, brick_size) + a.shape[axis + 1:]
    blocks = op.reduce(padded.reshape(shape), axis=axis + 1)
    first = np.arange(count) * brick_size
    before = np.take(a, np.clip(first - 1, 0, n - 1), axis=axis)
    after = np.take(a, np.clip(first + brick_size, 0, n - 1), axis=axis)
    return op(blocks, op(before, after))


def volume_brick_ranges(volume, brick_size: int) -> np.ndarray:
    """:func:`brick_ranges` of ``volume``'s normalized values w, reduced on the raw data first:
    w is a monotone per-voxel map, so normalizing the (small) ranges gives the same numbers
    without a float copy of the whole volume (normalized in float64 as the atlas is)."""
    return normalized_values(brick_ranges(volume.data, brick_size), volume.value_range).astype(np.float32)


#: Bytes of one generated boundary quad: 4 vertices of position and normal (6 floats).
QUAD_BYTES = 4 * 6 * 4


def brick_grid(shape, brick_size: int) -> np.ndarray:
    """(nbx, nby, nbz): bricks per axis of a volume of ``shape``."""
    return -(-np.asarray(shape, np.int64) // int(brick_size))


def boundary_buffer_bytes(shape, brick_size: int) -> dict:
    """The storage buffers :meth:`EmptySpacePass.run` makes for a volume of ``shape`` (bytes by
    name): the brick ranges and flags, and the boundary vertices, room for 3 quads per cell of
    the brick grid (kept as the leaf's boundary)."""
    count = brick_grid(shape, brick_size)
    bricks = int(np.prod(count))
    cells = int(np.prod(count + 1))
    return {"brick ranges": bricks * 8, "brick flags": bricks * 4, "boundary vertices": max(1, 3 * cells) * QUAD_BYTES}


def nonzero_prefix(table_row: np.ndarray) -> np.ndarray:
    """(TABLE_SIZE + 1,) uint32: entries with non-zero extinction before each index."""
    nonzero = (np.asarray(table_row)[:, 3] > 0).astype(np.uint32)
    return np.concatenate([[0], np.cumsum(nonzero)]).astype(np.uint32)


@dataclass(eq=False)
class BoundaryBuffers:
    """Generated boundary of one leaf: vertices (position, normal) and the quad index pattern."""

    vbo: object
    ibo: object
    triangle_count: int
    full_bricks: int
    bricks: int
    milliseconds: float  # classification + polygon generation (the cost of a TF change)


class EmptySpacePass:
    """Classify bricks for a TF and generate the boundary between full and empty ones.

    ``run(atlas_volume, ranges, tf_map, table_row)`` -> :class:`BoundaryBuffers`, where
    ``atlas_volume`` is the volume as stored in the atlas (its data and object_from_voxel),
    ``ranges`` from :func:`brick_ranges`, ``tf_map`` the leaf's (scale, bias) of
    u = clamp(w * scale + bias) and ``table_row`` its (TABLE_SIZE, 4) TF table.
    """

    CLASSIFY = "ess/classify.comp"
    BOUNDARY = "ess/boundary.comp"

    def __init__(self, glctx, brick_size: int = DEFAULT_BRICK_SIZE):
        if not (1 <= int(brick_size) <= 256):
            raise ValueError(f"brick_size must lie in 1..256, got {brick_size}")
        self.glctx = glctx
        self.brick_size = int(brick_size)

    def run(self, volume, ranges: np.ndarray, tf_map, table_row: np.ndarray) -> BoundaryBuffers:
        ctx = self.glctx.ctx
        t0 = time.perf_counter()
        b = layout.BINDINGS
        group = layout.WORK_GROUPS["BRICK_GROUP_SIZE"]
        count = np.asarray(ranges.shape[2::-1], np.int64)  # (nbx, nby, nbz)
        bricks = int(np.prod(count))
        sizes = boundary_buffer_bytes(volume.shape, self.brick_size)
        range_buffer = ctx.buffer(np.ascontiguousarray(ranges, np.float32).tobytes())
        prefix = ctx.buffer(nonzero_prefix(table_row).tobytes())
        full = ctx.buffer(reserve=sizes["brick flags"])
        cells = int(np.prod(count + 1))
        max_quads = 3 * cells
        vertices = allocate(ctx, f"the empty-space boundary of volume {volume.name!r}", sizes["boundary vertices"],
                            lambda: ctx.buffer(reserve=sizes["boundary vertices"]))
        counter = ctx.buffer(reserve=4)
        counter.clear()
        try:
            classify, _ = self.glctx.programs.compute(self.CLASSIFY)
            range_buffer.bind_to_storage_buffer(b["BINDING_BRICK_RANGES"])
            prefix.bind_to_storage_buffer(b["BINDING_TF_NONZERO"])
            full.bind_to_storage_buffer(b["BINDING_BRICK_FULL"])
            set_uniforms(classify, {"brickCount": tuple(int(c) for c in count), "tfMap": (float(tf_map[0]), float(tf_map[1]))})
            classify.run(group_x=-(-bricks // group))
            ctx.memory_barrier()
            boundary, _ = self.glctx.programs.compute(self.BOUNDARY)
            vertices.bind_to_storage_buffer(b["BINDING_BOUNDARY_VERTICES"])
            counter.bind_to_storage_buffer(b["BINDING_BOUNDARY_COUNTER"])
            object_from_voxel = np.asarray(volume.object_from_voxel, np.float64)
            set_uniforms(boundary, {
                "brickCount": tuple(int(c) for c in count),
                "brickSize": self.brick_size,
                "volumeSize": tuple(int(n) for n in volume.shape),
                "objectFromVoxel": mat4_uniform(object_from_voxel),
                "normalObjectFromVoxel": mat4_uniform(np.linalg.inv(object_from_voxel).T),
                "mirrored": bool(np.linalg.det(object_from_voxel[:3, :3]) < 0),
                "maxQuads": max_quads,
            })
            boundary.run(group_x=-(-cells // group))
            ctx.memory_barrier()
            quads = int(np.frombuffer(counter.read(), np.uint32)[0])
            full_bricks = int(np.frombuffer(full.read(), np.uint32).sum())
        finally:
            for buffer in (range_buffer, prefix, full, counter):
                buffer.release()
        pattern = (np.arange(quads, dtype=np.uint32)[:, None] * 4 + np.array([0, 1, 2, 0, 2, 3], np.uint32)).reshape(-1)
        ibo = ctx.buffer(pattern.tobytes() if quads else b"\0\0\0\0")
        ctx.finish()
        return BoundaryBuffers(vertices, ibo, 2 * quads, full_bricks, bricks, (time.perf_counter() - t0) * 1e3)


