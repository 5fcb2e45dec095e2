"""C-arm calibration from simulated views of the target: seven intrinsics recovered (thesis 7.1–7.2).

The target in air (no CT: no GL needed), 256² pixels of 0.45 mm, a distortion four times the
default image intensifier's so that 256² pixels (r ≤ 0.058 in normalized coordinates) show it
(≈ 2.5 px at the rim), nominal intrinsics 2 % and 4 px off.
"""
import numpy as np
import pytest

from glvol.carm.calibrate import calibrate
from glvol.carm.distortion import Distortion
from glvol.carm.simulate import XraySimulator, random_specs
from glvol.drr.carm import CArm
from glvol.errors import TargetDecodeError

TRUE = CArm((256, 256), (0.45, 0.45), 1000.0, 750.0, (129.0, 126.5))
DISTORTION = Distortion(6.0, 80.0, 0.02, -0.015)
NOMINAL = CArm((256, 256), (0.45, 0.45), 980.0, 750.0, (125.0, 130.0))


@pytest.fixture(scope="module")
def images():
    sim = XraySimulator(None, carm=TRUE, distortion=DISTORTION, supersampling=1)
    return [sim.simulate(s).image for s in random_specs(12, seed=4, collimated=0.0, probe=0.0, needle=0.0)]


def _distortion_difference_px(carm_a, dist_a, carm_b, dist_b):
    """Largest difference between how far two models' distortions move the pixels of the image circle."""
    g = np.stack(np.meshgrid(np.linspace(0, 256, 17), np.linspace(0, 256, 17)), -1).reshape(-1, 2)
    g = g[np.linalg.norm(g - 128, axis=1) <= 128]
    return float(np.abs((dist_a.distort_points(g, carm_a) - g) - (dist_b.distort_points(g, carm_b) - g)).max())


def test_calibration_recovers_the_intrinsics_and_the_distortion(images):
    cal = calibrate(images, NOMINAL)
    assert cal.views >= 10 and cal.test_points > 100
    # measured with 14 views: SDD 0.17 %, principal point 2.5 px off (over a 6.6° half-field it trades against the
    # tangential terms and the views' poses), distortion fields 0.08 px apart, cross-validated error 0.04 px
    assert cal.carm.source_to_detector_mm == pytest.approx(1000.0, rel=5e-3)
    assert np.linalg.norm(np.subtract(cal.carm.principal_point_px, TRUE.principal_point_px)) < 5.0
    assert _distortion_difference_px(TRUE, DISTORTION, cal.carm, cal.distortion) < 0.3
    assert _distortion_difference_px(TRUE, DISTORTION, NOMINAL, Distortion()) > 2.0  # what was there to recover
    assert cal.cross_validated_px < 0.3 and cal.rms_px < 0.3
    assert cal.to_dict()["format"] == "glvol.carm.calibration/1"


def test_calibration_needs_readable_views(images):
    blank = [np.full((256, 256), 0.3)] * 6
    with pytest.raises(TargetDecodeError, match="too few readable views: [0-4] of"):
        calibrate(images[:3] + blank, NOMINAL)
