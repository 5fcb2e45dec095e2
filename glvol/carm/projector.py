"""The bead target's X-ray line integral, exactly: the acrylic slab plus every steel ball it holds.

For a ray (target frame, unit direction), the line integral of the target is

    L = μ_acrylic · chord(plate box) + (μ_steel − μ_acrylic) · Σ_beads chord(sphere)

(Eq. 5.3 for piecewise-constant μ): the beads sit inside the plate's box (:meth:`BeadTarget.
plate_mesh`: holes not cut), so each replaces the acrylic it displaces. Line integrals add, so
the X-ray of the target below a patient is this L plus the CT's DRR line integral, where the CT
holds air (μ ≈ 0) around the plate.

Which beads a ray can meet is found without a search: where the ray crosses a face's bead-centre
plane z_f, only the nearest line of that face and the two positions around the crossing are
within reach of a ball (a ray tilted by θ from the normal moves R tan θ across a ball's depth;
with R (1 + tan θ) < pitch no third position is reachable). So four spheres per ray, for rays
within ``atan(pitch / R − 1)`` (76° for the default target) of the plate normal; more oblique
rays are refused.
"""
from __future__ import annotations

import numpy as np

from .. import validation
from ..drr.attenuation import DEFAULT_EFFECTIVE_KEV
from ..errors import ValidationError
from .chords import box_chord, sphere_chord
from .materials import ACRYLIC, STEEL
from .target import BeadTarget

__all__ = ["target_line_integral"]


def _rays(origins, directions, what):
    o = validation.real_array(origins, f"{what} origins", "an (..., 3) array of ray starts (mm)")
    d = validation.real_array(directions, f"{what} directions", "an (..., 3) array of unit ray directions")
    if o.shape[-1:] != (3,) or d.shape[-1:] != (3,):
        raise ValidationError(f"{what}: origins and directions must have shape (..., 3), got {o.shape} and {d.shape}")
    o, d = np.broadcast_arrays(o, d)
    return o, d


def target_line_integral(target: BeadTarget, origins, directions, length=None,
                         energy_kev: float = DEFAULT_EFFECTIVE_KEV) -> np.ndarray:
    """∫ μ dr of the plate and its beads along rays given in the target frame (module docstring).

    Parameters
    ----------
    target : BeadTarget
    origins, directions : (..., 3) float
        Ray starts (mm) and unit directions, target frame.
    length : (...) float, mm, optional
        Where each ray ends (the detector); default never.
    energy_kev : float, default 60
        Energy at which μ of acrylic and steel is taken (NIST, :mod:`glvol.carm.materials`).

    Returns
    -------
    (...) float64
        Dimensionless line integrals.

    Raises
    ------
    glvol.errors.ValidationError
        Bad shapes, or a ray too oblique to the plate for the four-sphere search.
    """
    target = validation.instance(target, "target_line_integral target", BeadTarget)
    o, d = _rays(origins, directions, "target_line_integral")
    energy = validation.number(energy_kev, "target_line_integral energy_kev", lo=1.0, hi=1000.0, unit="keV")
    mu_plate = ACRYLIC.mu(energy)
    mu_bead = STEEL.mu(energy) - mu_plate
    lo, hi = target.plate_bounds_mm()
    plate_chord = box_chord(o, d, lo, hi, length)
    total = mu_plate * plate_chord

    r = target.bead_radius_mm
    dz = d[..., 2]
    through = np.abs(dz) > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(through, np.maximum(np.abs(d[..., 0]), np.abs(d[..., 1])) / np.abs(dz), np.inf)
    limit = target.pitch_mm / r - 1.0
    if np.any(slope[plate_chord > 0.0] >= limit):
        raise ValidationError(f"target_line_integral: rays meet the plate more than {np.degrees(np.arctan(limit)):.0f}° "
                              "off its normal; the four-sphere search needs steeper rays")
    grid_index = np.full(target.grid.shape, -1, dtype=np.int64)
    grid_index[target.grid == 1] = np.arange(target.bead_count)
    centres = target.beads_mm()
    lines_per_face = [(target.lines + 1 - f) // 2 for f in (0, 1)]
    for face in (0, 1):
        z = -r if face == 0 else -target.thickness_mm + r
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(through, (z - o[..., 2]) / np.where(through, dz, 1.0), 0.0)
        x = o[..., 0] + t * d[..., 0]
        y = o[..., 1] + t * d[..., 1]
        m = np.clip(np.round((y - face * target.face_shift_mm) / target.line_spacing_mm), 0, lines_per_face[face] - 1)
        line = (2 * m + face).astype(np.int64)
        c0 = np.floor(x / target.pitch_mm).astype(np.int64)
        for c in (c0, c0 + 1):
            on = through & (c >= 0) & (c < target.positions)
            bead = np.where(on, grid_index[line, np.clip(c, 0, target.positions - 1)], -1)
            hit = bead >= 0
            if not np.any(hit):
                continue
            chord = sphere_chord(o[hit], d[hit], centres[bead[hit]], r, None if length is None
                                 else np.broadcast_to(length, hit.shape)[hit])
            total[hit] += mu_bead * chord
    return total
