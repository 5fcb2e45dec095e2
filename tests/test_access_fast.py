"""The fast path-safety method (glvol.access.fast) against the brute-force kernel (glvol.access.gpu).

What is exact and what is approximate, and the tolerances:

* Empty-space skipping (glsl/access/skip.glsl) skips only samples that read 0, so its sums are the
  brute force's to the bit, every kind, every case.
* Clustered elements are a coarser quadrature of the surface integrals. With 1 mm clusters on the
  analytic cases (most of whose small targets fall back to their own elements, see
  glvol.access.fast; those that cluster: the far blocker and the far slab): at most 1 % of the ROI
  voxels change class (the issue's bound) and the blocking kinds (ISBV, IVBV, BVV) stay within 10 % of
  their largest value at every voxel (measured at most 7.1 %, ISBV of the slab: a cluster's merged
  normal and point turn and move its members' rays).
* The exact pass gives the brute force's values at the voxels it recomputes (a band that holds every
  SVV: all of them).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import ndimage

from glvol.access import classes, empty, fast, gpu, refine
from glvol.errors import ValidationError

from glvol import access
from access_cases import ball_blocker, ball_target, grid, shell
from test_access_gpu import CASES, one_voxel_target

CLASS_SHARE = 0.01
BLOCKING_MAX = 0.1


def clustered_case():
    """A finely meshed ball target (r 4 mm, 0.5 mm voxels) between three blockers; ROI 12 mm at 2 mm: its
    elements cluster at 1.5 mm into more than MIN_CLUSTERS."""
    target = ball_target((0, 0, 0), 4.0, spacing=0.5)
    blockers = [ball_blocker((8.0, 2.0, 0), 2.5, level=3, shape=(40, 40, 40)),
                ball_blocker((-7.0, -4.0, 3.0), 2.0, level=2, shape=(40, 40, 40), name="vessel")]
    return access.prepare(target, blockers, margin_mm=1.0, roi_radius_mm=12.0, spacing_mm=2.0, step_mm=0.5)


def class_changes(a: dict, b: dict) -> float:
    roi = b["svv"].in_roi
    return float(np.mean(classes.svv_classes(a["svv"].values[roi]) != classes.svv_classes(b["svv"].values[roi])))


@pytest.mark.parametrize("name", sorted(CASES))
def test_skipping_empty_space_gives_the_brute_force_sums_to_the_bit(glctx, name):
    case = CASES[name]()
    brute = gpu.path_safety(case, glctx=glctx)
    skipped = gpu.path_safety(case, glctx=glctx, skip_empty=True)
    for kind in brute:
        np.testing.assert_array_equal(skipped[kind].values, brute[kind].values, err_msg=kind)


@pytest.mark.parametrize("name", sorted(CASES))
def test_clustered_elements_keep_the_classes_and_the_blocking_kinds_close(glctx, name):
    case = CASES[name]()
    brute = gpu.path_safety(case, glctx=glctx)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fast.FastMethodWarning)  # the one-voxel target falls back (tested below)
        out = fast.path_safety_fast(case, cluster_mm=1.0, glctx=glctx)
    assert class_changes(out, brute) <= CLASS_SHARE
    for kind in ("isbv", "ivbv", "bvv"):
        roi = brute[kind].in_roi
        diff = np.abs(out[kind].values[roi] - brute[kind].values[roi])
        top = float(np.max(np.abs(brute[kind].values[roi]))) or 1.0
        assert diff.max() <= BLOCKING_MAX * top, (kind, diff.max() / top)


def test_a_band_holding_every_svv_gives_the_brute_force_exactly(glctx):
    case = clustered_case()
    brute = gpu.path_safety(case, glctx=glctx)
    report = refine.RefinementReport()
    out = fast.path_safety_fast(case, cluster_mm=1.5, svv_band=100.0, glctx=glctx, report=report)
    assert report.cluster_elements < report.elements and report.band_voxels == report.roi_voxels
    for kind in brute:
        np.testing.assert_array_equal(out[kind].values, brute[kind].values, err_msg=kind)


def test_a_target_smaller_than_a_cluster_falls_back_to_its_own_elements_and_says_so(glctx):
    case = one_voxel_target()
    report = refine.RefinementReport()
    with pytest.warns(fast.FastMethodWarning, match="bounding radius"):
        out = fast.path_safety_fast(case, cluster_mm=4.0, glctx=glctx, report=report)
    assert report.cluster_mm == 0.0 and report.cluster_elements == report.elements
    assert any("clustering" in line for line in report.fallbacks)
    brute = gpu.path_safety(case, glctx=glctx)
    for kind in brute:  # its own elements, skipping: the brute force to the bit
        np.testing.assert_array_equal(out[kind].values, brute[kind].values, err_msg=kind)


def test_without_svv_the_missing_class_guard_is_reported(glctx):
    case = clustered_case()
    report = refine.RefinementReport()
    with pytest.warns(fast.FastMethodWarning, match="no SVV"):
        fast.path_safety_fast(case, "isbv", cluster_mm=1.5, glctx=glctx, report=report)
    assert report.band_voxels == 0 and report.cluster_elements < report.elements


def test_a_one_voxel_target_gives_finite_values_at_every_roi_voxel(glctx):
    case = one_voxel_target()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fast.FastMethodWarning)
        out = fast.path_safety_fast(case, glctx=glctx)
    for kind, result in out.items():
        assert np.all(np.isfinite(result.values[result.in_roi])), kind


def test_a_blocker_enclosing_the_target_leaves_every_voxel_beyond_it_unsafe_without_nan(glctx):
    m = grid((36, 36, 36), 0.5)
    cage = access.blocker_from_mask(shell((36, 36, 36), m, (0, 0, 0), 5.0, 6.5), 3, name="cage", world_from_voxel=m)
    case = access.prepare(ball_target((0, 0, 0), 4.0, spacing=0.5), [cage], margin_mm=0.0, roi_radius_mm=12.0,
                          spacing_mm=2.0)  # an impassable shell 5 ... 6.5 mm around a 4 mm ball
    report = refine.RefinementReport()
    out = fast.path_safety_fast(case, cluster_mm=1.5, glctx=glctx, report=report)
    assert report.cluster_elements < report.elements
    svv = out["svv"]
    roi = svv.in_roi
    beyond = roi & (np.linalg.norm(case.grid.points_world(), axis=1).reshape(case.grid.shape) > 7.0)
    assert beyond.any() and np.all(classes.svv_classes(svv.values[beyond]) == classes.UNSAFE)
    for kind, result in out.items():
        assert not np.any(np.isnan(result.values[roi])), kind


def test_clusters_keep_the_surface_area_and_each_facing_side():
    surface = ball_target((0, 0, 0), 4.0, spacing=0.5).surface
    merged = fast.cluster_elements(surface, 2.0)
    assert merged.count < surface.count / 4
    assert merged.total_area_mm2 == pytest.approx(surface.total_area_mm2, rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(merged.normals_world, axis=1), 1.0, atol=1e-12)
    # a ball's clusters point outward: the merged normal agrees with the direction from the centre
    outward = merged.points_world / np.linalg.norm(merged.points_world, axis=1)[:, None]
    assert np.min(np.sum(outward * merged.normals_world, axis=1)) > 0.7


def test_a_field_reads_zero_everywhere_within_its_free_radius():
    rng = np.random.default_rng(3)
    field = np.zeros((20, 18, 12))
    field[tuple(rng.integers(0, (20, 18, 12), size=(6, 3)).T)] = rng.uniform(0.5, 2.0, 6)
    m = grid(field.shape, (0.7, 0.7, 2.5))
    free = empty.free_radius(field, m)
    idx = np.argwhere(free > 0)
    v = idx[rng.integers(0, len(idx), 4000)]
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    r = free[tuple(v.T)] * rng.uniform(0.0, 0.999, 4000)
    q_world = (v @ m[:3, :3].T + m[:3, 3]) + r[:, None] * d  # points within the free radius of v
    q = (q_world - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    assert np.all(ndimage.map_coordinates(field, q.T, order=1, mode="constant", cval=0.0) == 0.0)
    assert np.all(free[field != 0] < 0)


def test_bad_fast_method_options_are_refused(glctx):
    case = one_voxel_target()
    for options in ({"cluster_mm": -1.0}, {"svv_band": 120.0}, {"coarse_stride": 3}, {"near_mm": -2.0}):
        with pytest.raises(ValidationError):
            fast.path_safety_fast(case, glctx=glctx, **options)
