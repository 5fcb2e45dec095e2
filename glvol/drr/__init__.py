"""Differentiable DRRs for 2D/3D registration: geometry, float64 reference, similarity, mTRE (thesis 5.1–5.5).

* :class:`CArm` — C-arm projective geometry (detector, SDD, SID, placement), JSON file form.
* :class:`Pose` — rigid pose x = (t_x, t_y, t_z, φ, θ, ψ), R = R_ψ R_θ R_φ (thesis 5.2).
* :class:`AttenuationVolume`, :func:`hu_to_mu`, :class:`Spectrum` — μ from HU, mono/poly X-rays;
  every DRR samples a volume with its air border (:meth:`AttenuationVolume.with_air_border`).
* :func:`drr` — Alg. 3 in float64 numpy; :func:`simulate_xray` (Eq. 5.2); :func:`ncc` (Eq. 5.4),
  :func:`distance` and :func:`cost` (Eq. 5.1), :func:`cost_gradient` (central differences).
* :func:`mtre`, :func:`sample_starts`, :func:`capture_range` — evaluation after van de Kraats (thesis 5.5).

See docs/drr.md for the conventions; its test objects (:func:`~glvol.phantoms.pelvis_ct`,
:func:`~glvol.phantoms.pyramid_object`) are in :mod:`glvol.phantoms`.
"""
from .attenuation import AIR_BORDER_VOXELS, DEFAULT_SPECTRUM, AttenuationVolume, Spectrum, hu_to_mu, mu_water
from .carm import CArm, carm_orientation
from .mtre import Starts, capture_range, mtre, roi_centre, roi_points, sample_starts
from .pose import Pose, rotation_matrix, sample_offsets
from .reference import (DRR, OMEGA_RIM_VOXELS, cost, cost_gradient, distance, drr, log_convert, ncc, numeric_gradient,
                        ray_box_intervals, simulate_xray, trilinear)

__all__ = [
    "CArm", "carm_orientation", "Pose", "rotation_matrix", "sample_offsets", "AttenuationVolume", "AIR_BORDER_VOXELS",
    "OMEGA_RIM_VOXELS", "Spectrum",
    "DEFAULT_SPECTRUM", "hu_to_mu", "mu_water", "DRR", "drr", "ray_box_intervals", "trilinear", "simulate_xray",
    "log_convert", "ncc", "distance", "cost", "numeric_gradient", "cost_gradient", "mtre", "roi_points",
    "roi_centre", "sample_starts", "Starts", "capture_range",
]
