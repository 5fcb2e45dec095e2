"""Scene values the renderers refuse before drawing (docs/rendering-model.md, "Refused values").

A medical renderer may refuse an input; it may not draw a wrong picture without a word. Each
check here stands for a class of values that was accepted and came out black, empty or NaN:

* :func:`check_renderable` -- what no renderer can draw (the GPU renderers and the float64
  reference both call it): a transfer function whose values span more than float64 can
  subtract (``[-1e308, 1e308]``: every TF coordinate becomes NaN); a TF so wide that its
  4096-entry table cannot resolve the volume's value range while the TF changes inside it
  (``[-1e300, 0, 50, 1e300]`` on data in [0, 86]: the GPU draws one or two colours, and the
  reference's TF coordinate loses the data to rounding as well); and a boundary mesh that
  encloses no volume (its front and back faces coincide, so it is crossed as one group and
  draws nothing).
* :func:`check_gpu_representable` -- what the GPU's float32 records cannot hold, where the
  float64 reference still renders correctly: extinctions above :data:`MAX_EXTINCTION`
  (``unit_distance = 1e-300`` made ``1 / unit_distance`` infinite, and an infinite extinction
  composites as NaN) and a TF coordinate map beyond float32.

Every message names the leaf, the offending value and the fix.
"""
from __future__ import annotations

import numpy as np

from ..errors import MeshError, SceneError
from ..scene.transfer import TABLE_SIZE

#: Largest extinction (1/mm) the GPU accepts: a sum of one per leaf (65535 at most) times the
#: largest table entry (-ln 1e-6 = 13.8) and a colour stays finite in float32 (3.4e38).
#: Physically it is opaque after 1e-30 mm.
MAX_EXTINCTION = 1e30
#: Largest magnitude of the TF coordinate map's scale and bias (float32's largest finite value).
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: A mesh whose enclosed volume is below this fraction of its bounding box's is taken as flat.
FLAT_VOLUME_FRACTION = 1e-12
#: A TF that changes by more than this (colour or alpha, 8-bit display resolution) across a
#: volume's value range must be resolved by its table.
VISIBLE_CHANGE = 1.0 / 256.0


def check_renderable(scene) -> None:
    """Raise :class:`~glvol.errors.SceneError` for what no renderer can draw (module docstring)."""
    for leaf in scene.leaves():
        if leaf.is_volume:
            tf = leaf.transfer_function
            d0, d1 = tf.domain
            with np.errstate(over="ignore"):
                width = np.float64(d1) - np.float64(d0)
            if not np.isfinite(width):
                raise SceneError(
                    f"leaf {leaf.name!r}: transfer function {tf.name!r} spans [{d0:g}, {d1:g}], wider than float64 can "
                    f"subtract (d1 - d0 = inf); drop the extreme points (outside its first and last value a TF holds "
                    f"its end colours), the volume's values lie in [{leaf.volume.value_range[0]:g}, "
                    f"{leaf.volume.value_range[1]:g}]")
            _check_table_resolves(leaf, tf, width)
        _check_encloses_volume(leaf)


def _check_encloses_volume(leaf) -> None:
    mesh = leaf.boundary
    lo, hi = mesh.bounds()
    extent = float(np.max(hi - lo))
    # The signed volume of the mesh scaled into the unit cube: V / extent^3, free of overflow.
    v = (mesh.vertices - 0.5 * (lo + hi)) / (extent if extent > 0 else 1.0)
    tri = v[mesh.faces.astype(np.int64)]
    fraction = abs(float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0))
    if extent == 0 or fraction <= FLAT_VOLUME_FRACTION:
        raise MeshError(
            f"leaf {leaf.name!r}: boundary mesh {mesh.name!r} encloses no volume ({fraction * extent**3:.3g} mm^3 "
            f"inside a bounding box of {(hi - lo).tolist()} mm); it would be drawn as nothing. A boundary must "
            "enclose a region: give the flat part a thickness")


def check_gpu_representable(order) -> None:
    """Raise :class:`~glvol.errors.SceneError` for what the GPU's float32 records cannot hold
    (module docstring); ``order`` are the leaves in GPU order."""
    from .records import tf_coordinate_map

    for leaf in order:
        if not leaf.is_volume:
            sigma = leaf.material.extinction
            if sigma > MAX_EXTINCTION:
                raise SceneError(
                    f"leaf {leaf.name!r}: material extinction {sigma:g} /mm is above the {MAX_EXTINCTION:g} /mm the GPU "
                    f"composites in float32 (opaque after {1 / MAX_EXTINCTION:g} mm); use {MAX_EXTINCTION:g} or less")
            continue
        tf = leaf.transfer_function
        unit = tf.unit_distance if tf.unit_distance is not None else leaf.world_step()
        if 1.0 / unit > MAX_EXTINCTION:
            raise SceneError(
                f"leaf {leaf.name!r}: transfer function {tf.name!r} unit_distance {unit:g} mm makes extinctions up to "
                f"{-np.log(1e-6) / unit:.3g} /mm, above the {MAX_EXTINCTION:g} /mm the GPU composites in float32; use a "
                f"unit_distance of {1 / MAX_EXTINCTION:g} mm or more (any opacity is opaque after that)")
        scale, bias = tf_coordinate_map(tf, leaf.volume)
        if not (abs(scale) <= FLOAT32_MAX and abs(bias) <= FLOAT32_MAX):
            raise SceneError(
                f"leaf {leaf.name!r}: transfer function {tf.name!r} over [{tf.domain[0]:g}, {tf.domain[1]:g}] maps the "
                f"volume's values [{leaf.volume.value_range[0]:g}, {leaf.volume.value_range[1]:g}] with a scale "
                f"{scale:.3g} and bias {bias:.3g} beyond float32; rescale the volume's values (or use a relative TF)")


def _check_table_resolves(leaf, tf, width) -> None:
    """The table entries the volume's values reach must resolve the TF where it changes visibly
    inside the volume's value range (``width``: the TF's d1 - d0)."""
    lo, hi = (0.0, 1.0) if tf.relative else leaf.volume.value_range
    if (hi - lo) / width * (TABLE_SIZE - 1) >= 1.0:
        return
    points = tf.points[:, 0]
    inside = points[(points > lo) & (points < hi)]
    rgba = tf.rgba(np.concatenate([[lo, hi], inside]))
    change = float(np.max(rgba.max(axis=0) - rgba.min(axis=0)))
    if change > VISIBLE_CHANGE:
        d0, d1 = tf.domain
        raise SceneError(
            f"leaf {leaf.name!r}: transfer function {tf.name!r} changes by {change:.3g} within the volume's values "
            f"[{lo:g}, {hi:g}], but its {TABLE_SIZE}-entry table over [{d0:g}, {d1:g}] has entries "
            f"{(d1 - d0) / (TABLE_SIZE - 1):.3g} apart: the volume would be drawn in one or two colours; narrow the TF's "
            "values to the data (outside its first and last value a TF holds its end colours)")
