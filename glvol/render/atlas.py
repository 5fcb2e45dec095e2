"""The volume texture atlas and the transfer-function table (thesis 3.2.5).

All volumes live in one normalized 16-bit 3D texture. Each volume occupies a
slot of (n + 2) voxels per axis: its data plus one duplicated border voxel on
every side, so hardware trilinear filtering clamps at the volume edge and the
inner loop needs no coordinate clamping. Slots are placed by a shelf packer
(rows along x, rows stacked in y, layers in z) within the device's 3D texture
size. Values are stored as ``w = (v - lo) / (hi - lo)`` quantized to 16 bits
(uint8 data is exact; a 4096 HU range resolves 0.06 HU), computed in float64: float32 data
near +-3.4e38 would overflow ``v - lo`` in float32.

The slot border only serves the hardware filter inside the box of whole voxels. A sample
beyond it (a leaf whose boundary mesh reaches past its volume's box) is clamped to the
slot's voxel centres in the ray kernel (``glsl/lib/segment.glsl``), so it reads the edge
voxel as the rendering model's clamp-to-edge asks, whatever lies next to the slot.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import DeviceLimitError
from ..scene.transfer import TABLE_SIZE, TransferFunction
from ..scene.volume import Volume
from .memory import allocate

BORDER = 1
#: Bytes per voxel of the gradient atlas (RGB16F) and of the value atlas (R16).
GRADIENT_TEXEL_BYTES = 6
VALUE_TEXEL_BYTES = 2


@dataclass
class AtlasSlot:
    """Where one volume lives in the atlas: texel origin of its slot (border included)."""

    origin: tuple
    volume: Volume  # the volume as stored (downsampled when the device forced it)
    downsample: int = 1


def downsample_volume(volume: Volume, factor: int) -> Volume:
    """Block-average by ``factor`` per axis; the affine keeps the block centres in place."""
    n = np.asarray(volume.shape)
    m = np.maximum(n // factor, 1)
    d = volume.data[: m[0] * factor, : m[1] * factor, : m[2] * factor].astype(np.float32)
    d = d.reshape(m[0], factor, m[1], factor, m[2], factor).mean(axis=(1, 3, 5))
    # New voxel q covers old voxels q*f .. q*f + f - 1: centre at old index q*f + (f - 1)/2.
    old_from_new = np.diag([factor, factor, factor, 1.0])
    old_from_new[:3, 3] = (factor - 1) / 2.0
    return Volume(d.astype(np.float32), object_from_voxel=volume.object_from_voxel @ old_from_new, name=f"{volume.name}/{factor}")


def pack_shelves(sizes, limit: int):
    """Shelf packing of boxes ``sizes`` (k, 3) into a cube of edge ``limit``.

    Returns (origins (k, 3), atlas size (3,)) or raises DeviceLimitError.
    """
    sizes = np.asarray(sizes, dtype=np.int64).reshape(-1, 3)
    order = sorted(range(len(sizes)), key=lambda i: (-sizes[i][2], -sizes[i][1], -sizes[i][0]))
    origins = np.zeros_like(sizes)
    x = y = z = row_h = layer_d = 0
    extent = np.zeros(3, dtype=np.int64)
    for i in order:
        w, h, d = sizes[i]
        if max(w, h, d) > limit:
            raise DeviceLimitError(f"a volume slot of {sizes[i].tolist()} texels exceeds the device 3D texture size {limit}")
        if x + w > limit:
            x, y, row_h = 0, y + row_h, 0
        if y + h > limit:
            x, y, z, row_h, layer_d = 0, 0, z + layer_d, 0, 0
        if z + d > limit:
            total = int(np.prod(sizes, axis=1).sum())
            raise DeviceLimitError(
                f"{len(sizes)} volumes ({total / 2**20:.0f} Mi voxels with borders) do not fit one "
                f"{limit}^3 atlas; use fewer or smaller volumes"
            )
        origins[i] = (x, y, z)
        x += w
        row_h, layer_d = max(row_h, h), max(layer_d, d)
        extent = np.maximum(extent, origins[i] + sizes[i])
    return origins, extent


#: Voxels normalized per float64 block: bounds the temporaries of a large volume to ~100 MB.
NORMALIZE_BLOCK_VOXELS = 1 << 22


def normalized_values(values, value_range) -> np.ndarray:
    """``w = (v - lo) / (hi - lo)`` of ``values`` (any shape and real dtype), float64.

    Computed in float64 (the difference of float32 values near +-3.4e38 overflows float32).
    ``value_range`` is :attr:`Volume.value_range`, whose ``min + 1`` for a constant volume
    rounds back to ``min`` beyond ``|min| = 2^53``: then w = 0.
    """
    lo, hi = value_range
    span = hi - lo if hi > lo else 1.0
    return (np.asarray(values, np.float64) - lo) / span


def slot_texels_upload_order(volume: Volume) -> np.ndarray:
    """The 16-bit texels of ``volume``'s atlas slot in upload order: (k, j, i) C-contiguous,
    ``n + 2 BORDER`` per axis, the normalized value w quantized to 16 bits with the edge voxel
    duplicated into the border. Normalized in blocks of slices, so a large volume needs no
    float copy of itself."""
    n = np.asarray(volume.shape)
    b = BORDER
    out = np.empty(tuple(n[::-1] + 2 * b), np.uint16)
    slices = max(1, NORMALIZE_BLOCK_VOXELS // int(n[0] * n[1]))
    for k0 in range(0, int(n[2]), slices):
        w = normalized_values(volume.data[:, :, k0:k0 + slices], volume.value_range)
        out[b + k0:b + k0 + w.shape[2], b:-b, b:-b] = np.round(np.clip(w, 0.0, 1.0) * 65535.0).astype(np.uint16).transpose(2, 1, 0)
    for axis in range(3):  # the edge voxel into the border, axis by axis (corners included)
        edge = [slice(None)] * 3
        for side, source in ((slice(0, b), b), (slice(-b, None), -b - 1)):
            edge[axis] = side
            out[tuple(edge)] = np.take(out, [source], axis=axis)
    return out


def slot_texels(volume: Volume) -> np.ndarray:
    """The 16-bit texels of ``volume``'s atlas slot, indexed (i, j, k): a view of
    :func:`slot_texels_upload_order`."""
    return slot_texels_upload_order(volume).transpose(2, 1, 0)


def downsample_factor(shape, max_size: int) -> int:
    """The power of two by which a volume of ``shape`` is block-averaged to fit a slot of the
    device's 3D texture size (1: it fits)."""
    factor = 1
    while max(shape) // factor + 2 * BORDER > max_size:
        factor *= 2
    return factor


def stored_shape(shape, factor: int) -> tuple:
    """Shape of a volume after :func:`downsample_volume` by ``factor``."""
    return tuple(int(m) for m in np.maximum(np.asarray(shape) // factor, 1))


@dataclass(eq=False)
class VolumeAtlas:
    """The packed 3D texture of a scene's distinct volumes (by identity)."""

    texture: object
    size: tuple
    slots: dict  # id(original Volume) -> AtlasSlot
    log: list = field(default_factory=list)

    @classmethod
    def build(cls, ctx, volumes, max_size: int, exact: bool = False) -> "VolumeAtlas":
        unique = list({id(v): v for v in volumes}.values())
        log = []
        stored = []
        for v in unique:
            factor = downsample_factor(v.shape, max_size)
            if factor > 1:
                msg = (f"volume {v.name!r} {v.shape} exceeds the device 3D texture size {max_size}: "
                       f"downsampled by {factor}")
                if exact:
                    raise DeviceLimitError(msg.replace("downsampled by", "would need downsampling by") + " (exact rendering asked)")
                warnings.warn(msg, stacklevel=3)
                log.append(msg)
                stored.append((v, downsample_volume(v, factor), factor))
            else:
                stored.append((v, v, 1))
        if not stored:
            tex = ctx.texture3d((1, 1, 1), 1, np.zeros(1, np.uint16).tobytes(), dtype="nu2")
            return cls(tex, (1, 1, 1), {}, log)
        sizes = [np.asarray(s.shape) + 2 * BORDER for _, s, _ in stored]
        origins, extent = pack_shelves(sizes, max_size)
        size = tuple(int(e) for e in extent)
        tex = allocate(ctx, f"the volume atlas ({'x'.join(map(str, size))} 16-bit texels)", int(np.prod(size)) * VALUE_TEXEL_BYTES,
                       lambda: ctx.texture3d(size, 1, dtype="nu2"))
        tex.filter = (0x2601, 0x2601)  # GL_LINEAR: hardware trilinear interpolation
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        slots = {}
        for (orig, vol, factor), origin in zip(stored, origins):
            # Texture x runs along voxel index i: upload in (k, j, i) C order.
            texels = slot_texels_upload_order(vol)
            tex.write(texels, viewport=(int(origin[0]), int(origin[1]), int(origin[2]), *texels.shape[::-1]))
            slots[id(orig)] = AtlasSlot(tuple(int(o) for o in origin), vol, factor)
        return cls(tex, size, slots, log)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.size)) * VALUE_TEXEL_BYTES

    def atlas_from_voxel(self, volume: Volume) -> np.ndarray:
        """Voxel index of the stored volume -> normalized atlas texture coordinate."""
        slot = self.slots[id(volume)]
        m = np.diag([1.0 / s for s in self.size] + [1.0])
        # Voxel centre p sits at texel origin + BORDER + p, whose centre is at + 0.5.
        m[:3, 3] = (np.asarray(slot.origin, float) + BORDER + 0.5) / np.asarray(self.size, float)
        return m

    def release(self):
        self.texture.release()


@dataclass(eq=False)
class TransferTable:
    """All transfer functions of a scene as rows of one RGBA float texture."""

    texture: object
    rows: dict  # id(TransferFunction) -> row

    @classmethod
    def build(cls, ctx, tfs) -> "TransferTable":
        unique = list({id(t): t for t in tfs}.values()) or [TransferFunction([[0, 0, 0, 0, 0], [1, 0, 0, 0, 0]])]
        table = np.stack([t.table(TABLE_SIZE) for t in unique])  # (rows, TABLE_SIZE, 4)
        tex = ctx.texture((TABLE_SIZE, len(unique)), 4, np.ascontiguousarray(table, np.float32).tobytes(), dtype="f4")
        tex.filter = (0x2601, 0x2601)
        tex.repeat_x = tex.repeat_y = False
        return cls(tex, {id(t): i for i, t in enumerate(unique)})

    def release(self):
        self.texture.release()


def central_gradient(w: np.ndarray) -> np.ndarray:
    """Central-difference gradient of ``w`` in voxel units, as ``atlasGradient`` computes it.

    Parameters
    ----------
    w : (nx, ny, nz) float
        Normalized values at the voxel centres.

    Returns
    -------
    (nx, ny, nz, 3) float32
        ``0.5 (w[p + e_a] - w[p - e_a])`` per axis a (dw per voxel), the taps clamped to the
        volume (the edge voxel replicated), the GPU's clamp to the slot's voxel centres.
    """
    w = np.asarray(w, np.float32)
    g = np.empty(w.shape + (3,), np.float32)
    for axis in range(3):
        n = w.shape[axis]
        ahead = np.take(w, np.minimum(np.arange(n) + 1, n - 1), axis=axis)
        behind = np.take(w, np.maximum(np.arange(n) - 1, 0), axis=axis)
        g[..., axis] = 0.5 * (ahead - behind)
    return g


@dataclass(eq=False)
class GradientAtlas:
    """Precomputed gradients of every atlas slot (``RenderOptions.gradients = "precomputed"``).

    An RGB16F 3D texture of the size of the value atlas with the same slots (the value atlas's
    packing, :attr:`VolumeAtlas.slots`): texel = the central-difference gradient
    (:func:`central_gradient`) of the 16-bit values at that voxel centre, the border voxel a copy
    of the edge voxel's gradient. Sampled trilinearly; central differences at +-1 voxel commute
    with trilinear interpolation, so inside the box of voxel centres this is the same gradient
    as ``atlasGradient``'s six fetches up to float16 rounding (in the outer half voxel, the edge
    voxel's gradient). Memory: :data:`GRADIENT_TEXEL_BYTES` = 6 bytes per texel, 3x the 16-bit value atlas
    (4x the memory of the value atlas alone; 8x that of 8-bit source data).
    """

    texture: object
    size: tuple

    @classmethod
    def build(cls, ctx, atlas: VolumeAtlas) -> "GradientAtlas":
        tex = allocate(ctx, f"the gradient atlas ({'x'.join(map(str, atlas.size))} RGB16F texels)",
                       int(np.prod(atlas.size)) * GRADIENT_TEXEL_BYTES, lambda: ctx.texture3d(atlas.size, 3, dtype="f2"))
        tex.filter = (0x2601, 0x2601)  # GL_LINEAR
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        for slot in atlas.slots.values():
            w = slot_texels(slot.volume)[BORDER:-BORDER, BORDER:-BORDER, BORDER:-BORDER] / np.float32(65535.0)
            g = np.pad(central_gradient(w), [(BORDER, BORDER)] * 3 + [(0, 0)], mode="edge").astype(np.float16)
            # Texture x runs along voxel index i: upload in (k, j, i) C order, 3 halves per texel.
            tex.write(np.ascontiguousarray(g.transpose(2, 1, 0, 3)).tobytes(),
                      viewport=(*slot.origin, *g.shape[:3]))
        return cls(tex, tuple(atlas.size))

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.size)) * GRADIENT_TEXEL_BYTES

    def release(self):
        self.texture.release()
