"""Metric rectification of the plate from its lines: the orthographic view the lattice recovery needs (thesis 7.1).

"Correction of the perspective line distortion leads to an orthographic view of the displayed
spheres." With the C-arm's intrinsics K known (it is calibrated), the view that shows the plate
undistorted is a *rotation of the camera* about the source until it looks along the plate's
normal n — the homography K Rᵀ K⁻¹, R = [d, n × d, n] — and finding n is all there is to it:

1. **The lines' direction** d = K⁻¹ v from their vanishing point v (:func:`glvol.carm.lines.
   vanishing_point`). A first rotation R₁ = [d, z₁ × d, z₁] (z₁ the principal axis made
   orthogonal to d) makes the lines parallel to the x axis of a virtual camera.
2. **The tilt across the lines** from the spacing along them. In the virtual image the plate is a
   homography that keeps horizontal lines horizontal, x = (a X + b Y + c) / (h Y + 1),
   y = (e Y + f) / (h Y + 1), so a line's pitch (5 mm steps along it) is
   p = 5 a / (h Y + 1) — which, written in its row y, is an *affine* function p(y) = α + β y,
   zero on the plate's vanishing line y∞ = −α / β. The per-line pitches (gaps rounded to whole
   positions, least squares per line) are fitted by p = α + β y, weighted by their information;
   the vanishing line (0, β, α) in normalized virtual coordinates is the plane normal n₁
   (a plane's vanishing line is its normal: n · x = 0 for its points at infinity). With fewer
   than three lines n₁ = (0, 0, 1): two lines span 12.5 mm across, too little for the tilt to matter.
3. **Rotate** to R = [d, n × d, n], n = R₁ n₁ pointing away from the source (along the beam);
   rectified coordinates f · (X/Z, Y/Z) of Rᵀ K⁻¹ x. The plate's two faces are parallel planes
   with one vanishing line, so both come out as similar images of the plate, the back one
   ≈ 1.8 % larger (8 mm nearer the source) and shifted by the parallax — the lattice model.

The image's handedness is kept (R is a rotation and the image is not mirrored): lines along
the image's +u come out along +x, so the decoder's "identity" orientation is the plate as the
C-arm's mount holds it. A pitch fit over lines of both faces mixes their 1.8 % scale step into
the slope; the error this leaves (≈ 1–2° of tilt, < 0.5 % across the view) is within what the
lattice tolerates (3 %).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..drr.carm import CArm
from ..errors import TargetDecodeError

__all__ = ["Rectification", "rectify", "line_pitches"]

#: Gaps whose ratio to the pitch is within this of a whole number count in a line's pitch.
GAP_TOLERANCE = 0.25
#: Fewest lines with a pitch for the tilt fit; with fewer, the plate spans too little across its lines for the
#: tilt to matter (two lines: 12.5 mm, 1 % of scale at 30°), and their faces' 1.8 % scale step would dominate.
MIN_TILT_LINES = 3
#: A fitted tilt across the lines beyond this (from the virtual camera's axis) is not a view of the plate: ignored.
MAX_TILT_DEG = 60.0


@dataclass(frozen=True)
class Rectification:
    """The rotation of the camera that shows the plate fronto-parallel.

    Attributes
    ----------
    source_from_virtual : (3, 3) float64
        R = [d, n × d, n]: the virtual camera's axes in the source frame.
    focal_px : float
        f of the rectified coordinates (K[0, 0]).
    intrinsics : (3, 3) float64
        K of the image.
    tilt_deg : float
        Angle between the plate normal and the principal axis.
    lines_used : int
        Lines that gave a pitch to the tilt fit.
    """

    source_from_virtual: np.ndarray
    focal_px: float
    intrinsics: np.ndarray
    tilt_deg: float
    lines_used: int

    def apply(self, points_px) -> np.ndarray:
        """Undistorted image points (n, 2) -> rectified coordinates (n, 2): f · (X / Z, Y / Z) in the virtual camera."""
        uv = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        ray = np.linalg.solve(self.intrinsics, np.vstack([uv.T, np.ones(len(uv))]))  # (3, n) source frame
        q = self.source_from_virtual.T @ ray
        return self.focal_px * (q[:2] / q[2]).T

    def invert(self, rectified) -> np.ndarray:
        """Rectified coordinates (n, 2) -> undistorted image points (n, 2)."""
        r = np.asarray(rectified, dtype=np.float64).reshape(-1, 2) / self.focal_px
        ray = self.source_from_virtual @ np.vstack([r.T, np.ones(len(r))])
        x = self.intrinsics @ ray
        return (x[:2] / x[2]).T


def _rotation(x_axis, z_hint) -> np.ndarray:
    """[x, z × x, z] with z = ``z_hint`` made orthogonal to x (both unit)."""
    x = x_axis / np.linalg.norm(x_axis)
    z = z_hint - (z_hint @ x) * x
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def line_pitches(along, lines) -> tuple:
    """Per-line pitch from positions along the lines (step 2): (pitch (k,), weight (k,)); NaN where < 2 gaps fit.

    The gaps of a line are whole multiples of its pitch (1 or 2 positions, more where beads are
    missing); starting from the common shortest gap, each gap is rounded to whole positions and the
    pitch refitted through the origin, twice.
    """
    gaps = [np.diff(np.sort(s)) for s in along]
    every = np.concatenate([g for g in gaps if g.size]) if any(g.size for g in gaps) else np.zeros(0)
    if every.size == 0:
        return np.full(len(lines), np.nan), np.zeros(len(lines))
    low = np.percentile(every, 20)
    start = float(np.median(every[np.abs(every - low) <= 0.3 * low]))
    pitch = np.full(len(lines), np.nan)
    weight = np.zeros(len(lines))
    for i, g in enumerate(gaps):
        p = start
        for _ in range(2):
            k = np.round(g / p)
            good = (k >= 1) & (np.abs(g / p - k) <= GAP_TOLERANCE)
            if good.sum() < 2:
                break
            p = float(g[good] @ k[good] / (k[good] @ k[good]))
        else:
            pitch[i], weight[i] = p, float(k[good] @ k[good])
    return pitch, weight


def rectify(points_px, lines, vanishing_point, carm: CArm) -> Rectification:
    """The fronto-parallel rotation of the camera (module docstring).

    Parameters
    ----------
    points_px : (n, 2) float
        Undistorted bead centres, the points the lines index.
    lines : list of glvol.carm.lines.Line
        The family of pattern lines.
    vanishing_point : (3,) float
        Their homogeneous vanishing point, pixels.
    carm : CArm
        Intrinsics.

    Returns
    -------
    Rectification

    Raises
    ------
    glvol.errors.TargetDecodeError
        The vanishing point lies behind the view (not a pencil of plate lines).
    """
    p = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    validation.instance(carm, "rectify carm", CArm)
    k = carm.intrinsics()
    v = np.asarray(vanishing_point, dtype=np.float64)
    d = np.linalg.solve(k, v)
    d /= np.linalg.norm(d)
    # orient d like the lines' image direction (+u side): step from the points' centroid along d
    c = p.mean(axis=0)
    x0 = np.linalg.solve(k, np.append(c, 1.0))
    x1 = k @ (x0 + 1e-3 * d)
    step = x1[:2] / x1[2] - c
    mean_dir = np.mean([l.direction for l in lines], axis=0)
    if step @ mean_dir < 0:
        d = -d
    r1 = _rotation(d, np.array([0.0, 0.0, 1.0]))
    if abs(d[2]) > 0.95:
        raise TargetDecodeError(f"no line pair: the lines' vanishing point puts them {np.degrees(np.arccos(abs(d[2]))):.0f}° "
                                "from the beam, not across the view")
    f = float(k[0, 0])
    ray = np.linalg.solve(k, np.vstack([p.T, np.ones(len(p))]))
    q = r1.T @ ray
    virtual = (q[:2] / q[2]).T  # normalized virtual coordinates: the lines are horizontal
    along = [virtual[l.points, 0] for l in lines]
    rows = np.array([np.median(virtual[l.points, 1]) for l in lines])
    pitch, weight = line_pitches(along, lines)
    use = np.isfinite(pitch) & (weight > 0)
    n1 = np.array([0.0, 0.0, 1.0])
    if use.sum() >= MIN_TILT_LINES and np.ptp(rows[use]) > 0:
        w = np.sqrt(weight[use])
        design = np.stack([np.ones(use.sum()), rows[use]], axis=1) * w[:, None]
        alpha, beta = np.linalg.lstsq(design, pitch[use] * w, rcond=None)[0]
        fitted = np.array([0.0, beta, alpha]) / np.hypot(alpha, beta)
        fitted = -fitted if fitted[2] < 0 else fitted
        if fitted[2] >= np.cos(np.radians(MAX_TILT_DEG)):
            n1 = fitted
    n = r1 @ n1
    r = _rotation(d, n)
    tilt = float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0))))
    return Rectification(source_from_virtual=r, focal_px=f, intrinsics=k, tilt_deg=tilt, lines_used=int(use.sum()))
