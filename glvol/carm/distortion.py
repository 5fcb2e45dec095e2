"""Image-intensifier distortion in OpenCV's model: two radial and two tangential coefficients (thesis 7.1).

The thesis calibrates "7 intrinsic camera parameters: one for focal length, two for principal
point, two radial distortion coefficients and two tangential distortion coefficients"; this is
OpenCV's model (Brown–Conrady), so ``cv2.calibrateCamera`` recovers it. With normalized
coordinates x = (u − u0) / f_u, y = (v − v0) / f_v of the ideal pinhole image (K =
:meth:`glvol.drr.carm.CArm.intrinsics`) and r² = x² + y², the distorted image shows that point at

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y

and u_d = u0 + f_u x_d, v_d = v0 + f_v y_d. An image intensifier's pincushion distortion is
k1 > 0. The coefficients do not depend on where pixel centres sit as long as u and u0 use the
same convention: here :class:`CArm`'s detector coordinates (pixel (i, j) centred at
(i + ½, j + ½)); an OpenCV array image needs K with the principal point moved by −½
(:meth:`Distortion.opencv_camera_matrix`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..drr.carm import CArm
from ..errors import ValidationError

__all__ = ["Distortion", "DISTORTION_FORMAT"]

#: Value of the ``format`` key of the distortion JSON form.
DISTORTION_FORMAT = "glvol.carm.distortion/1"

#: Iterations of the fixed-point inversion in :meth:`Distortion.undistort_points` (and the tolerance, pixels).
UNDISTORT_ITERATIONS = 50
UNDISTORT_TOLERANCE_PX = 1e-9


@dataclass(frozen=True)
class Distortion:
    """OpenCV radial + tangential distortion (module docstring); all zero is the pinhole camera.

    Parameters
    ----------
    k1, k2, k3 : float
        Radial coefficients (r², r⁴, r⁶).
    p1, p2 : float
        Tangential coefficients.
    """

    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self):
        for key in ("k1", "k2", "p1", "p2", "k3"):
            object.__setattr__(self, key, validation.number(getattr(self, key), f"Distortion {key}"))

    @property
    def coefficients(self) -> np.ndarray:
        """(5,) float64 in OpenCV's order (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @classmethod
    def from_coefficients(cls, coefficients) -> "Distortion":
        """From OpenCV's (k1, k2, p1, p2[, k3]) (4 or 5 numbers)."""
        c = validation.real_array(coefficients, "Distortion coefficients", "(k1, k2, p1, p2[, k3])").ravel()
        if c.size not in (4, 5):
            raise ValidationError(f"Distortion coefficients: expected (k1, k2, p1, p2[, k3]), got {c.size} numbers")
        return cls(*[float(v) for v in c])

    @property
    def is_identity(self) -> bool:
        return not np.any(self.coefficients)

    # ---- points ------------------------------------------------------------------------

    def distort_points(self, points_px, carm: CArm) -> np.ndarray:
        """Ideal pinhole detector points (n, 2) -> where the distorted image shows them, (n, 2) px."""
        uv = _points(points_px, "Distortion.distort_points")
        validation.instance(carm, "Distortion.distort_points carm", CArm)
        k = carm.intrinsics()
        x = (uv[:, 0] - k[0, 2]) / k[0, 0]
        y = (uv[:, 1] - k[1, 2]) / k[1, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([k[0, 2] + k[0, 0] * xd, k[1, 2] + k[1, 1] * yd], axis=1)

    def undistort_points(self, points_px, carm: CArm) -> np.ndarray:
        """Distorted detector points (n, 2) -> ideal pinhole points (n, 2) px: the inverse of
        :meth:`distort_points`, by OpenCV's iteration run to convergence (1e-9 px)."""
        import cv2

        uv = _points(points_px, "Distortion.undistort_points")
        validation.instance(carm, "Distortion.undistort_points carm", CArm)
        if self.is_identity or uv.size == 0:
            return uv.copy()
        k = carm.intrinsics()
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_ITERATIONS,
                    UNDISTORT_TOLERANCE_PX / k[0, 0])
        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), k, self.coefficients, None, None, k, criteria)
        return out.reshape(-1, 2).astype(np.float64)

    # ---- images ------------------------------------------------------------------------

    def opencv_camera_matrix(self, carm: CArm) -> np.ndarray:
        """K for OpenCV array images (pixel centres at integers): the principal point moved by −½."""
        k = validation.instance(carm, "Distortion carm", CArm).intrinsics()
        k[0, 2] -= 0.5
        k[1, 2] -= 0.5
        return k

    def undistort_image(self, image, carm: CArm, interpolation: str = "linear") -> np.ndarray:
        """The distorted detector image resampled onto the ideal pinhole grid of ``carm`` (same shape).

        ``interpolation`` "linear" (images) or "nearest" (masks, labels). Pixels whose source lies
        outside the image are 0.
        """
        import cv2

        img = validation.real_array(image, "Distortion.undistort_image image", "a (rows, columns) image")
        if img.shape != carm.shape:
            raise ValidationError(f"Distortion.undistort_image: image {img.shape} does not match the detector "
                                  f"{carm.shape} (rows, columns)")
        flag = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}[
            validation.choice(interpolation, "Distortion.undistort_image interpolation", ("linear", "nearest"))]
        if self.is_identity:
            return img.astype(np.float64)
        k = self.opencv_camera_matrix(carm)
        map_x, map_y = cv2.initUndistortRectifyMap(k, self.coefficients, None, k, (carm.width, carm.height),
                                                   cv2.CV_32FC1)
        return cv2.remap(img.astype(np.float32), map_x, map_y, flag, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0.0).astype(np.float64)

    # ---- file form -----------------------------------------------------------------------

    def to_dict(self) -> dict:
        return {"format": DISTORTION_FORMAT, "model": "opencv", "k1": self.k1, "k2": self.k2, "p1": self.p1,
                "p2": self.p2, "k3": self.k3}

    @classmethod
    def from_dict(cls, data: dict) -> "Distortion":
        """Strict inverse of :meth:`to_dict` (``format``, ``model`` and every coefficient optional)."""
        keys = {"k1", "k2", "p1", "p2", "k3"}
        validation.strict_keys(data, set(), keys | {"format", "model"}, "distortion JSON")
        validation.json_format(data, DISTORTION_FORMAT, "distortion JSON")
        if data.get("model", "opencv") != "opencv":
            raise ValidationError(f"distortion JSON: model must be 'opencv', got {validation.shown(data['model'])}")
        return cls(**{k: v for k, v in data.items() if k in keys})


def _points(points_px, what) -> np.ndarray:
    uv = validation.real_array(points_px, f"{what} points_px", "an (n, 2) array of detector coordinates")
    uv = uv.reshape(-1, 2) if uv.size == 0 else uv
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValidationError(f"{what}: points must have shape (n, 2), got {uv.shape}")
    return uv.astype(np.float64)
