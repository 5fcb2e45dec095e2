"""The peer for coded fiducials: OpenCV's ChArUco board as steel in the same simulated X-rays (issue 14).

A ChArUco board (``cv2.aruco.CharucoBoard``: a chessboard whose white squares hold ArUco markers)
made an X-ray target the way the bead plate is one:

* **The board.** 27 × 15 squares of 15 mm (405 × 225 mm, the bead plate's 405 × 232.5 mm), ArUco
  markers of 0.7 × the square (10.5 mm, 4 × 4 bits + border: cells of 1.75 mm, 6 px on the 9"
  detector at the plate's magnification) from ``DICT_4X4_250`` (202 markers, 364 inner corners).
  What a print shows black is steel: a ``steel_mm`` (default 1 mm) sheet, laser-cut and inlaid in
  the same 10 mm acrylic plate at its front face. 1 mm of steel attenuates by e^−0.94 (39 %
  transmission), about a bead's mean contrast (a 2 mm ball's mean chord is 4/3 r = 1.33 mm). The
  steel covers 70 % of the board (``steel_area_mm2``), the beads' shadows 3 % of the bead plate:
  "the same total area" is read as the same plate — the same share of it in any field — not the
  same steel, which would leave markers too small to read (:data:`DEFAULT_SQUARE_MM` docs).
* **Its X-ray.** The same :class:`glvol.carm.simulate.XraySimulator` view (CT, instruments,
  occluders, distortion, blur, field, noise, seed): only the plate's line integral differs —
  μ_acrylic · chord(plate) + (μ_steel − μ_acrylic) · steel_mm / |cos θ| · black(x, y) where the ray
  crosses the sheet's mid-plane, ``black`` sampled bilinearly from the board rendered at 0.1 mm
  (``CharucoBoard.generateImage``) — exact but for the sheet's edges seen obliquely.
* **Detection.** ``cv2.aruco.CharucoDetector`` (markers, then the chessboard corners between them,
  interpolated and refined to sub-pixel) on the transmission-like 8-bit image (steel dark, as printed):
  the log image inverted and windowed to its 1st–99th percentile over the pixels that got photons,
  the others (outside the field, behind opaque metal) set to the median. The corners are undistorted
  with the same :class:`Distortion`; the pose by :func:`glvol.carm.pose.solve_pose` (RANSAC EPnP + LM,
  the same refusals) from the corners and the board's object points in the plate's frame.

:func:`evaluate_charuco` is one view against the truth, as :func:`glvol.carm.study.evaluate_view` is for
the bead target; ``glvol bench carm`` puts them side by side under the same occlusions.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import validation
from ..drr.attenuation import DEFAULT_EFFECTIVE_KEV
from ..drr.carm import CArm
from ..errors import TargetDecodeError, TargetPoseError, ValidationError
from .chords import box_chord
from .distortion import Distortion
from .materials import ACRYLIC, STEEL
from .pose import TargetPose, solve_pose
from .target import BeadTarget

__all__ = ["CharucoTarget", "CharucoReading", "detect_charuco", "charuco_pose", "evaluate_charuco",
           "DEFAULT_SQUARES", "DEFAULT_SQUARE_MM"]

#: Squares along the plate's lines and across them.
DEFAULT_SQUARES = (27, 15)
#: Square edge, mm: 27 × 15 squares cover the bead plate; a marker (0.7 × 15 mm) spans 36 px on the 9" detector.
DEFAULT_SQUARE_MM = 15.0
#: Raster of the board for the line integral, mm per pixel.
RASTER_MM = 0.1


@dataclass(frozen=True, eq=False)
class CharucoTarget:
    """A ChArUco board of steel in an acrylic plate, in the bead plate's frame (module docstring).

    Parameters
    ----------
    plate : BeadTarget, default ``BeadTarget()``
        Gives the plate (its box, thickness and frame); the board is centred on it, its x along the lines.
    squares : (2,) int
    square_mm : float
    marker_fraction : float
        Marker edge over square edge.
    steel_mm : float
        Thickness of the steel sheet.
    dictionary : str
        A ``cv2.aruco`` predefined dictionary name.
    """

    plate: BeadTarget = None
    squares: tuple = DEFAULT_SQUARES
    square_mm: float = DEFAULT_SQUARE_MM
    marker_fraction: float = 0.7
    steel_mm: float = 1.0
    dictionary: str = "DICT_4X4_250"
    _cache: dict = field(default_factory=dict, repr=False, init=False, compare=False)

    def __post_init__(self):
        import cv2

        set_ = object.__setattr__
        set_(self, "plate", BeadTarget() if self.plate is None else validation.instance(
            self.plate, "CharucoTarget plate", BeadTarget))
        sx, sy = (validation.integer(v, "CharucoTarget squares", lo=3) for v in self.squares)
        set_(self, "squares", (sx, sy))
        set_(self, "square_mm", validation.number(self.square_mm, "CharucoTarget square_mm", lo=0.0, lo_open=True))
        set_(self, "marker_fraction", validation.number(self.marker_fraction, "CharucoTarget marker_fraction",
                                                        lo=0.2, hi=0.95))
        set_(self, "steel_mm", validation.number(self.steel_mm, "CharucoTarget steel_mm", lo=0.0, lo_open=True))
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValidationError(f"CharucoTarget dictionary: no cv2.aruco.{self.dictionary}")
        lo, hi = self.plate.plate_bounds_mm()
        if sx * self.square_mm > hi[0] - lo[0] + 1e-9 or sy * self.square_mm > hi[1] - lo[1] + 1e-9:
            raise ValidationError(f"CharucoTarget: {sx} x {sy} squares of {self.square_mm:g} mm do not fit "
                                             f"on the {hi[0] - lo[0]:g} x {hi[1] - lo[1]:g} mm plate")
        board = cv2.aruco.CharucoBoard((sx, sy), self.square_mm, self.marker_fraction * self.square_mm,
                                       cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)))
        if len(board.getIds()) > board.getDictionary().bytesList.shape[0]:
            raise ValidationError(f"CharucoTarget: {self.dictionary} has too few markers for the board")
        self._cache["board"] = board

    @property
    def board(self):
        """The ``cv2.aruco.CharucoBoard``."""
        return self._cache["board"]

    @property
    def origin_mm(self) -> np.ndarray:
        """(2,) target-frame x, y of the board's corner (its object point (0, 0)): the board centred on the plate."""
        lo, hi = self.plate.plate_bounds_mm()
        return (lo[:2] + hi[:2]) / 2.0 - np.array(self.squares, dtype=np.float64) * self.square_mm / 2.0

    def corners_mm(self) -> np.ndarray:
        """(364, 3) target-frame mm: the inner chessboard corners, on the steel sheet's mid-plane."""
        c = np.asarray(self.board.getChessboardCorners(), dtype=np.float64).copy()
        c[:, :2] += self.origin_mm
        c[:, 2] = -self.steel_mm / 2.0
        return c

    def black(self) -> np.ndarray:
        """(rows, columns) float32 in [0, 1]: the board at :data:`RASTER_MM` per pixel, 1 where steel."""
        if "black" not in self._cache:
            sx, sy = self.squares
            px = int(round(self.square_mm / RASTER_MM))
            img = self.board.generateImage((sx * px, sy * px), marginSize=0, borderBits=1)
            self._cache["black"] = (1.0 - img.astype(np.float32) / 255.0)
        return self._cache["black"]

    @property
    def steel_area_mm2(self) -> float:
        return float(self.black().mean() * np.prod(self.squares) * self.square_mm ** 2)

    def line_integral(self, origins, directions, length=None, energy_kev: float = DEFAULT_EFFECTIVE_KEV):
        """∫ μ dr of the plate and the steel sheet along target-frame rays (unit directions), (...) float64."""
        from scipy.ndimage import map_coordinates

        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        lo, hi = self.plate.plate_bounds_mm()
        mu_plate = ACRYLIC.mu(energy_kev)
        total = mu_plate * box_chord(o, d, lo, hi, length)
        z = -self.steel_mm / 2.0
        dz = d[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz != 0.0, (z - o[..., 2]) / np.where(dz != 0.0, dz, 1.0), -1.0)
        reach = (t > 0.0) if length is None else (t > 0.0) & (t < length)
        x = o[..., 0] + t * d[..., 0] - self.origin_mm[0]
        y = o[..., 1] + t * d[..., 1] - self.origin_mm[1]
        black = self.black()
        # raster pixel (i, j) covers [j, j + 1) × [i, i + 1) · RASTER_MM: its centre at index + 0.5
        value = map_coordinates(black, [y.ravel() / RASTER_MM - 0.5, x.ravel() / RASTER_MM - 0.5], order=1,
                                mode="constant", cval=0.0).reshape(x.shape)
        with np.errstate(divide="ignore"):
            chord = np.where(reach & (dz != 0.0), self.steel_mm / np.abs(dz), 0.0)
        return total + (STEEL.mu(energy_kev) - mu_plate) * chord * value


@dataclass(frozen=True, eq=False)
class CharucoReading:
    """What :func:`detect_charuco` found: ``corners_px`` (n, 2) distorted CArm coordinates, ``ids`` (n,),
    ``markers`` (detected ArUco markers), ``time_s``."""

    corners_px: np.ndarray
    ids: np.ndarray
    markers: int
    time_s: float


def _detector_image(image) -> np.ndarray:
    """8-bit, steel dark: the log image inverted and windowed over the pixels that got photons (module docstring)."""
    from .detect import signal_mask

    f = np.asarray(image, dtype=np.float64)
    valid = signal_mask(f)
    if valid.sum() < 16:
        raise TargetDecodeError("no ChArUco board: the image holds no pixels with photons")
    lo, hi = np.percentile(f[valid], [1.0, 99.0])
    g = np.where(valid, f, np.median(f[valid]))
    return np.clip(255.0 * (hi - g) / max(hi - lo, 1e-12), 0.0, 255.0).astype(np.uint8)


def detect_charuco(image, target: CharucoTarget) -> CharucoReading:
    """ChArUco corners in a log-converted X-ray (``cv2.aruco.CharucoDetector``, module docstring).

    Raises
    ------
    glvol.errors.TargetDecodeError
        No marker found, or fewer than 6 corners.
    """
    import cv2

    validation.instance(target, "detect_charuco target", CharucoTarget)
    t0 = time.perf_counter()
    gray = _detector_image(validation.real_array(image, "detect_charuco image", "a (rows, columns) X-ray"))
    corners, ids, markers, _ = cv2.aruco.CharucoDetector(target.board).detectBoard(gray)
    elapsed = time.perf_counter() - t0
    m = 0 if markers is None else len(markers)
    n = 0 if ids is None else len(ids)
    if m == 0:
        raise TargetDecodeError("no ChArUco marker found")
    if n < 6:
        raise TargetDecodeError(f"too few ChArUco corners: {n} from {m} markers, at least 6 needed")
    return CharucoReading(corners_px=corners.reshape(-1, 2).astype(np.float64) + 0.5,  # OpenCV -> CArm coordinates
                          ids=ids.ravel().astype(np.int64), markers=m, time_s=elapsed)


def charuco_pose(image, carm: CArm, target: CharucoTarget, distortion: Distortion = None, world_from_target=None,
                 **pose_options) -> tuple:
    """The C-arm's pose from the ChArUco corners: (TargetPose, CharucoReading, seconds in all).

    The corners are undistorted, then :func:`glvol.carm.pose.solve_pose` with their object points — the same
    RANSAC EPnP + LM and the same refusals (:class:`glvol.errors.TargetPoseError`) as the bead target.
    """
    t0 = time.perf_counter()
    validation.instance(carm, "charuco_pose carm", CArm)
    distortion = Distortion() if distortion is None else validation.instance(distortion, "charuco_pose distortion",
                                                                             Distortion)
    reading = detect_charuco(image, target)
    points = distortion.undistort_points(reading.corners_px, carm)
    pose = solve_pose(points, target.corners_mm()[reading.ids], carm,
                      np.eye(4) if world_from_target is None else world_from_target, **pose_options)
    return pose, reading, time.perf_counter() - t0


def evaluate_charuco(simulator, target: CharucoTarget, spec, noise: bool = True) -> dict:
    """One ChArUco view of ``spec`` through ``simulator`` (the bead view's twin) against the truth: ``outcome``
    ("pose" or "refused" with ``reason``), ``corners``, ``markers``, ``wrong_corners`` (a corner more than
    2 px from where the truth puts its id), ``source_mm``, ``rotation_deg``, ``rms_px``, ``inliers``, ``time_s``."""
    from .study import rotation_deg

    validation.instance(target, "evaluate_charuco target", CharucoTarget)
    view, image, _, _ = simulator.render(spec, noise, plate=target.line_integral)
    out = {"outcome": "refused", "reason": "", "corners": 0, "markers": 0, "wrong_corners": 0,
           "source_mm": float("nan"), "rotation_deg": float("nan"), "rms_px": float("nan"), "inliers": 0,
           "time_s": float("nan")}
    t0 = time.perf_counter()
    try:
        pose, reading, elapsed = charuco_pose(image, view, target, simulator.distortion, simulator.world_from_target)
    except (TargetDecodeError, TargetPoseError) as exc:
        out.update(reason=str(exc), time_s=time.perf_counter() - t0)
        return out
    w = simulator.world_from_target
    truth = view.project(target.corners_mm()[reading.ids] @ w[:3, :3].T + w[:3, 3])
    truth = simulator.distortion.distort_points(truth, view)
    out.update(outcome="pose", corners=int(reading.ids.size), markers=reading.markers,
               wrong_corners=int(np.count_nonzero(np.linalg.norm(reading.corners_px - truth, axis=1) > 2.0)),
               source_mm=float(np.linalg.norm(pose.carm.source_world - view.source_world)),
               rotation_deg=rotation_deg(pose.world_from_carm, view.world_from_carm), rms_px=pose.rms_px,
               inliers=pose.inlier_count, time_s=elapsed)
    return out
