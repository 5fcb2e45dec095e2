"""C-arm pose from a coded bead target (thesis Ch. 7, 7.1–7.3, Eq. 7.1, Figures 7.1–7.4).

An acrylic plate below the patient carries steel beads in a 2D pseudo-random code (Gold codes
of two degree-6 LFSRs, cross-connected into a 2D LFSR); one X-ray that sees a small part of it
gives the C-arm's pose. The pieces, in the order an image goes through them:

* :mod:`~glvol.carm.lfsr`, :mod:`~glvol.carm.code` — the code (7.1, Fig. 7.2);
* :mod:`~glvol.carm.uniqueness`, :mod:`~glvol.carm.plot` — Eq. 7.1 and the Fig. 7.4 twin;
* :mod:`~glvol.carm.target`, :mod:`~glvol.carm.materials`, :mod:`~glvol.carm.export` — the
  plate and beads as geometry, meshes and a machine-shop bead table;
* :mod:`~glvol.carm.lattice` — rectified bead centres -> lines, positions, faces;
* :mod:`~glvol.carm.decode` — observed sub-pattern -> place on the plate -> 2D–3D matches;
* :mod:`~glvol.carm.pose` — matches -> C-arm pose (RANSAC EPnP + Levenberg–Marquardt);
* :mod:`~glvol.carm.views` — C-arm views of the target for tests and simulation;
* :mod:`~glvol.carm.chords`, :mod:`~glvol.carm.projector`, :mod:`~glvol.carm.instruments`,
  :mod:`~glvol.carm.distortion`, :mod:`~glvol.carm.simulate` — simulated X-rays with ground truth;
* :mod:`~glvol.carm.detect`, :mod:`~glvol.carm.lines`, :mod:`~glvol.carm.rectify`,
  :mod:`~glvol.carm.image_pose` — from an X-ray to the pose (:func:`pose_from_image`);
* :mod:`~glvol.carm.calibrate`, :mod:`~glvol.carm.registration`, :mod:`~glvol.carm.study` — the
  seven intrinsics from views of the target, the AD registration that follows, the measurements;
* :mod:`~glvol.carm.occlusion`, :mod:`~glvol.carm.charuco` — occluders hiding a chosen share of the
  code's positions, and the ChArUco board as the peer in the same X-rays.

docs/carm.md has the measured numbers.
"""
from .calibrate import Calibration, calibrate
from .charuco import CharucoTarget, charuco_pose, detect_charuco, evaluate_charuco
from .code import DEFAULT_ROW_STEPS, TargetCode, encode_line
from .decode import Match, correspondences, decode
from .detect import BeadDetections, bead_mask, detect_beads
from .distortion import Distortion
from .export import read_bead_table, read_target, write_bead_table, write_meshes
from .image_pose import ImagePose, TargetReading, pose_from_image, read_target_image
from .instruments import Needle, Probe
from .lattice import Lattice, ObservedPattern, recover_lattice
from .lfsr import GOLD_PAIR_6, gold_sequence, m_sequence
from .lines import find_lines, vanishing_point
from .materials import ACRYLIC, STEEL, XrayMaterial
from .occlusion import occluded_spec, occluder_covering, position_visibility, positions_in_field
from .plot import plot_uniqueness
from .pose import TargetPose, solve_pose
from .projector import target_line_integral
from .rectify import Rectification, rectify
from .registration import bead_free_xray, bead_free_xray_and_holes, refill_holes, register_from_target
from .simulate import SimulatedView, ViewSpec, XraySimulator, random_specs, read_truth, write_view
from .target import BeadTarget
from .uniqueness import Uniqueness, analyze
from .views import plane_points, target_view, visible_beads

__all__ = [
    "TargetCode", "DEFAULT_ROW_STEPS", "encode_line", "GOLD_PAIR_6", "gold_sequence", "m_sequence",
    "Uniqueness", "analyze", "plot_uniqueness", "BeadTarget", "XrayMaterial", "ACRYLIC", "STEEL",
    "write_bead_table", "read_bead_table", "read_target", "write_meshes", "Lattice", "ObservedPattern",
    "recover_lattice", "Match", "decode", "correspondences", "TargetPose", "solve_pose", "target_view",
    "visible_beads", "plane_points", "target_line_integral", "Probe", "Needle", "Distortion", "XraySimulator",
    "ViewSpec", "SimulatedView", "random_specs", "write_view", "read_truth", "BeadDetections", "detect_beads",
    "bead_mask", "find_lines", "vanishing_point", "Rectification", "rectify", "ImagePose", "pose_from_image",
    "TargetReading", "read_target_image", "Calibration", "calibrate", "bead_free_xray", "register_from_target",
    "bead_free_xray_and_holes", "refill_holes", "position_visibility", "positions_in_field", "occluder_covering",
    "occluded_spec", "CharucoTarget", "detect_charuco", "charuco_pose", "evaluate_charuco",
]
