"""The GPU path-safety kernel (glsl/access/path_safety.comp, glvol.access.gpu) against the float64
reference (glvol.access.reference), its chunking, its specialization, and the fast method.

Tolerances (every kind, every case below, every ROI voxel), and why:

* ISBV, IVBV, BVV: |GPU − reference| <= 1e-3 of the kind's largest value at every voxel and 1e-4 on
  average. The kernel takes the reference's samples (the same N = ⌈L/γ⌉, the same midpoints, the
  same box clipping) in float32 with the driver's trilinear filtering. Measured on llvmpipe (float32
  filtering weights): 1.1e-6 at worst, 1e-8 on average — the round-off of float32 sums of tens to
  thousands of terms. The headroom is for GPUs whose filtering weights carry 8 fractional bits: each
  sample then errs by up to 2⁻⁹ of the difference between neighbouring texels, with a sign that
  changes along the ray.
* SVV: at most 1 % of the ROI voxels differ by more than 1e-3 percentage points, and the mean
  difference is below 0.05 points. A ray whose B lies within round-off of ε can land on the other side
  of it and move SVV by that element's share of the front area (measured: no voxel moved; values
  agree to 3e-7 points).
* The ROI (NaN outside the sphere) is the same voxel set.
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

from glvol import access
from glvol.access import chunks, classes, gpu, reference, refine
from glvol.gl import layout
from glvol.gl.shader import GLSL_ROOT, assemble

from access_cases import ball, ball_blocker, ball_target, grid, one_point_grid, shell, two_blockers
from glslpp import active_source

BLOCKING_MAX, BLOCKING_MEAN = 1e-3, 1e-4
SVV_POINTS, SVV_SHARE, SVV_MEAN = 1e-3, 0.01, 0.05

HEADERS = sorted(p.relative_to(GLSL_ROOT).as_posix() for p in (GLSL_ROOT / "access").glob("*.glsl"))


def rotation(axis, degrees) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    t = np.radians(degrees)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


# ---- the cases (tests/access_cases.py's balls and shells), small enough for the float64 reference -----


def no_blocker():
    return access.prepare(ball_target((0, 0, 0), 2.0), [], roi_radius_mm=6.0, spacing_mm=1.5)


def shadow_cone():
    # a one-voxel target and an impassable ball of radius 3 mm at 7 mm: the tangent-cone shadow
    blocker = ball_blocker((7.0, 0, 0), 3.0, level=3, shape=(64, 32, 32), spacing=0.25, grid_centre=(3.5, 0, 0))
    return access.prepare(ball_target((0, 0, 0), 0.1, spacing=0.5), [blocker], margin_mm=0.0, roi_radius_mm=14.0,
                          spacing_mm=2.0)


def far_blocker_point():
    # BVV's i² sample volumes: a small ball far from x inside the pyramid; x one point
    blocker = ball_blocker((10.0, 0, 0), 1.5, level=2, shape=(140, 28, 28), spacing=0.25, grid_centre=(15, 0, 0))
    return access.prepare(ball_target((0, 0, 0), 4.0, spacing=0.5), [blocker], margin_mm=0.0,
                          grid=one_point_grid((30.0, 0, 0)))


def slab_far_away():
    # a 2 mm slab across every ray from a ball target to a point 400 mm away
    m = grid((30, 30, 80), 1.0, (0, 0, 20.0))
    slab = np.zeros((30, 30, 80))
    slab[:, :, 40:42] = 1.0
    blocker = access.blocker_from_map(slab, 2, world_from_voxel=m, name="slab")
    target = ball_target((0, 0, 0), 3.0, spacing=0.5, offset=(0.13, -0.21, 0.07))
    return access.prepare(target, [blocker], margin_mm=0.0, grid=one_point_grid((0.0, 0.0, 400.0)))


def moved_inputs():
    # every grid turned by 37° about (1, 2, 3) and moved: the matrices reach the kernel the right way round;
    # an impassable ball and a continuous vulnerable blob on grids of their own, a 3 mm margin
    motion = np.eye(4)
    motion[:3, :3] = rotation((1, 2, 3), 37.0)
    motion[:3, 3] = (40.0, -25.0, 12.5)
    t_grid = motion @ grid((9, 9, 9), 1.0)
    target = access.target_from_mask(ball((9, 9, 9), grid((9, 9, 9), 1.0), (0, 0, 0), 2.0), world_from_voxel=t_grid)
    b_grid = grid((28, 24, 24), 1.0, (1.0, 0, 0))
    bone = access.blocker_from_mask(ball((28, 24, 24), b_grid, (6.0, 1.0, 0), 2.5), 3, name="bone",
                                    world_from_voxel=motion @ b_grid)
    m_grid = grid((20, 20, 20), 1.25, (-4.0, 0, 0))
    idx = np.stack(np.meshgrid(*[np.arange(20.0)] * 3, indexing="ij"), axis=-1)
    d = np.linalg.norm(idx @ m_grid[:3, :3].T + m_grid[:3, 3] - np.array([-7.0, -1.0, 2.0]), axis=-1)
    blob = access.blocker_from_map(np.exp(-0.5 * (d / 2.0) ** 2), 2, name="blob", world_from_voxel=motion @ m_grid)
    return access.prepare(target, [bone, blob], margin_mm=3.0, roi_radius_mm=9.0, spacing_mm=2.25)


def one_voxel_target():
    blocker = ball_blocker((3.0, 0, 0), 1.0, level=3, shape=(20, 12, 12), spacing=0.5, grid_centre=(2, 0, 0))
    return access.prepare(ball_target((0, 0, 0), 0.1), [blocker], margin_mm=0.0, roi_radius_mm=5.0, spacing_mm=1.0)


def target_beyond_roi():
    mask = np.zeros((6, 6, 16), dtype=bool)
    mask[2:4, 2:4, 2:14] = True
    target = access.target_from_mask(mask, world_from_voxel=grid(mask.shape, 1.0))
    blocker = ball_blocker((3.0, 0, 0), 1.0, level=3, shape=(16, 16, 24), spacing=1.0)
    return access.prepare(target, [blocker], margin_mm=0.0, roi_radius_mm=4.0, spacing_mm=1.0)


def anisotropic():
    spacing = np.array([0.7, 0.7, 2.5])
    shape = tuple(int(v) for v in np.ceil(np.array([24.0, 24.0, 30.0]) / spacing))
    m = grid(shape, spacing, (0, 0, 4.0))
    blocker = access.blocker_from_mask(ball(shape, m, (0, 0, 8.0), 2.0), 3, name="ball", world_from_voxel=m)
    return access.prepare(ball_target((0, 0, 0), 3.0, spacing=spacing), [blocker], margin_mm=2.0,
                          grid=access.output_grid((0, 0, 0), 12.0, 3.0))


def enclosing_shell():
    m = grid((28, 28, 28), 0.5)
    cage = access.blocker_from_mask(shell((28, 28, 28), m, (0, 0, 0), 3.5, 5.0), 3, name="cage", world_from_voxel=m)
    return access.prepare(ball_target((0, 0, 0), 2.0), [cage], margin_mm=0.0, roi_radius_mm=8.0, spacing_mm=2.0)


def target_inside_blocker():
    host = ball_blocker((0, 0, 0), 6.0, level=2, shape=(30, 30, 30), spacing=0.5)
    return access.prepare(ball_target((0, 0, 0), 2.0), [host], margin_mm=0.0, roi_radius_mm=9.0, spacing_mm=3.0)


def blocker_cut_by_its_grid():
    # a uniform vulnerable map that fills its whole (small) grid: b is 1 up to the map's last voxel
    # centres and fades to 0 beyond them (blocking_field pads with zeros; the texture border is 0 too)
    m = grid((6, 8, 8), 1.0, (6.0, 0.5, -0.25))
    blocker = access.blocker_from_map(np.ones((6, 8, 8)), 2, world_from_voxel=m, name="block")
    return access.prepare(ball_target((0, 0, 0), 2.0), [blocker], margin_mm=0.0, roi_radius_mm=10.0, spacing_mm=2.5)


CASES = {f.__name__: f for f in (no_blocker, shadow_cone, two_blockers, far_blocker_point, slab_far_away,
                                 moved_inputs, one_voxel_target, target_beyond_roi, anisotropic, enclosing_shell,
                                 target_inside_blocker, blocker_cut_by_its_grid)}


def assert_matches_reference(out: dict, ref: dict) -> None:
    for name, expected in ref.items():
        got = out[name]
        roi = expected.in_roi
        assert np.array_equal(got.in_roi, roi), name
        a, b = got.values[roi], expected.values[roi]
        diff = np.abs(a - b)
        if name == "svv":
            assert np.mean(diff > SVV_POINTS) <= SVV_SHARE and diff.mean() <= SVV_MEAN, (name, diff.max())
        else:
            top = float(np.max(np.abs(b))) or 1.0
            assert diff.max() <= BLOCKING_MAX * top and diff.mean() <= BLOCKING_MEAN * top, (name, diff.max() / top)


# ---- every kind against the reference -----------------------------------------------------------


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_kind_matches_the_float64_reference(glctx, name):
    case = CASES[name]()
    assert_matches_reference(gpu.path_safety(case, glctx=glctx), reference.path_safety(case))


def test_without_blockers_the_gpu_sees_everything_and_nothing_blocks(glctx):
    out = gpu.path_safety(no_blocker(), glctx=glctx)
    roi = out["svv"].in_roi
    assert roi.sum() > 200 and not roi.all()  # the sphere inscribed in the cube
    assert np.all(out["svv"].values[roi] == 100.0)
    for kind in ("isbv", "ivbv", "bvv"):
        assert np.all(out[kind].values[roi] == 0.0)


def test_a_program_of_one_kind_gives_that_kind_as_the_full_program_does(glctx):
    case = moved_inputs()
    full = gpu.path_safety(case, glctx=glctx)
    for name in access.KINDS:
        alone = gpu.path_safety(case, name, glctx=glctx)
        assert list(alone) == [name]
        np.testing.assert_allclose(alone[name].values, full[name].values, rtol=1e-6, atol=1e-6, equal_nan=True)


# ---- chunks --------------------------------------------------------------------------------------


def test_chunked_dispatches_give_the_unchunked_sums_exactly(glctx):
    # Chunks split the output into slabs and a slab's elements into ranges; the sums of a voxel are
    # read back and added to in the same order, so they agree to the bit.
    case = two_blockers()
    with gpu.PathSafetyKernel(case, glctx) as kernel:
        whole = gpu.RunStats()
        one = kernel.grid_sums(case.grid, chunk_seconds=1e12, seconds_per_sample=1.0, stats=whole)
        fine, coarse = [], []
        ranges = kernel.grid_sums(case.grid, chunk_seconds=5e4, seconds_per_sample=1.0, on_chunk=fine.append)
        slabs = kernel.grid_sums(case.grid, chunk_seconds=3e6, seconds_per_sample=1.0, on_chunk=coarse.append)
    assert whole.chunks == 1
    assert len(fine) > 10 and any(c.element_begin > 0 for c in fine)  # element ranges of one layer
    assert 1 < len(coarse) < case.grid.shape[0] and any(c.unit_end - c.unit_begin > 1 for c in coarse)  # slabs
    for name in layout.ACCESS_SUMS.names:
        np.testing.assert_array_equal(ranges[name], one[name])
        np.testing.assert_array_equal(slabs[name], one[name])


def test_chunks_are_sized_from_the_measured_rate():
    # A device 10 times slower than assumed: after the first (probe) chunk every chunk holds about a
    # tenth of the samples the default rate would give it.
    schedule = chunks.ChunkSchedule(np.full(500, 100.0), 400, seconds=0.25)
    sizes = []
    for chunk in schedule:
        sizes.append(chunk.samples)
        schedule.measured(chunk, chunk.samples * 10 * chunks.DEFAULT_SECONDS_PER_SAMPLE)
    assert sizes[0] <= chunks.FIRST_CHUNK_SECONDS / chunks.DEFAULT_SECONDS_PER_SAMPLE
    later = np.array(sizes[2:-1]) * 10 * chunks.DEFAULT_SECONDS_PER_SAMPLE  # their measured durations
    assert np.all(later <= 0.25 + 1e-9) and np.median(later) > 0.2
    assert schedule.samples_done == pytest.approx(schedule.total_samples)


def test_each_dispatch_ends_well_under_a_second(glctx):
    # 2 ms chunks on a case of 20-50 ms (on a quiet machine; seconds under load): after the probe and
    # the first correction no dispatch runs for a second (500 times the target: the margin for a
    # machine other processes load unevenly; measured: 24-34 chunks of at most 13 ms).
    case = two_blockers()
    durations = []
    with gpu.PathSafetyKernel(case, glctx) as kernel:
        original = kernel._run

        def timed(*args):
            durations.append(original(*args))
            return durations[-1]

        kernel._run = timed
        kernel.grid_sums(case.grid, "svv", chunk_seconds=0.002)
    assert len(durations) > 3
    assert max(durations[2:]) < 1.0, durations


def test_an_interrupt_between_chunks_releases_every_gl_object(glctx):
    case = two_blockers()
    kernel = gpu.PathSafetyKernel(case, glctx)

    def stop(chunk):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with kernel:
            kernel.grid_sums(case.grid, chunk_seconds=0.01, on_chunk=stop)
    assert kernel._objects == []
    assert type(kernel.blocking.mglo).__name__ == "InvalidObject" and type(kernel.sums.mglo).__name__ == "InvalidObject"


# ---- specialization ------------------------------------------------------------------------------

#: Code that only a kind's own program holds (calls and member writes, not the record's declaration).
KIND_CODE = {
    "svv": [r"\bcombine_svv\b", r"\.clearArea\b", r"\bvisible_limit\b"],
    "isbv": [r"\bcombine_isbv\b", r"\.isbv\b"],
    "ivbv": [r"\bcombine_ivbv\b", r"\.ivbv\b", r"\.target_chord\s*="],
    "bvv": [r"\bcombine_bvv\b", r"\.bvv\b", r"\bbvv_weight\s*\(", r"\bbvv_sum\b"],
}


@pytest.mark.parametrize("left_out", sorted(access.KINDS))
def test_a_program_without_a_kind_holds_none_of_its_code(glctx, left_out):
    others = [k for k in access.KINDS if k != left_out]
    without = active_source(assemble(gpu.KERNEL, gpu.specialization(others)).text)
    alone = active_source(assemble(gpu.KERNEL, gpu.specialization([left_out])).text)
    for pattern in KIND_CODE[left_out]:
        assert not re.search(pattern, without), (left_out, pattern)
        assert re.search(pattern, alone), (left_out, pattern)
    glctx.ctx.compute_shader(assemble(gpu.KERNEL, gpu.specialization(others)).text).release()


def test_the_brute_force_kernel_has_8_cubed_work_groups_one_invocation_per_voxel():
    src = assemble(gpu.KERNEL, gpu.specialization(None)).text
    assert "#define ACCESS_GROUP_SIZE 8" in src
    code = active_source(src)
    assert re.search(r"layout\(local_size_x = ACCESS_GROUP_SIZE, local_size_y = ACCESS_GROUP_SIZE, "
                     r"local_size_z = ACCESS_GROUP_SIZE\) in;", code)
    assert "ACCESS_LIST_GROUP_SIZE" not in code


@pytest.mark.parametrize("header", HEADERS)
def test_every_access_header_has_a_guard_and_compiles_on_its_own(glctx, header, tmp_path):
    lines = [l for l in (GLSL_ROOT / header).read_text().splitlines() if l.strip() and not l.startswith("//")]
    guard = re.match(r"#ifndef (GLVOL_\w+_GLSL)$", lines[0])
    assert guard and lines[1] == f"#define {guard.group(1)}" and lines[-1] == "#endif", header
    root = tmp_path / "glsl"
    root.mkdir()
    (root / "access").symlink_to(GLSL_ROOT / "access")
    (root / "entry.comp").write_text(f'#version 430\nlayout(local_size_x = 1) in;\n#include "{header}"\nvoid main() {{}}\n')
    glctx.ctx.compute_shader(assemble("entry.comp", root=root).text).release()


# ---- the fast method -----------------------------------------------------------------------------


def refinement_case():
    """A ball target (r 3 mm) between three blockers; ROI 12 mm at 1 mm, step 0.5 mm."""
    target = ball_target((0, 0, 0), 3.0, spacing=1.0)
    blockers = [ball_blocker((8.0, 2.0, 0), 2.5, level=3, shape=(40, 40, 40)),
                ball_blocker((-6.0, -4.0, 3.0), 3.0, level=2, shape=(40, 40, 40), name="vessel"),
                ball_blocker((0.0, 9.0, -5.0), 1.5, level=3, shape=(40, 40, 40), name="bone")]
    return access.prepare(target, blockers, margin_mm=2.0, roi_radius_mm=12.0, spacing_mm=1.0, step_mm=0.5)


def test_the_fast_method_keeps_the_classes_and_computes_fewer_voxels(glctx):
    # Coarse-to-fine with stride 4: every voxel it computes is the brute force's own; the rest are
    # interpolated in cells whose corners agree. Tolerance: 1 % of the classes (the bound).
    # On a grid this small (25³, shadows of three blockers everywhere) most voxels lie next to a class
    # boundary, so it computes most of them (the refined share falls as 1/n: docs/access.md).
    # (cluster_mm=0, skip_empty=False, svv_band=0: the coarse-to-fine method alone; the fast method's
    # other parts are tested in tests/test_access_fast.py)
    case = refinement_case()
    brute = gpu.path_safety(case, "svv", glctx=glctx)
    report = refine.RefinementReport()
    alone = dict(cluster_mm=0.0, skip_empty=False, svv_band=0.0)
    fast = refine.path_safety_fast(case, "svv", coarse_stride=4, glctx=glctx, report=report, **alone)
    roi = brute["svv"].in_roi
    assert np.array_equal(fast["svv"].in_roi, roi)
    changed = classes.svv_classes(fast["svv"].values[roi]) != classes.svv_classes(brute["svv"].values[roi])
    assert changed.mean() <= 0.01
    assert report.exact_share < 1.0
    exact = refine.path_safety_fast(case, "svv", coarse_stride=1, glctx=glctx, **alone)  # every voxel: the brute force
    for name in brute:
        np.testing.assert_array_equal(exact[name].values, brute[name].values)
