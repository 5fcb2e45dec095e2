"""Occlusion under control and the ChArUco peer (no GL: the targets in air, 256² of 0.45 mm)."""
import numpy as np
import pytest

from glvol.carm.charuco import CharucoTarget, charuco_pose, detect_charuco, evaluate_charuco
from glvol.carm.materials import ACRYLIC, STEEL
from glvol.carm.occlusion import occluded_spec, position_visibility, positions_in_field
from glvol.carm.simulate import ViewSpec, XraySimulator
from glvol.drr.carm import CArm
from glvol.errors import TargetDecodeError, ValidationError

CARM = CArm((256, 256), (0.45, 0.45), 1000.0, 750.0)
#: A view of about 70 code positions (the 4.5" field at the plate's 1.5x magnification).
SPEC = ViewSpec(lateral_deg=12.0, craniocaudal_deg=-8.0, isocentre_mm=(0.0, 0.0, 0.0), i0=2.0e4, seed=3)


@pytest.fixture(scope="module")
def simulator():
    return XraySimulator(None, carm=CARM, supersampling=2)


def test_the_occluder_hides_about_the_share_of_the_positions_asked_for(simulator):
    n = positions_in_field(simulator, SPEC)
    assert n >= 40
    clear = position_visibility(simulator.simulate(occluded_spec(simulator, SPEC, 0.0), noise=False))
    assert clear["positions_in_field"] == n and clear["positions_occluded"] == 0
    half = position_visibility(simulator.simulate(occluded_spec(simulator, SPEC, 0.5, angle_deg=60.0), noise=False))
    assert half["positions_in_field"] == n
    assert 0.4 <= half["occluded_share"] <= 0.6
    with pytest.raises(ValidationError, match="share"):
        occluded_spec(simulator, SPEC, 1.0)


def test_the_charuco_plate_integrates_steel_where_the_board_is_black():
    board = CharucoTarget()
    black = board.black()
    assert 0.6 < black.mean() < 0.8  # chessboard squares and the markers' black cells
    # straight down through the centre of the first (black) square and of the square beside it (white, a marker's
    # margin at its corner)
    sq = board.square_mm
    o = np.array([[board.origin_mm[0] + 0.5 * sq, board.origin_mm[1] + 0.5 * sq, -50.0],
                  [board.origin_mm[0] + 1.05 * sq, board.origin_mm[1] + 0.05 * sq, -50.0]])
    d = np.tile([0.0, 0.0, 1.0], (2, 1))
    integral = board.line_integral(o, d)
    plate = ACRYLIC.mu() * board.plate.thickness_mm
    assert integral[0] == pytest.approx(plate + (STEEL.mu() - ACRYLIC.mu()) * board.steel_mm, rel=1e-6)
    assert integral[1] == pytest.approx(plate, rel=1e-6)


def test_the_charuco_board_is_decoded_and_posed_from_one_view(simulator):
    r = evaluate_charuco(simulator, CharucoTarget(), SPEC)
    assert r["outcome"] == "pose", r["reason"]
    assert r["corners"] >= 6 and r["wrong_corners"] == 0
    assert r["source_mm"] < 15.0 and r["rotation_deg"] < 1.0  # a single plane: weaker than the beads' two
    assert r["rms_px"] < 1.0


def test_an_image_without_the_board_is_refused(simulator):
    view = simulator.simulate(SPEC)  # the bead plate, no board
    with pytest.raises(TargetDecodeError, match="no ChArUco marker|too few ChArUco corners"):
        charuco_pose(view.image, view.carm, CharucoTarget(), view.distortion)
    with pytest.raises(TargetDecodeError, match="no pixels with photons"):
        detect_charuco(np.zeros((64, 64)), CharucoTarget())


def test_a_board_larger_than_the_plate_is_refused():
    with pytest.raises(ValidationError, match="do not fit"):
        CharucoTarget(squares=(30, 15))
