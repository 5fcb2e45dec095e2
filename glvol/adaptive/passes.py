"""GPU image passes of adaptive sampling: feature falloff, jump flooding and diamond-square reconstruction.

Every pass runs ``ADAPTIVE_TILE`` x ``ADAPTIVE_TILE`` work groups (``glvol.gl.layout``) over
images held as textures and bound as image units; textures are uploaded and read back in
numpy row order (row 0 first), which is the image's top row for the reconstruction and the
bottom row for GL-rendered feature buffers. Each pass owns its textures and regrows them when
the size changes.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import GlvolError
from ..gl import layout
from ..gl.context import GLContext
from ..gl.uniforms import set_uniforms
from .pattern import COARSE_SPACING, _check_spacing, pattern_levels

#: Ray state values of the reconstruction's mask image.
STATE_BACKGROUND, STATE_UNTRACED, STATE_TRACED = -1.0, 0.0, 1.0


def reconstruction_state(traced: np.ndarray, eligible: np.ndarray) -> np.ndarray:
    """(H, W) float32 state image of :meth:`ReconstructPass.run`: traced pixels, eligible ones not
    traced, and the rest (background, known to be 0)."""
    return np.where(traced, STATE_TRACED, np.where(eligible, STATE_UNTRACED, STATE_BACKGROUND)).astype(np.float32)


def dispatch_2d(program, width: int, height: int) -> None:
    """Run ``program`` over a width x height image (ceiling division; kernels guard their bounds)."""
    tile = layout.WORK_GROUPS["ADAPTIVE_TILE"]
    program.run(group_x=-(-width // tile), group_y=-(-height // tile))


class PingPong:
    """Two same-format textures, one read (``front``) and one written (``back``); ``swap()`` flips them."""

    def __init__(self, ctx, size, components: int, dtype: str):
        self.front = ctx.texture(size, components, dtype=dtype)
        self.back = ctx.texture(size, components, dtype=dtype)

    def swap(self) -> None:
        self.front, self.back = self.back, self.front

    def release(self) -> None:
        self.front.release()
        self.back.release()


def jump_steps(width: int, height: int) -> list:
    """Step lengths of jump flooding with two extra passes: N/2, N/4, ..., 1, then 2, 1 ("JFA+2")."""
    n = 1 << max(0, math.ceil(math.log2(max(width, height, 1))))
    steps = []
    k = n // 2
    while k >= 1:
        steps.append(k)
        k //= 2
    return steps + [2, 1] if steps else [1]


class JumpFloodPass:
    """Nearest seed pixel of every pixel by jump flooding (``glsl/adaptive/jfa_*.comp``).

    ``run(source, threshold)`` takes an r32f texture (seeds where the value exceeds
    ``threshold``) and returns the rg32i texture of nearest-seed coordinates, (-1, -1) where the
    image has no seed. The result is the exact Euclidean nearest seed in all but rare
    configurations (Rong and Tan 2006; the two extra passes remove most of those).
    """

    SEED = "adaptive/jfa_seed.comp"
    STEP = "adaptive/jfa_step.comp"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx
        self._seeds = None
        self._size = None

    def run(self, source, threshold: float = 0.0):
        ctx = self.glctx.ctx
        size = source.size
        if self._size != size:
            if self._seeds is not None:
                self._seeds.release()
            self._seeds = PingPong(ctx, size, 2, "i4")
            self._size = size
        units = layout.UNITS
        seed_program, _ = self.glctx.programs.compute(self.SEED)
        step_program, _ = self.glctx.programs.compute(self.STEP)
        source.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_MASK"], read=True, write=False)
        self._seeds.front.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_TARGET"], read=False, write=True)
        set_uniforms(seed_program, {"seedThreshold": float(threshold)})
        dispatch_2d(seed_program, *size)
        ctx.memory_barrier()
        for step in jump_steps(*size):
            self._seeds.front.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SEEDS"], read=True, write=False)
            self._seeds.back.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_TARGET"], read=False, write=True)
            set_uniforms(step_program, {"jumpStep": int(step)})
            dispatch_2d(step_program, *size)
            ctx.memory_barrier()
            self._seeds.swap()
        return self._seeds.front

    def nearest(self, values: np.ndarray, threshold: float = 0.0) -> np.ndarray:
        """Host convenience: (H, W) float array in, (H, W, 2) int32 nearest-seed (x, y) out."""
        values = np.ascontiguousarray(values, np.float32)
        if values.ndim != 2:
            raise GlvolError(f"jump flooding needs a 2-D image, got shape {values.shape}")
        self.glctx.make_current()
        tex = self.glctx.ctx.texture((values.shape[1], values.shape[0]), 1, values.tobytes(), dtype="f4")
        try:
            out = self.run(tex, threshold)
            return np.frombuffer(out.read(), np.int32).reshape(values.shape[0], values.shape[1], 2).copy()
        finally:
            tex.release()

    def release(self):
        if self._seeds is not None:
            self._seeds.release()


class FeatureFalloffPass:
    """Line priorities and their falloff from an encoded feature buffer (thesis 4.3.1).

    ``run(color, p_line, p_feat, radius)``: ``color`` the rgba8 feature buffer texture; writes
    the r32f textures ``p_line`` (-1 background, 0 featureless, else the line's priority) and
    ``p_feat`` (the nearest feature pixel's priority ``p`` spread as ``p max(0, 1 - d / radius)``,
    or the pixel's own if higher; ties between equally near features go to the higher priority).
    Two passes, rows then columns (``glsl/adaptive/feature_rows.comp``, ``feature_falloff.comp``):
    the exact nearest feature within ``floor(radius)`` pixels with 2 (2 floor(radius) + 1) loads per
    pixel (a 6-pixel radius at 256 x 256: ~2 ms here, against ~6 ms for bounded jump flooding).
    """

    ROWS = "adaptive/feature_rows.comp"
    FALLOFF = "adaptive/feature_falloff.comp"

    def __init__(self, glctx: GLContext):
        self.glctx = glctx
        self._rows = None

    def run(self, color, p_line, p_feat, radius: float) -> None:
        if not (np.isfinite(radius) and radius >= 0):
            raise GlvolError(f"falloff radius must be >= 0 pixels, got {radius!r}")
        ctx = self.glctx.ctx
        size = color.size
        if self._rows is None or self._rows.size != size:
            if self._rows is not None:
                self._rows.release()
            self._rows = ctx.texture(size, 2, dtype="f4")
        units = layout.UNITS
        reach = int(math.floor(radius))
        rows, _ = self.glctx.programs.compute(self.ROWS)
        color.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SOURCE"], read=True, write=False)
        p_line.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_MASK"], read=False, write=True)
        self._rows.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SEEDS"], read=False, write=True)
        set_uniforms(rows, {"falloffReach": reach})
        dispatch_2d(rows, *size)
        ctx.memory_barrier()
        falloff, _ = self.glctx.programs.compute(self.FALLOFF)
        p_line.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_MASK"], read=True, write=False)
        self._rows.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SEEDS"], read=True, write=False)
        p_feat.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_TARGET"], read=False, write=True)
        set_uniforms(falloff, {"falloffRadius": float(radius), "falloffReach": reach})
        dispatch_2d(falloff, *size)
        ctx.memory_barrier()

    def apply(self, color: np.ndarray, radius: float):
        """Host convenience: (H, W, 3) uint8 feature colours in, ``(p_line, p_feat)`` (H, W) float32 out."""
        color = np.asarray(color)
        if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
            raise GlvolError(f"feature colours must be an (H, W, 3) uint8 image, got {color.shape} {color.dtype}")
        h, w = color.shape[:2]
        self.glctx.make_current()
        ctx = self.glctx.ctx
        rgba = np.concatenate([color, np.full((h, w, 1), 255, np.uint8)], axis=2)
        textures = [ctx.texture((w, h), 4, np.ascontiguousarray(rgba).tobytes(), dtype="f1"),
                    ctx.texture((w, h), 1, dtype="f4"), ctx.texture((w, h), 1, dtype="f4")]
        try:
            self.run(*textures, radius)
            return tuple(np.frombuffer(t.read(), np.float32).reshape(h, w).copy() for t in textures[1:])
        finally:
            for t in textures:
                t.release()

    def release(self):
        if self._rows is not None:
            self._rows.release()
            self._rows = None


class ReconstructPass:
    """Diamond-square reconstruction of a sparsely traced image (thesis 4.3.4).

    ``run(colors, state)``: ``colors`` (H, W, C<=4) float, traced values (others ignored);
    ``state`` (H, W) float, ``STATE_TRACED`` / ``STATE_UNTRACED`` / ``STATE_BACKGROUND``;
    returns the (H, W, C) float32 image (row order as given). Background pixels become 0.

    Passes (``glsl/adaptive/``): ``reconstruct_anchors.comp`` (every pixel's anchor, once),
    ``reconstruct.comp`` (cells of the pattern's lattices; pixels none covers take the nearest
    traced pixel within ``coarse_spacing`` when the coarsest level is traced, else they are
    counted) and, only when that count is not 0, jump flooding over the traced pixels and
    ``reconstruct_nearest.comp`` for those pixels. ``last_unresolved`` is the count of the last run,
    ``last_coarse_complete`` whether its coarsest level was traced.
    Measured at 256 x 256 on llvmpipe: ~9 ms with the coarsest level traced, ~25 ms without.
    """

    ANCHORS = "adaptive/reconstruct_anchors.comp"
    CELLS = "adaptive/reconstruct.comp"
    NEAREST = "adaptive/reconstruct_nearest.comp"

    def __init__(self, glctx: GLContext, coarse_spacing: int = COARSE_SPACING):
        self.glctx = glctx
        self.coarse_spacing = _check_spacing(coarse_spacing)
        self.jump_flood = JumpFloodPass(glctx)
        self._textures = None
        self._size = None
        self._count = None
        self._levels = None
        self._tiles = None
        self.last_unresolved = 0
        self.last_coarse_complete = False
        # Compiled now, so that no frame pays for it (the fallback is needed only now and then).
        glctx.make_current()
        for entry in (self.ANCHORS, self.CELLS):
            glctx.programs.compute(entry, {"COARSE_SPACING": self.coarse_spacing})
        glctx.programs.compute(self.NEAREST)
        glctx.programs.compute(JumpFloodPass.SEED)
        glctx.programs.compute(JumpFloodPass.STEP)

    def _ensure(self, size):
        if self._size == size:
            return
        self._release_textures()
        ctx = self.glctx.ctx
        self._textures = {"traced": ctx.texture(size, 4, dtype="f4"), "state": ctx.texture(size, 1, dtype="f4"),
                          "anchors": ctx.texture(size, 4, dtype="f4"), "anchor_state": ctx.texture(size, 1, dtype="i4"),
                          "unresolved": ctx.texture(size, 1, dtype="f4"), "out": ctx.texture(size, 4, dtype="f4")}
        self._size = size

    def run(self, colors: np.ndarray, state: np.ndarray) -> np.ndarray:
        colors = np.asarray(colors, np.float32)
        state = np.ascontiguousarray(state, np.float32)
        if colors.ndim == 2:
            colors = colors[..., None]
        if colors.ndim != 3 or colors.shape[:2] != state.shape or not 1 <= colors.shape[2] <= 4:
            raise GlvolError(f"reconstruction needs colours (H, W, 1..4) and a state (H, W); got {colors.shape} "
                             f"and {state.shape}")
        h, w, c = colors.shape
        if not (state > 0.5).any():   # nothing traced: every pixel is 0 (background or no nearest traced pixel)
            self.last_unresolved = int((state > -0.5).sum())
            self.last_coarse_complete = self.coarse_complete(state)
            return np.zeros((h, w, c), np.float32)
        rgba = np.zeros((h, w, 4), np.float32)
        rgba[..., :c] = colors
        self.glctx.make_current()
        ctx = self.glctx.ctx
        self._ensure((w, h))
        t = self._textures
        t["traced"].write(rgba.tobytes())
        t["state"].write(state.tobytes())
        if self._count is None:
            self._count = ctx.buffer(reserve=4)
        self._count.clear()
        defines = {"COARSE_SPACING": self.coarse_spacing}
        units = layout.UNITS
        anchors, _ = self.glctx.programs.compute(self.ANCHORS, defines)
        t["traced"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SOURCE"], read=True, write=False)
        t["state"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_MASK"], read=True, write=False)
        t["anchors"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_ANCHORS"], read=False, write=True)
        t["anchor_state"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE"], read=False, write=True)
        dispatch_2d(anchors, w, h)
        ctx.memory_barrier()
        cells, _ = self.glctx.programs.compute(self.CELLS, defines)
        self.last_coarse_complete = self.coarse_complete(state)
        set_uniforms(cells, {"searchNearby": self.last_coarse_complete})
        tile_levels = self._tile_levels(state)
        tile_levels.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_MASK"], read=True, write=False)
        t["anchors"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_ANCHORS"], read=True, write=False)
        t["anchor_state"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE"], read=True, write=False)
        t["out"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_TARGET"], read=False, write=True)
        t["unresolved"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_UNRESOLVED"], read=False, write=True)
        self._count.bind_to_storage_buffer(layout.BINDINGS["BINDING_ADAPTIVE_UNRESOLVED"])
        dispatch_2d(cells, w, h)
        ctx.memory_barrier()
        self.last_unresolved = int(np.frombuffer(self._count.read(), np.uint32)[0])
        if self.last_unresolved:
            nearest = self.jump_flood.run(t["state"], 0.5)
            fallback, _ = self.glctx.programs.compute(self.NEAREST)
            t["anchors"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_ANCHORS"], read=True, write=False)
            nearest.bind_to_image(units["IMAGE_UNIT_ADAPTIVE_SEEDS"], read=True, write=False)
            t["unresolved"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_UNRESOLVED"], read=True, write=False)
            t["out"].bind_to_image(units["IMAGE_UNIT_ADAPTIVE_TARGET"], read=False, write=True)
            dispatch_2d(fallback, w, h)
            ctx.memory_barrier()
        result = np.frombuffer(t["out"].read(), np.float32).reshape(h, w, 4)
        return result[..., :c].copy()

    def _tile_levels(self, state: np.ndarray):
        """r32i texture, per coarse tile: the finest pattern level of a traced or background pixel."""
        s = self.coarse_spacing
        h, w = state.shape
        th, tw = -(-h // s), -(-w // s)
        if self._levels is None or self._levels.shape != (h, w):
            self._levels = pattern_levels(h, w, s)
        known = np.where(state != STATE_UNTRACED, self._levels, 0).astype(np.int32)
        padded = np.zeros((th * s, tw * s), np.int32)
        padded[:h, :w] = known
        finest = np.ascontiguousarray(padded.reshape(th, s, tw, s).max(axis=(1, 3)))
        ctx = self.glctx.ctx
        if self._tiles is None or self._tiles.size != (tw, th):
            if self._tiles is not None:
                self._tiles.release()
            self._tiles = ctx.texture((tw, th), 1, dtype="i4")
        self._tiles.write(finest.tobytes())
        return self._tiles

    def coarse_complete(self, state: np.ndarray) -> bool:
        """Whether every object pixel of the coarsest pattern level is traced."""
        coarse = state[::self.coarse_spacing, ::self.coarse_spacing]
        return bool(np.all(coarse != STATE_UNTRACED))

    def _release_textures(self):
        if self._textures is not None:
            for tex in self._textures.values():
                tex.release()
            self._textures = None
            self._size = None

    def release(self):
        self.jump_flood.release()
        self._release_textures()
        for obj in (self._count, self._tiles):
            if obj is not None:
                obj.release()
        self._count = self._tiles = None


def upscale_bilinear(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bilinear upscaling with pixel centres aligned (the regular-subsampling baseline, thesis 4.7).

    ``image`` (h, w, ...) -> (height, width, ...): output pixel centre ``(i + 0.5) / height`` of the
    image height maps to input row ``(i + 0.5) h / height - 0.5``, clamped to the edge rows.
    """
    image = np.asarray(image, np.float32)
    h, w = image.shape[:2]

    def axis(n_out, n_in):
        x = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0, n_in - 1)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n_in - 2, 0))
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, (x - i0).astype(np.float32)

    r0, r1, fr = axis(height, h)
    c0, c1, fc = axis(width, w)
    extra = (1,) * (image.ndim - 2)
    fr = fr.reshape((-1, 1) + extra)
    fc = fc.reshape((1, -1) + extra)
    top = image[r0][:, c0] * (1 - fc) + image[r0][:, c1] * fc
    bottom = image[r1][:, c0] * (1 - fc) + image[r1][:, c1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float32)
