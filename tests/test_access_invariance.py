"""Invariance and hard cases of issue 13 on the GPU kernel (glvol.access.gpu) and the fast method
(glvol.access.fast), where tests/test_access_reference.py pins them down on the float64 reference.

* A rigid motion of every input (target, blockers: their world_from_voxel) moves the output with it:
  the output grid is centred on the target's centroid and turned like the blocking grid (glvol.access.grid),
  so voxel i of the moved output lies at motion · (voxel i of the still one), and the two volumes are
  compared voxel for voxel, i.e. at corresponding world points. What differs is only where float32
  texture coordinates and filtering weights round (tolerances at the tests).
* A target touching the ROI sphere from outside: finite values everywhere, the reference's values.
* A target inside a blocker (thesis 6.2.2, 6.3.1: the target is the light source, b · (1 − I_T) with
  ``clear_target``): only the host outside the target blocks; every path leaving the host crosses at
  least its wall, so with a wall thicker than ε everything beyond the host is unsafe; no NaN.
* The chest CT's anisotropic 0.7 × 0.7 × 2.5 mm voxels give the isotropic answer on the GPU and with
  the fast method too.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from glvol import access
from glvol.access import classes, fast, gpu, reference

from access_cases import ball, ball_blocker, ball_target, centres, grid
from test_access_gpu import assert_matches_reference, rotation
from test_access_reference import anisotropic_case, invariance_case

#: The fast method may change the safe / medium / unsafe class of this share of ROI voxels (the issue's bound).
CLASS_SHARE = 0.01


def svv_class_share(a, b) -> float:
    """Share of ``b``'s ROI voxels whose SVV class differs in ``a``."""
    roi = b.in_roi
    return float(np.mean(classes.svv_classes(a.values[roi]) != classes.svv_classes(b.values[roi])))


def quiet_fast(case, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fast.FastMethodWarning)  # small targets fall back to their own elements
        return fast.path_safety_fast(case, **options)


MOTION = np.eye(4)
MOTION[:3, :3] = rotation((1, 2, 3), 37.0)
MOTION[:3, 3] = (40.0, -25.0, 12.5)


# ---- invariance ---------------------------------------------------------------------------------


def test_moving_every_input_together_moves_the_gpu_output_with_them(glctx):
    # Tolerance: the blocking kinds within 1e-3 of their largest value at every voxel (float32 texture
    # coordinates of a grid 40 mm from the origin and the driver's filtering weights); SVV within 0.05
    # points on average, and at most 1 % of the voxels more than 1e-3 points apart (a ray at ε).
    still, turned = invariance_case(), invariance_case(MOTION)
    np.testing.assert_allclose(turned.grid.world_from_voxel, MOTION @ still.grid.world_from_voxel, atol=1e-9)
    np.testing.assert_allclose(centres(turned.grid.shape, turned.grid.world_from_voxel),
                               centres(still.grid.shape, still.grid.world_from_voxel) @ MOTION[:3, :3].T + MOTION[:3, 3],
                               atol=1e-9)  # voxel i of the moved output is the moved voxel i
    a, b = gpu.path_safety(still, glctx=glctx), gpu.path_safety(turned, glctx=glctx)
    assert (a["svv"].values[a["svv"].in_roi] < 100).mean() > 0.2  # both blockers cast shadows
    assert_matches_reference(b, a)


def test_moving_every_input_together_moves_the_fast_output_with_them(glctx):
    # The fast method's clusters are cells of the target's own lattice turned with it, so its output moves
    # too: the classes agree on all but 1 % of the voxels.
    still, turned = invariance_case(), invariance_case(MOTION)
    a = quiet_fast(still, kinds=["svv"], glctx=glctx)["svv"]
    b = quiet_fast(turned, kinds=["svv"], glctx=glctx)["svv"]
    assert np.array_equal(a.in_roi, b.in_roi)
    assert svv_class_share(b, a) <= CLASS_SHARE
    assert np.abs(b.values[b.in_roi] - a.values[a.in_roi]).mean() < 0.05


def test_moved_inputs_on_the_gpu_give_the_still_reference_at_the_moved_points(glctx):
    # Across implementations: the GPU on the moved case against the float64 reference on the still case,
    # at the same voxel indices (= corresponding world points); the GPU tolerances of test_access_gpu.py.
    assert_matches_reference(gpu.path_safety(invariance_case(MOTION), glctx=glctx),
                             reference.path_safety(invariance_case()))


# ---- a target touching the ROI boundary --------------------------------------------------------------


def touching_case():
    """A ball target (r 2.5 mm at the origin, 0.5 mm voxels) whose surface touches the ROI sphere (centre
    (5.5, 0, 0) mm, r 3 mm, 1 mm voxels) at x = 2.5 mm, and an impassable ball (r 1.2 mm at (4, 3, 0))
    shadowing part of the ROI."""
    target = ball_target((0, 0, 0), 2.5, spacing=0.5)
    blocker = ball_blocker((4.0, 3.0, 0), 1.2, level=3, shape=(24, 24, 16), spacing=0.5, grid_centre=(4.0, 3.0, 0))
    return access.prepare(target, [blocker], margin_mm=0.0, grid=access.output_grid((5.5, 0, 0), 3.0, 1.0))


def test_a_target_touching_the_roi_boundary_gives_the_reference_on_the_gpu(glctx):
    case = touching_case()
    tangent = case.grid.centre_world - (3.0, 0, 0)
    assert np.linalg.norm(tangent - (2.5, 0, 0)) < 1e-9 and case.target.contains(tangent[None])[0]
    out, ref = gpu.path_safety(case, glctx=glctx), reference.path_safety(case)
    svv = out["svv"]
    for result in out.values():
        assert np.all(np.isfinite(result.values[result.in_roi]))
    assert svv.values[0, 3, 3] == pytest.approx(100.0)  # the tangent point: on the target, nothing between
    assert (svv.values[svv.in_roi] < 90).any()  # the ball shadows part of the ROI
    assert_matches_reference(out, ref)


def test_a_target_touching_the_roi_boundary_keeps_its_classes_with_the_fast_method(glctx):
    case = touching_case()
    brute = gpu.path_safety(case, "svv", glctx=glctx)["svv"]
    out = quiet_fast(case, kinds=["svv"], glctx=glctx)["svv"]
    assert np.all(np.isfinite(out.values[out.in_roi]))
    assert svv_class_share(out, brute) <= CLASS_SHARE


# ---- a target inside a blocker -------------------------------------------------------------------


def inside_case(clear_target=True):
    """A ball target (r 2 mm) inside a vulnerable ball (r 6 mm, level 2, weight 1); ROI 9 mm at 1.5 mm."""
    host = ball_blocker((0, 0, 0), 6.0, level=2, shape=(30, 30, 30), spacing=0.5)
    return access.prepare(ball_target((0, 0, 0), 2.0), [host], margin_mm=0.0, roi_radius_mm=9.0, spacing_mm=1.5,
                          clear_target=clear_target)


def beyond_host(result) -> np.ndarray:
    d = np.linalg.norm(result.grid.points_world(), axis=1).reshape(result.grid.shape)
    return result.in_roi & (d > 6.5)


def test_a_target_inside_a_blocker_is_unsafe_beyond_the_host_and_never_nan_on_the_gpu(glctx):
    # The model (clear_target, the default): the host's wall, >= 4 mm of weight 1 on every ray (> ε),
    # blocks every path out of it, so beyond the host SVV is 0 and the blocking kinds positive; with the
    # target's own voxels counted (clear_target=False) the blocking kinds can only grow.
    cut, whole = gpu.path_safety(inside_case(), glctx=glctx), gpu.path_safety(inside_case(False), glctx=glctx)
    outside = beyond_host(cut["svv"])
    assert outside.sum() > 200
    assert np.all(classes.svv_classes(cut["svv"].values[outside]) == classes.UNSAFE)
    assert np.all(cut["svv"].values[outside] == 0.0)
    for kind, result in cut.items():
        assert not np.any(np.isnan(result.values[result.in_roi])), kind
        if kind != "svv":
            assert np.all(result.values[outside] > 0.0), kind
            top = np.max(whole[kind].values[outside])
            assert np.all(result.values[outside] <= whole[kind].values[outside] + 1e-5 * top), kind
    assert np.all(cut["ivbv"].values[outside] < whole["ivbv"].values[outside])  # IVBV's rays cross the target


def test_a_target_inside_a_blocker_is_unsafe_beyond_the_host_and_never_nan_with_the_fast_method(glctx):
    out = quiet_fast(inside_case(), glctx=glctx)
    outside = beyond_host(out["svv"])
    assert np.all(classes.svv_classes(out["svv"].values[outside]) == classes.UNSAFE)
    for kind, result in out.items():
        assert not np.any(np.isnan(result.values[result.in_roi])), kind


# ---- anisotropic voxels --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def aniso_iso(glctx):
    """SVV of the anisotropic (0.7 × 0.7 × 2.5 mm) and the isotropic (0.5 mm) case on the GPU."""
    aniso, iso = anisotropic_case((0.7, 0.7, 2.5)), anisotropic_case(0.5)
    return aniso, gpu.path_safety(aniso, "svv", glctx=glctx)["svv"], gpu.path_safety(iso, "svv", glctx=glctx)["svv"]


def test_anisotropic_voxels_give_the_isotropic_answer_on_the_gpu(aniso_iso):
    # The reference's tolerance (tests/test_access_reference.py): the safe / unsafe split (SVV >= 50 %)
    # agrees on 95 % of the ROI; the 2.5 mm voxels put the ball's boundary off by up to 1.25 mm along z.
    aniso, a, b = aniso_iso
    assert aniso.step_mm == pytest.approx(0.35)  # half the smallest spacing
    roi = a.in_roi
    assert (a.values[roi] < 50).sum() > 10  # a real shadow
    assert np.mean((a.values[roi] < 50) == (b.values[roi] < 50)) > 0.95
    assert a.values[4, 4, 8] == 0.0 and b.values[4, 4, 8] == 0.0  # z = +12 mm: behind the ball
    assert a.values[4, 4, 0] == 100.0 and b.values[4, 4, 0] == 100.0  # z = -12 mm: clear


def test_anisotropic_voxels_keep_their_classes_with_the_fast_method(glctx, aniso_iso):
    aniso, brute, _ = aniso_iso
    out = quiet_fast(aniso, kinds=["svv"], glctx=glctx)["svv"]
    assert np.all(np.isfinite(out.values[out.in_roi]))
    assert svv_class_share(out, brute) <= CLASS_SHARE
