"""C-arm calibration from X-rays of the bead target: seven intrinsics by ``cv2.calibrateCamera`` (thesis 7.1–7.2).

"This amounts to 7 intrinsic camera parameters: one for focal length, two for principal point,
two radial distortion coefficients and two tangential distortion coefficients" — OpenCV's model
with ``CALIB_FIX_ASPECT_RATIO`` (one focal length: the pixels' aspect is the detector's) and
``CALIB_FIX_K3`` (two radial terms), from "20–30 images" of the plate at different poses.

1. **Read** every view with the nominal intrinsics (:func:`glvol.carm.image_pose.read_target_image`:
   detection, lines, rectification, lattice, decode) — no pose is needed, and the rectification
   and the lattice tolerate the few per cent by which nominal intrinsics and an uncorrected
   distortion are off. Views that cannot be read are skipped, with the reason.
2. **Split** each view's correspondences at random: 75 % to fit, 25 % to test (the thesis's
   cross-validation of the reprojection error).
3. **Fit** ``cv2.calibrateCamera`` on the fitting points (the two bead planes are 8 mm apart, so
   the points are not coplanar and OpenCV needs the nominal intrinsics as its start,
   ``CALIB_USE_INTRINSIC_GUESS``); points farther than ``outlier_px`` from the fit are dropped and
   the fit repeated.
4. **Again**: the views are read once more with the fitted intrinsics and distortion (some that
   failed under the uncorrected distortion now decode), and the fit is repeated.
5. **Test**: the held-out points of every view, projected with the fitted intrinsics and that
   view's fitted pose: their mean and RMS error are the cross-validated reprojection error
   (thesis: 0.67–0.89 px).

The result is a :class:`CArm` (SDD = f · pixel spacing, the principal point; SID is not an
intrinsic and stays the nominal one) and a :class:`Distortion`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation
from ..drr.carm import CArm
from ..errors import TargetDecodeError, ValidationError
from .distortion import Distortion
from .image_pose import read_target_image
from .target import BeadTarget

__all__ = ["Calibration", "calibrate", "CALIBRATION_FORMAT", "MIN_VIEWS"]

#: Value of the ``format`` key of :meth:`Calibration.to_dict`.
CALIBRATION_FORMAT = "glvol.carm.calibration/1"
#: Fewest readable views :func:`calibrate` fits (7 intrinsics + 6 per view need a few views of ≥ 20 beads).
MIN_VIEWS = 5
#: Fewest correspondences a view needs to take part.
MIN_VIEW_POINTS = 12


@dataclass(frozen=True, eq=False)
class Calibration:
    """Intrinsics and distortion fitted to views of the target, with their cross-validated error.

    Attributes
    ----------
    carm : CArm
        The nominal detector with the fitted SDD and principal point.
    distortion : Distortion
        k1, k2, p1, p2 fitted (k3 = 0).
    rms_px : float
        RMS reprojection error over the fitting points (OpenCV's figure).
    cross_validated_px, cross_validated_rms_px : float
        Mean and RMS reprojection error of the held-out points.
    views : int
        Views used.
    fit_points, test_points : int
    skipped : list of str
        Why each unused view was left out (index: reason).
    """

    carm: CArm
    distortion: Distortion
    rms_px: float
    cross_validated_px: float
    cross_validated_rms_px: float
    views: int
    fit_points: int
    test_points: int
    skipped: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"format": CALIBRATION_FORMAT, "carm": self.carm.to_dict(), "distortion": self.distortion.to_dict(),
                "rms_px": self.rms_px, "cross_validated_px": self.cross_validated_px,
                "cross_validated_rms_px": self.cross_validated_rms_px, "views": self.views,
                "fit_points": self.fit_points, "test_points": self.test_points, "skipped": list(self.skipped)}


def _read(images, carm, target, distortion, field_masks, options):
    """(image points (distorted, CArm px), target points) per readable view, and the reasons of the others."""
    views, skipped = {}, []
    for i, image in enumerate(images):
        try:
            reading = read_target_image(image, carm, target, distortion,
                                        None if field_masks is None else field_masks[i], **options)
        except TargetDecodeError as exc:
            skipped.append(f"{i}: {exc}")
            continue
        if reading.point_index.size < MIN_VIEW_POINTS:
            skipped.append(f"{i}: {reading.point_index.size} correspondences, at least {MIN_VIEW_POINTS} needed")
            continue
        views[i] = (reading.detections.points_px[reading.point_index], target.beads_mm()[reading.bead_index])
    return views, skipped


def _fit(views, split, carm, k0, dist0, outlier_px):
    """cv2.calibrateCamera on the fitting points, outliers dropped once: (rms, K, dist, {view: (rvec, tvec)})."""
    import cv2

    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    keys = sorted(views)
    keep = {i: ~split[i] for i in keys}
    for _ in range(2):
        obj = [views[i][1][keep[i]].astype(np.float32) for i in keys]
        img = [views[i][0][keep[i]].astype(np.float32) for i in keys]
        rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (carm.width, carm.height), k0.copy(),
                                                         dist0.copy(), flags=flags, criteria=criteria)
        poses = {i: (r, t) for i, r, t in zip(keys, rvecs, tvecs)}
        for i in keys:
            projected, _ = cv2.projectPoints(views[i][1], *poses[i], k, dist)
            residual = np.linalg.norm(projected.reshape(-1, 2) - views[i][0], axis=1)
            keep[i] = ~split[i] & (residual <= outlier_px)
    return float(rms), k, dist.ravel(), poses, keep


def calibrate(images, carm: CArm, target: BeadTarget = None, field_masks=None, test_fraction: float = 0.25,
              seed: int = 0, outlier_px: float = 3.0, **read_options) -> Calibration:
    """The C-arm's intrinsics and distortion from X-rays of the target (module docstring).

    Parameters
    ----------
    images : sequence of (rows, columns) float
        Log-converted X-rays of the target at different poses (about 30).
    carm : CArm
        The nominal detector: size, pixel spacing, SDD, principal point (the start of the fit).
    target : BeadTarget, default ``BeadTarget()``
    field_masks : sequence of (rows, columns) bool, optional
    test_fraction : float, default 0.25
        Share of each view's correspondences held out for the cross-validated error.
    seed : int
        Of the split.
    outlier_px : float, default 3
        Fitting points farther from the fit are dropped (wrong correspondences).
    **read_options
        Passed to :func:`glvol.carm.image_pose.read_target_image` (``bead_radius_px`` …).

    Returns
    -------
    Calibration

    Raises
    ------
    glvol.errors.TargetDecodeError
        Fewer than :data:`MIN_VIEWS` readable views (the message lists why they were not).
    """
    import cv2

    validation.instance(carm, "calibrate carm", CArm)
    target = BeadTarget() if target is None else validation.instance(target, "calibrate target", BeadTarget)
    fraction = validation.number(test_fraction, "calibrate test_fraction", lo=0.0, hi=0.5, lo_open=True)
    outlier_px = validation.number(outlier_px, "calibrate outlier_px", lo=0.0, lo_open=True, unit="px")
    images = list(images)
    if field_masks is not None and len(field_masks) != len(images):
        raise ValidationError(f"calibrate: {len(field_masks)} field masks for {len(images)} images")
    rng = np.random.default_rng(validation.integer(seed, "calibrate seed", lo=0))
    k0 = carm.intrinsics()
    dist0 = np.zeros(5)
    nominal = carm
    splits = {}
    for _ in range(2):  # read with the current intrinsics, fit; read again with the fit, fit again
        views, skipped = _read(images, nominal, target, Distortion.from_coefficients(dist0), field_masks,
                               read_options)
        if len(views) < MIN_VIEWS:
            why = f" ({'; '.join(skipped[:3])}{' …' if len(skipped) > 3 else ''})" if skipped else ""
            raise TargetDecodeError(f"too few readable views: {len(views)} of {len(images)}, at least {MIN_VIEWS} "
                                    f"needed{why}")
        split = {}
        for i, (uv, _) in views.items():
            held = splits.get(i)
            if held is None or held.size != len(uv):
                held = np.zeros(len(uv), dtype=bool)
                held[rng.permutation(len(uv))[:int(np.ceil(fraction * len(uv)))]] = True
                splits[i] = held
            split[i] = splits[i]
        rms, k, dist, poses, keep = _fit(views, split, carm, k0, dist0, outlier_px)
        k0, dist0 = k, dist
        nominal = CArm(carm.detector_size_px, carm.pixel_spacing_mm, float(k[0, 0] * carm.pixel_spacing_mm[0]),
                       carm.source_to_isocentre_mm, (float(k[0, 2]), float(k[1, 2])))
    errors = []
    for i, (uv, xyz) in views.items():
        if split[i].any():
            projected, _ = cv2.projectPoints(xyz[split[i]], *poses[i], k, dist)
            errors.append(np.linalg.norm(projected.reshape(-1, 2) - uv[split[i]], axis=1))
    errors = np.concatenate(errors) if errors else np.zeros(0)
    return Calibration(carm=nominal, distortion=Distortion.from_coefficients(dist[:5]), rms_px=rms,
                       cross_validated_px=float(errors.mean()) if errors.size else float("nan"),
                       cross_validated_rms_px=float(np.sqrt(np.mean(errors ** 2))) if errors.size else float("nan"),
                       views=len(views), fit_points=int(sum(np.count_nonzero(v) for v in keep.values())),
                       test_points=int(errors.size), skipped=skipped)
