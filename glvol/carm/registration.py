"""2D/3D registration started from the target's C-arm poses (thesis 7.3): pose each view from the plate,
mask the beads, register the CT with glvol's AD registration.

"Visible beads are masked out for subsequent registration" (7.2): the CT's DRR holds no beads, so
their pixels would pull NCC towards nothing. :func:`glvol.register` weighs every pixel of Ω, so
the X-ray is made to look like what the DRR can explain (:func:`bead_free_xray`):

* undistorted (:meth:`Distortion.undistort_image`): the registration's DRR is a pinhole image;
* the plate subtracted: with the pose known, its slab's line integral is exact
  (:func:`plate_line_integral`), and the log image is additive in line integrals;
* the beads *inpainted* (``cv2.inpaint``, Telea) from their surroundings — the anatomy there,
  interpolated over a bead's 3–5 px, instead of the steel;
* cut to the largest square inside the image intensifier's circle (the C-arm's detector cut to
  it, the principal point moved), and pixels without photons there (behind the probe's metal)
  inpainted too, with a margin (:data:`METAL_MARGIN_PX`: the metal's partly attenuating edge is no
  more in the CT than the metal). :func:`glvol.register` weighs every pixel its DRR covers: with the log image's
  clamp value outside the circle (≈ 10 against 3–7 inside) NCC measured the circle (from the true
  pose: mTRE 0 → 114 mm); a constant there still pulls (the DRR's variation in the corners enters
  NCC's sums) — 0.29 mm from the truth on one case, 24 mm on another; only pixels inside the field
  are free of that.

Inpainting is a guess: over a probe's shadow (thousands of pixels) it is a smooth surface where the
DRR shows anatomy, and NCC weighs that disagreement like any other. Without a pixel mask in
:func:`glvol.register` (its Ω is the pixels the DRR covers; leaving pixels out would take a weight
in the GPU's NCC sums, ``glsl/drr/``), the holes are *refilled* (:func:`refill_holes`): after the
first registration, every inpainted pixel gets the DRR at the pose found, in the X-ray's scale
(a · DRR + b fitted on the other pixels), and the registration runs again from that pose
(``refill_rounds``). At the truth the refilled pixels agree with the DRR, so they pull towards
nothing; away from it they pull only towards the previous result while the X-ray's own pixels pull
towards the truth — a fixed-point iteration that removes most of the inpainting's bias.

Per case (:func:`register_from_target`): the C-arm of every view from
:func:`glvol.carm.image_pose.pose_from_image` (the world is the simulation's, the target placed by
``world_from_target`` — in the clinic the target's frame itself), the X-rays undistorted and
bead-free, optionally binned, then :func:`glvol.register` from an initial CT pose ``offset`` away
from the truth (the patient lying roughly where expected on the table) — mTRE against the truth.
"""
from __future__ import annotations

import time

import numpy as np

from .. import validation
from ..drr.carm import CArm
from ..drr.pose import Pose
from ..errors import TargetDecodeError
from .image_pose import ImagePose, pose_from_image
from .simulate import SimulatedView

__all__ = ["bead_free_xray", "bead_free_xray_and_holes", "refill_holes", "plate_line_integral", "register_from_target"]

#: Registrations again with the inpainted pixels refilled from the DRR at the last result (:func:`refill_holes`).
REFILL_ROUNDS = 1
#: Radius of the inpainting neighbourhood, pixels.
INPAINT_RADIUS_PX = 3.0
#: Margin inpainted around pixels without photons (the metal's partly attenuating edge), pixels: 12 px (5.4 mm
#: on the 9" detector) took three probe cases from 47 / 68 / 84 mm to 0.56 / 1.4 / 0.94 mm mTRE; 30 px did not do
#: better (0.74 / 1.5 / 1.1).
METAL_MARGIN_PX = 12.0


def plate_line_integral(result: ImagePose) -> np.ndarray:
    """The acrylic slab's line integral on the solved C-arm's pinhole pixels, (rows, columns): μ · chord of the
    plate's box (no beads), to subtract from a log image — the CT's DRR holds no plate."""
    from .chords import box_chord
    from .materials import ACRYLIC

    validation.instance(result, "plate_line_integral result", ImagePose)
    target_from_world = np.linalg.inv(result.world_from_target)
    origins, directions, lengths = result.carm.rays()
    o = origins @ target_from_world[:3, :3].T + target_from_world[:3, 3]
    d = directions @ target_from_world[:3, :3].T
    lo, hi = result.target.plate_bounds_mm()
    return ACRYLIC.mu() * box_chord(o, d, lo, hi, lengths)


def _field_square(signal: np.ndarray, binning: int) -> tuple:
    """(row slice, column slice) of the largest square inside the field's circle (the signal's bounding box's
    inscribed circle), its side a multiple of ``binning``."""
    rows, cols = np.flatnonzero(signal.any(axis=1)), np.flatnonzero(signal.any(axis=0))
    if rows.size == 0:
        return slice(0, 0), slice(0, 0)
    cy, cx = (rows[0] + rows[-1] + 1) / 2.0, (cols[0] + cols[-1] + 1) / 2.0
    radius = min(rows[-1] + 1 - rows[0], cols[-1] + 1 - cols[0]) / 2.0
    side = int(np.floor(np.sqrt(2.0) * radius - 2.0)) // binning * binning  # two pixels of the rim's interpolation
    r0, c0 = int(round(cy - side / 2.0)), int(round(cx - side / 2.0))
    r0, c0 = max(r0, 0), max(c0, 0)
    side = min(side, signal.shape[0] - r0, signal.shape[1] - c0) // binning * binning
    return slice(r0, r0 + side), slice(c0, c0 + side)


def bead_free_xray(view_image, result: ImagePose, distortion, binning: int = 1,
                   metal_margin_px: float = METAL_MARGIN_PX) -> tuple:
    """The X-ray for the registration and its C-arm: (image, carm) of :func:`bead_free_xray_and_holes`."""
    return bead_free_xray_and_holes(view_image, result, distortion, binning, metal_margin_px)[:2]


def bead_free_xray_and_holes(view_image, result: ImagePose, distortion, binning: int = 1,
                             metal_margin_px: float = METAL_MARGIN_PX) -> tuple:
    """The X-ray for the registration (module docstring) and its C-arm.

    Parameters
    ----------
    view_image : (rows, columns) float
        The detector image (distorted, log-converted).
    result : ImagePose
        Its pose from the target (gives the C-arm and the bead mask).
    distortion : Distortion
    binning : int, default 1
        Pixels binned per side (an image-pyramid level, thesis 5.4.1).
    metal_margin_px : float
        Pixels without photons (behind metal) are inpainted with this margin around them: the metal's
        edge, where it attenuates partly, is not in the CT either.

    Returns
    -------
    image : (side, side) float64
        Undistorted, the plate subtracted, beads inpainted, cut to the square inside the field of
        view, pixels without photons there (behind metal) inpainted too with ``metal_margin_px``, binned.
    carm : CArm
        The solved C-arm of that square: the detector cut (principal point moved) and binned.
    holes : (side, side) bool
        The pixels inpainted (beads, metal and their margins; binned: any of the block).
    """
    import cv2

    from .detect import signal_mask

    validation.instance(result, "bead_free_xray result", ImagePose)
    b = validation.integer(binning, "bead_free_xray binning", lo=1)
    carm = result.carm
    signal = distortion.undistort_image(signal_mask(view_image).astype(np.float64), carm, "nearest") > 0.5
    image = distortion.undistort_image(view_image, carm) - plate_line_integral(result)
    mask = distortion.undistort_image(result.bead_mask().astype(np.float64), carm, "nearest") > 0.5
    rows, cols = _field_square(signal, b)
    if rows.stop - rows.start < 8 * b:
        raise TargetDecodeError(f"bead_free_xray: the field of view holds no square of {8 * b} pixels")
    image, mask, signal = image[rows, cols], mask[rows, cols], signal[rows, cols]
    margin = validation.number(metal_margin_px, "bead_free_xray metal_margin_px", lo=0.0, unit="px")
    k = 2 * int(np.ceil(margin)) + 1
    metal = cv2.dilate((~signal).astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    hole = cv2.dilate((mask | metal).astype(np.uint8), np.ones((3, 3), np.uint8))
    out = cv2.inpaint(image.astype(np.float32), hole, INPAINT_RADIUS_PX, cv2.INPAINT_TELEA).astype(np.float64)
    u0, v0 = carm.principal_point_px
    carm = CArm((out.shape[1], out.shape[0]), carm.pixel_spacing_mm, carm.source_to_detector_mm,
                carm.source_to_isocentre_mm, (u0 - cols.start, v0 - rows.start), carm.world_from_carm)
    holes = hole.astype(bool)
    if b > 1:
        h, w = out.shape
        out = out.reshape(h // b, b, w // b, b).mean(axis=(1, 3))
        holes = holes.reshape(h // b, b, w // b, b).any(axis=(1, 3))
        carm = carm.binned(b)
    return out, carm, holes


def refill_holes(xray: np.ndarray, holes: np.ndarray, drr: np.ndarray) -> np.ndarray:
    """``xray`` with its ``holes`` filled by the DRR at a registered pose, mapped a · drr + b by least squares over the
    other pixels (NCC ignores a and b): what the X-ray would show there if that pose were right (module docstring)."""
    keep = ~holes & np.isfinite(drr)
    if keep.sum() < 16 or not holes.any():
        return xray
    a, b = np.polyfit(drr[keep], xray[keep], 1)
    return np.where(holes, a * drr + b, xray)


def register_from_target(ct, views, offset_x, binning: int = 2, metal_margin_px: float = METAL_MARGIN_PX,
                         refill_rounds: int = REFILL_ROUNDS, **register_options) -> dict:
    """Pose every view from the target, then register the CT from ``offset_x`` away from the truth.

    Parameters
    ----------
    ct : glvol.scene.Volume (HU) or AttenuationVolume
        The CT the views were simulated with (its truth pose: :meth:`Pose.centred`, x = 0).
    views : sequence of SimulatedView
        Two or more views of one case.
    offset_x : (6,) float
        Initial pose x (mm, rad) against the truth x = 0.
    binning : int, default 2
        Binning of the X-rays before the registration.
    refill_rounds : int, default :data:`REFILL_ROUNDS`
        Registrations again from the last result with the inpainted pixels refilled from the DRR at that result
        (:func:`refill_holes`); 0: one registration of the inpainted X-rays.
    **register_options
        Passed to :func:`glvol.register` (``levels``, ``gradient`` …).

    Returns
    -------
    dict
        ``outcome`` ("registered" or "refused" with ``reason``), ``pose_time_s`` (all views),
        ``registration_time_s``, ``initial_mtre_mm``, ``final_mtre_mm``, ``carm_source_errors_mm``.
    """
    from .. import register
    from ..drr.attenuation import AttenuationVolume

    views = list(views)
    for v in views:
        validation.instance(v, "register_from_target view", SimulatedView)
    x0 = validation.vector(offset_x, "register_from_target offset_x", 6)
    rounds = validation.integer(refill_rounds, "register_from_target refill_rounds", lo=0)
    mu = ct if isinstance(ct, AttenuationVolume) else AttenuationVolume.from_hu(ct)
    t0 = time.perf_counter()
    xrays, carms, holes, source_errors = [], [], [], []
    for v in views:
        try:
            result = pose_from_image(v.image, v.carm, v.target, v.distortion, v.world_from_target)
        except TargetDecodeError as exc:
            return {"outcome": "refused", "reason": str(exc), "pose_time_s": time.perf_counter() - t0}
        image, carm, hole = bead_free_xray_and_holes(v.image, result, v.distortion, binning, metal_margin_px)
        xrays.append(image)
        carms.append(carm)
        holes.append(hole)
        source_errors.append(float(np.linalg.norm(result.carm.source_world - v.carm.source_world)))
    pose_time = time.perf_counter() - t0
    truth = Pose.centred(mu)
    t0 = time.perf_counter()
    reg = register(mu, xrays, carms, Pose.centred(mu, x0), truth=truth, **register_options)
    initial, rounds_mtre, evaluations = reg.initial_mtre_mm, [reg.final_mtre_mm], reg.evaluations
    if rounds and any(h.any() for h in holes):
        from ..drr.gpu import DrrRenderer

        renderer = DrrRenderer(mu)
        try:
            for _ in range(rounds):
                filled = [refill_holes(j, h, renderer.render(c, reg.pose).line_integral)
                          for j, h, c in zip(xrays, holes, carms)]
                reg = register(mu, filled, carms, reg.pose, truth=truth, **register_options)
                rounds_mtre.append(reg.final_mtre_mm)
                evaluations += reg.evaluations
        finally:
            renderer.release()
    return {"outcome": "registered", "pose_time_s": pose_time, "registration_time_s": time.perf_counter() - t0,
            "initial_mtre_mm": initial, "final_mtre_mm": reg.final_mtre_mm, "mtre_per_round_mm": rounds_mtre,
            "carm_source_errors_mm": source_errors, "evaluations": evaluations}
