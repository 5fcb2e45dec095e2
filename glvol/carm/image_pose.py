"""The C-arm's pose from one X-ray of the bead target (thesis 7.1: the whole chain, image to pose).

Stages, each timed (``ImagePose.times_s``):

1. ``detect`` — bead centres in the image as it is (:func:`glvol.carm.detect.detect_beads`:
   background top-hat, TV-L1, blobs of the bead's size, sub-pixel centroids).
2. ``undistort`` — the centres moved to the ideal pinhole image (:class:`Distortion`; thesis:
   "the images are undistorted with the previously determined … polynomial"). Undistorting
   the *points* instead of resampling the image is exact, costs microseconds, and leaves the
   beads' pixels unblurred; the distortion changes a bead's size by < 5 %, within the blob test.
3. ``lines`` — RANSAC lines through the centres, their family and vanishing point
   (:mod:`glvol.carm.lines`).
4. ``rectify`` — the fronto-parallel rotation of the camera (:mod:`glvol.carm.rectify`).
5. ``lattice`` — lines, positions and faces (:func:`glvol.carm.lattice.recover_lattice`) and the
   observed pattern; cells the image cannot show (outside the valid field, behind the probe,
   under the needle's clutter) are *unknown*, not empty.
6. ``decode`` — XOR match against the code (:func:`glvol.carm.decode.decode`), then the 2D–3D
   correspondences.
7. ``pose`` — RANSAC EPnP + Levenberg–Marquardt (:func:`glvol.carm.pose.solve_pose`).
8. ``verify`` — the beads the pose puts in the readable field must be there: at least
   ``min_coverage`` of them have a detection within max(2 px, ½ r), and ``min_margin`` more than
   with the plate moved by whole lattice steps (±1, ±2 positions, ±1 line of a face, and both). A
   placement off by whole steps is self-consistent to the pose solver — every correspondence is
   off by the same translation of the plate — but not to this test: the code shifted by one
   position agrees with itself at only 52 % of the beads, by two at 75 %, by a line at 67 %.

Every failure is a :class:`glvol.errors.TargetDecodeError` (or its :class:`TargetPoseError`)
naming the stage and the numbers: too few beads, no line pair, too few visible positions, an
ambiguous match, no consensus, a pose the image contradicts — never a pose reported as good.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .. import validation
from ..drr.carm import CArm
from ..errors import TargetDecodeError, TargetPoseError, ValidationError
from .decode import Match, correspondences, decode, line_shift_for_tilt
from .detect import BeadDetections, bead_mask, detect_beads, expected_bead_radius_px
from .distortion import Distortion
from .lattice import recover_lattice
from .lines import find_lines, line_family, vanishing_point
from .pose import TargetPose, solve_pose
from .rectify import Rectification, rectify
from .target import BeadTarget

__all__ = ["ImagePose", "TargetReading", "pose_from_image", "read_target_image", "IMAGE_POSE_FORMAT", "STAGES"]

#: Value of the ``format`` key of :meth:`ImagePose.to_dict`.
IMAGE_POSE_FORMAT = "glvol.carm.pose/1"
#: The stages of :func:`pose_from_image`, in order (module docstring).
STAGES = ("detect", "undistort", "lines", "rectify", "lattice", "decode", "pose", "verify")
#: Fewest beads :func:`pose_from_image` works with (two lines of three; the lattice's minimum).
MIN_BEADS = 6


@dataclass(frozen=True, eq=False)
class TargetReading:
    """What an X-ray shows of the target before any pose: the beads and which bead of the plate each is.

    Attributes
    ----------
    detections : BeadDetections
    points_px : (n, 2) float64
        The detections undistorted.
    lines : list of Line
        The pattern lines (the vanishing point's consensus).
    rectification : Rectification
    match : Match
    point_index, bead_index : (m,) int64
        Correspondences: detections and beads of :meth:`BeadTarget.beads_mm`.
    readable : (rows, columns) bool
        Where a bead would have been seen: the valid field without the clutter.
    target : BeadTarget
    distortion : Distortion
    times_s : dict
        Seconds of the stages ``detect`` … ``decode``.
    """

    detections: BeadDetections
    points_px: np.ndarray
    lines: list
    rectification: Rectification
    match: Match
    point_index: np.ndarray
    bead_index: np.ndarray
    readable: np.ndarray
    target: BeadTarget
    distortion: Distortion
    times_s: dict


@dataclass(frozen=True, eq=False)
class ImagePose:
    """A C-arm pose read from an X-ray of the target, with the evidence.

    Attributes
    ----------
    pose : TargetPose
        ``world_from_carm``, inliers, reprojection error (:class:`glvol.carm.pose.TargetPose`).
    detections : BeadDetections
    points_px : (n, 2) float64
        The detections undistorted (ideal pinhole detector coordinates).
    match : Match
        Where the observed pattern lies on the plate.
    point_index, bead_index : (m,) int64
        The correspondences: detections and the beads (:meth:`BeadTarget.beads_mm`) they are.
    lines : int
        Pattern lines found (the family).
    tilt_deg : float
        Plate normal against the beam, from the rectification.
    coverage : float
        Share of the beads the pose puts in the readable field that were detected.
    rival_coverage : float
        The same for the best of the plate's lattice shifts (``verify``).
    predicted_px : (k, 2) float64
        Where the pose puts every bead on the detector, distorted image coordinates.
    predicted_radius_px : (k,) float64
    target : BeadTarget
    world_from_target : (4, 4) float64
        The target's placement the pose is given in.
    times_s : dict
        Seconds per stage (:data:`STAGES`) and ``total``.
    """

    pose: TargetPose
    detections: BeadDetections
    points_px: np.ndarray
    match: Match
    point_index: np.ndarray
    bead_index: np.ndarray
    lines: int
    tilt_deg: float
    coverage: float
    rival_coverage: float
    predicted_px: np.ndarray
    predicted_radius_px: np.ndarray
    target: BeadTarget
    world_from_target: np.ndarray
    times_s: dict = field(default_factory=dict)

    @property
    def world_from_carm(self) -> np.ndarray:
        return self.pose.world_from_carm

    @property
    def carm(self) -> CArm:
        """The C-arm with the solved pose (what ``glvol register --carm`` takes)."""
        return self.pose.carm

    def bead_mask(self, margin_px: float = 1.5) -> np.ndarray:
        """(rows, columns) bool: pixels of every bead the pose puts on the detector and of every detection,
        grown by ``margin_px`` — the pixels to leave out of the registration's NCC (thesis 7.2)."""
        shape = self.pose.carm.shape
        mask = bead_mask(shape, self.predicted_px, self.predicted_radius_px, margin_px)
        return mask | bead_mask(shape, self.detections.points_px, self.detections.radius_px, margin_px)

    def to_dict(self) -> dict:
        """The pose JSON (``glvol carm pose``): the C-arm (``glvol.carm/1``, for ``glvol register --carm``),
        the target's placement, the evidence and the times."""
        pose = self.pose.to_dict()
        return {"format": IMAGE_POSE_FORMAT, "carm": pose.pop("carm"), **pose,
                "world_from_target": np.asarray(self.world_from_target).tolist(),
                "beads_detected": self.detections.count, "lines": self.lines, "tilt_deg": self.tilt_deg,
                "coverage": self.coverage, "rival_coverage": self.rival_coverage,
                "match": {"orientation": self.match.orientation, "line": self.match.line,
                          "position": self.match.position, "shift": self.match.shift, "errors": self.match.errors,
                          "known": self.match.known, "runner_up": self.match.runner_up,
                          "ambiguity": self.match.ambiguity},
                "times_s": dict(self.times_s)}


def _visible(mask: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """mask at detector points (n, 2) (CArm coordinates), False off the image or at non-finite points."""
    h, w = mask.shape
    out = np.zeros(len(points_px), dtype=bool)
    ok = np.all(np.isfinite(points_px), axis=1)
    ij = np.floor(points_px[ok]).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    idx = np.flatnonzero(ok)[inside]
    out[idx] = mask[ij[inside, 1], ij[inside, 0]]
    return out


def _predicted_beads(carm: CArm, beads_mm: np.ndarray, world_from_target, distortion, bead_radius_mm) -> tuple:
    """Where ``carm`` puts the beads (n, 3) target mm in the distorted image: (points (n, 2), NaN behind the source;
    radii (n,))."""
    beads_world = beads_mm @ world_from_target[:3, :3].T + world_from_target[:3, 3]
    ideal = carm.project(beads_world)
    on = np.all(np.isfinite(ideal), axis=1)
    predicted = np.full_like(ideal, np.nan)
    predicted[on] = distortion.distort_points(ideal[on], carm)
    source_from_world = carm.source_from_world()
    depth = beads_world @ source_from_world[2, :3] + source_from_world[2, 3]
    radius = bead_radius_mm * carm.intrinsics()[0, 0] / np.where(depth > 0, depth, np.inf)
    return predicted, radius


def _coverage(tree, readable: np.ndarray, predicted: np.ndarray, radius: np.ndarray) -> float:
    """Share of the predicted beads on readable pixels with a detection (``tree``) within max(2 px, ½ r); 0 if none."""
    expected = _visible(readable, predicted)
    if not expected.any() or tree is None:
        return 0.0
    dist, _ = tree.query(predicted[expected])
    return float(np.mean(dist <= np.maximum(2.0, 0.5 * radius[expected])))


def _lattice_shifts(target: BeadTarget) -> list:
    """Target-frame moves by whole lattice steps a wrong placement would be off by: ±1, ±2 positions along the lines,
    ±1 line of a face across them, and both: (14, 3) mm."""
    a, b = target.pitch_mm, target.line_spacing_mm
    return np.array([[i * a, j * b, 0.0] for j in (-1, 0, 1) for i in (-2, -1, 0, 1, 2) if (i, j) != (0, 0)])


def read_target_image(image, carm: CArm, target: BeadTarget = None, distortion: Distortion = None, field_mask=None,
                      bead_radius_px: float = None, source_to_target_mm: float = 640.0, orientations=("identity",),
                      max_tilt_deg: float = 40.0, denoise_iterations: int = 10) -> TargetReading:
    """Stages ``detect`` to ``decode`` of :func:`pose_from_image`: which detected bead is which bead of the plate.

    Needs no pose and only approximate intrinsics (the rectification and the lattice tolerate a few
    per cent), so calibration (:mod:`glvol.carm.calibrate`) reads its views with it. Parameters as
    :func:`pose_from_image`.

    Returns
    -------
    TargetReading

    Raises
    ------
    glvol.errors.TargetDecodeError
        The target cannot be read: the message names the stage and why.
    """
    f = validation.real_array(image, "read_target_image image", "a (rows, columns) log-converted X-ray")
    validation.instance(carm, "read_target_image carm", CArm, "e.g. CArm((512, 512), (0.45, 0.45))")
    if f.shape != carm.shape:
        raise ValidationError(f"read_target_image: image {f.shape} does not match the C-arm's detector {carm.shape} "
                              "(rows, columns)")
    target = BeadTarget() if target is None else validation.instance(target, "read_target_image target", BeadTarget)
    distortion = Distortion() if distortion is None else validation.instance(
        distortion, "read_target_image distortion", Distortion)
    r = (expected_bead_radius_px(carm, target, source_to_target_mm) if bead_radius_px is None
         else validation.number(bead_radius_px, "read_target_image bead_radius_px", lo=0.5, unit="px"))
    tilt = validation.number(max_tilt_deg, "read_target_image max_tilt_deg", lo=0.0, hi=70.0)
    times = {}

    t0 = time.perf_counter()
    det = detect_beads(f, r, field_mask, denoise_iterations)
    times["detect"] = time.perf_counter() - t0
    if det.count < MIN_BEADS:
        raise TargetDecodeError(f"too few beads: {det.count} detected (expected radius {r:.1f} px), at least "
                                f"{MIN_BEADS} needed")

    t0 = time.perf_counter()
    points = distortion.undistort_points(det.points_px, carm)
    times["undistort"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    family = line_family(find_lines(points))
    v, consistent = vanishing_point(family, (carm.width, carm.height))
    family = [l for l, ok in zip(family, consistent) if ok]
    times["lines"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rect = rectify(points, family, v, carm)
    rectified = rect.apply(points)
    times["rectify"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    lattice = recover_lattice(rectified, target)
    readable = det.valid & ~det.clutter

    def hidden(nodes):  # lattice nodes the image cannot show: unknown, not empty
        return ~_visible(readable, distortion.distort_points(rect.invert(nodes), carm))

    pattern = lattice.pattern(occluded=hidden)
    times["lattice"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    match = decode(pattern, target, orientations=orientations, line_shift=line_shift_for_tilt(target, tilt))
    point_index, bead_index = correspondences(match, pattern, target)
    times["decode"] = time.perf_counter() - t0

    return TargetReading(detections=det, points_px=points, lines=family, rectification=rect, match=match,
                         point_index=point_index, bead_index=bead_index, readable=readable, target=target,
                         distortion=distortion, times_s=times)


def pose_from_image(image, carm: CArm, target: BeadTarget = None, distortion: Distortion = None,
                    world_from_target=None, field_mask=None, bead_radius_px: float = None,
                    source_to_target_mm: float = 640.0, orientations=("identity",), max_tilt_deg: float = 40.0,
                    denoise_iterations: int = 10, min_coverage: float = 0.8, min_margin: float = 0.15,
                    **pose_options) -> ImagePose:
    """The C-arm's pose from one X-ray of the target (module docstring).

    Parameters
    ----------
    image : (rows, columns) float
        Log-converted (attenuation-bright) X-ray, as the detector gave it (distorted).
    carm : CArm
        Intrinsics: detector size, pixel spacing, SDD, principal point (its pose is ignored).
    target : BeadTarget, default ``BeadTarget()``
    distortion : Distortion, optional
        The detector's calibrated distortion; default none.
    world_from_target : (4, 4) float, optional
        The target's placement in the world the pose is wanted in; default the target frame.
    field_mask : (rows, columns) bool, optional
        Pixels inside the field of view; default: the pixels that got photons.
    bead_radius_px : float, optional
        Projected bead radius; default :func:`expected_bead_radius_px` at ``source_to_target_mm``.
    source_to_target_mm : float, default 640
    orientations : tuple of str, default ("identity",)
        The plate's in-plane orientations to try (:func:`glvol.carm.decode.decode`): a mounted plate
        is seen one way round; add "rotate180" when it may be turned (6× the competitors).
    max_tilt_deg : float, default 40
        Largest tilt of the view along the lines: sets the decoder's face offset search.
    denoise_iterations : int, default 10
        TV-L1 iterations of the bead detection (0: Gaussian instead).
    min_coverage : float, default 0.8
        Verification: least share of the beads the pose puts in the valid field that must be detected.
    min_margin : float, default 0.15
        Verification: by how much that share must exceed the share of the same pose with the plate moved
        by whole lattice steps (±1, ±2 positions, ±1 line of a face).
    **pose_options
        Passed to :func:`glvol.carm.pose.solve_pose` (``ransac_px``, ``max_rms_px`` …).

    Returns
    -------
    ImagePose

    Raises
    ------
    glvol.errors.TargetDecodeError
        The target cannot be read: the message names the stage and why.
    glvol.errors.TargetPoseError
        Matched beads give no trustworthy pose, or the pose contradicts the image.
    """
    start = time.perf_counter()
    world_from_target = np.eye(4) if world_from_target is None else validation.rigid_matrix(
        world_from_target, "pose_from_image world_from_target")
    min_coverage = validation.number(min_coverage, "pose_from_image min_coverage", lo=0.0, hi=1.0)
    min_margin = validation.number(min_margin, "pose_from_image min_margin", lo=0.0, hi=1.0)
    reading = read_target_image(image, carm, target, distortion, field_mask, bead_radius_px, source_to_target_mm,
                                orientations, max_tilt_deg, denoise_iterations)
    target, distortion, det, points = reading.target, reading.distortion, reading.detections, reading.points_px
    point_index, bead_index, readable = reading.point_index, reading.bead_index, reading.readable
    times = dict(reading.times_s)

    t0 = time.perf_counter()
    pose = solve_pose(points[point_index], target.beads_mm()[bead_index], carm, world_from_target, **pose_options)
    times["pose"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    beads = target.beads_mm()
    predicted, radius = _predicted_beads(pose.carm, beads, world_from_target, distortion, target.bead_radius_mm)
    tree = cKDTree(det.points_px)
    coverage = _coverage(tree, readable, predicted, radius)
    # the rivals: the same pose with the plate moved by whole lattice steps (beads near the view only)
    margin = 3.0 * float(np.nanmax(radius, initial=1.0)) * target.line_spacing_mm / target.bead_radius_mm
    near = np.all(np.isfinite(predicted), axis=1) & np.all(predicted > -margin, axis=1)
    near &= (predicted[:, 0] < carm.width + margin) & (predicted[:, 1] < carm.height + margin)
    shifts = _lattice_shifts(target)
    moved = (beads[near][None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    p_moved, r_moved = _predicted_beads(pose.carm, moved, world_from_target, distortion, target.bead_radius_mm)
    seen = _visible(readable, p_moved)
    hit = np.zeros(len(moved), dtype=bool)
    if seen.any():
        dist, _ = tree.query(p_moved[seen])
        hit[seen] = dist <= np.maximum(2.0, 0.5 * r_moved[seen])
    seen, hit = seen.reshape(len(shifts), -1), hit.reshape(len(shifts), -1)
    rivals = hit.sum(axis=1) / np.maximum(seen.sum(axis=1), 1)
    best = int(np.argmax(rivals))
    rival, rival_shift = float(rivals[best]), shifts[best]
    times["verify"] = time.perf_counter() - t0
    if coverage < min_coverage:
        raise TargetPoseError(f"the pose contradicts the image: of the beads it puts in the field only {coverage:.0%} "
                              f"were detected (at least {min_coverage:.0%} needed)")
    if coverage - rival < min_margin:
        raise TargetPoseError(f"the pose is not singled out by the image: it explains {coverage:.0%} of the beads it "
                              f"predicts, the plate moved by {np.round(rival_shift, 1).tolist()} mm explains "
                              f"{rival:.0%} (a margin of {min_margin:.0%} needed)")
    keep = np.all(np.isfinite(predicted), axis=1)
    keep &= (predicted[:, 0] > -radius) & (predicted[:, 0] < carm.width + radius)
    keep &= (predicted[:, 1] > -radius) & (predicted[:, 1] < carm.height + radius)
    times["total"] = time.perf_counter() - start
    return ImagePose(pose=pose, detections=det, points_px=points, match=reading.match, point_index=point_index,
                     bead_index=bead_index, lines=len(reading.lines), tilt_deg=reading.rectification.tilt_deg,
                     coverage=coverage,
                     rival_coverage=rival, predicted_px=predicted[keep], predicted_radius_px=radius[keep],
                     target=target, world_from_target=world_from_target, times_s=times)
