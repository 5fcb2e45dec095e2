"""Exact chord lengths of rays through a sphere, a box and a cylinder (the X-ray line integrals of solids).

The line integral of a homogeneous solid along a ray is μ times the length of the ray inside it
(Eq. 5.3 with a constant μ): ∫ μ dr = μ · chord. For the bead target (steel spheres in an
acrylic slab) and the instruments of a simulated X-ray (an ultrasound-probe-like metal box, a
needle as a thin cylinder) these chords are closed-form, so their line integrals are exact to
rounding, at any resolution, and cost a few flops per ray — where a voxelized 2 mm ball would need
0.1 mm voxels to be located to a tenth of a pixel (docs/carm.md, "Simulated X-rays").

Every function takes rays ``p(t) = origin + t · direction`` with **unit** directions, t ≥ 0 the
distance from the source in mm, and clips the chord to t ∈ [0, length] (nothing attenuates behind
the source or beyond the detector). Arrays broadcast against each other.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sphere_chord", "box_chord", "cylinder_chord"]


def _clip(t_in, t_out, length):
    """max(0, min(t_out, length) − max(t_in, 0)), the part of [t_in, t_out] inside [0, length]."""
    hi = t_out if length is None else np.minimum(t_out, length)
    return np.maximum(hi - np.maximum(t_in, 0.0), 0.0)


def sphere_chord(origins, directions, centres, radius, length=None) -> np.ndarray:
    """Length of each ray inside a sphere, mm.

    Parameters
    ----------
    origins, directions : (..., 3) float
        Ray starts and unit directions.
    centres : (..., 3) float, mm
    radius : float or (...) float, mm
    length : (...) float, mm, optional
        Where each ray ends (default: never).

    Returns
    -------
    (...) float64
        ``2 sqrt(r² − q²)`` for a ray passing the centre at distance q < r (clipped to [0, length]), else 0.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    oc = np.asarray(centres, dtype=np.float64) - o
    b = np.sum(oc * d, axis=-1)  # t of the closest approach
    q2 = np.sum(oc * oc, axis=-1) - b * b
    h2 = np.asarray(radius, dtype=np.float64) ** 2 - q2
    h = np.sqrt(np.maximum(h2, 0.0))
    return np.where(h2 > 0.0, _clip(b - h, b + h, length), 0.0)


def box_chord(origins, directions, lo, hi, length=None) -> np.ndarray:
    """Length of each ray inside the axis-aligned box [lo, hi] (slab method), mm.

    Rays and box are in the same frame; transform the rays first for an oriented box. A ray
    parallel to a pair of faces is inside that slab for all t or for none.

    Parameters
    ----------
    origins, directions : (..., 3) float
    lo, hi : (3,) float, mm
        Opposite corners, lo < hi.
    length : (...) float, mm, optional

    Returns
    -------
    (...) float64
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    parallel = d == 0.0
    inside = (o >= lo) & (o <= hi)
    near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(axis=-1)
    far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=-1)
    return np.where(far > near, _clip(near, far, length), 0.0)


def cylinder_chord(origins, directions, start, end, radius, length=None) -> np.ndarray:
    """Length of each ray inside the solid cylinder of ``radius`` around the segment start–end, mm.

    The infinite cylinder |(p − start) × â| ≤ r (â the unit axis) clipped by the two end planes.

    Parameters
    ----------
    origins, directions : (..., 3) float
    start, end : (3,) float, mm
        Centres of the end faces.
    radius : float, mm
    length : (...) float, mm, optional

    Returns
    -------
    (...) float64
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    a0 = np.asarray(start, dtype=np.float64)
    axis = np.asarray(end, dtype=np.float64) - a0
    height = float(np.linalg.norm(axis))
    axis = axis / height
    w = o - a0
    # along the axis: s(t) = w·â + t d·â must lie in [0, height]
    s0, s1 = w @ axis, d @ axis
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = -s0 / s1, (height - s0) / s1
    parallel = s1 == 0.0
    inside_axis = (s0 >= 0.0) & (s0 <= height)
    slab_in = np.where(parallel, np.where(inside_axis, -np.inf, np.inf), np.minimum(ta, tb))
    slab_out = np.where(parallel, np.where(inside_axis, np.inf, -np.inf), np.maximum(ta, tb))
    # across the axis: |w⊥ + t d⊥|² ≤ r²
    wp = w - s0[..., None] * axis
    dp = d - s1[..., None] * axis
    a = np.sum(dp * dp, axis=-1)
    b = np.sum(wp * dp, axis=-1)
    c = np.sum(wp * wp, axis=-1) - float(radius) ** 2
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tube_in = np.where(a > 0.0, (-b - root) / a, np.where(c <= 0.0, -np.inf, np.inf))
        tube_out = np.where(a > 0.0, (-b + root) / a, np.where(c <= 0.0, np.inf, -np.inf))
    hit = (disc > 0.0) | (a == 0.0)
    t_in = np.maximum(slab_in, tube_in)
    t_out = np.minimum(slab_out, tube_out)
    return np.where(hit & (t_out > t_in), _clip(t_in, t_out, length), 0.0)
