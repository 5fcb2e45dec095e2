"""A CT cut off by its field of view: tissue on its box faces (docs/drr.md, "Volumes that end in tissue").

The DRR samples every volume with two layers of air on the faces where it has none
(``AttenuationVolume.with_air_border``), so a sample entering or leaving a ray's range adds 0, and
weighs each pixel of Ω in NCC by ω_p, a smoothstep of how deep its ray reaches into the CT's box,
so a pixel enters Ω with weight 0: E(x) is continuous, and the adjoint (the derivative of the
sample positions and of ω) is its exact gradient. Without them E jumps wherever a sample or a
pixel crosses the box faces: on this case central differences of E miss the adjoint by 150-280 %
at h = 1e-2 mm and by up to 1950 % at 1 mm.

The case: the pelvis phantom 32³ at 8 mm cut to 22 × 22 × 20 voxels (tissue on all six faces),
AP and lateral 32² views that see the whole box, and X-rays of the *whole* phantom (anatomy beyond
the CT's box, as in a real X-ray of a truncated CT), log-converted, no noise. Measured on llvmpipe
(pose ``OFFSET``), per component: adjoint vs float64 central differences of E 6.3e-4 at h = 1e-3 mm
(2e-5 rad), 3.7e-2 at 1e-2 mm (θ; E's kinks, see ``STEPS_MM``); adjoint vs the float64 chain rule
7.6e-6; GPU vs float64 per pixel (with the rim term) 1.6e-5 of the largest contribution, the rim
term holding the largest ones (its pixels are (I, J) outliers: the X-rays see anatomy the CT lacks).
The chest CT of the issue, with ``-m slow``, at the end.
"""
import numpy as np
import pytest

from glvol.drr import (AIR_BORDER_VOXELS, AttenuationVolume, CArm, Pose, carm_orientation, cost, cost_gradient, drr,
                       simulate_xray)
from glvol.drr import contributions
from glvol.drr.gpu import DrrRenderer
from glvol.phantoms import pelvis_ct

STEP_MM = 4.0
#: A start 5.5 mm / 2.7° off the truth at which no gradient component is near 0 (per mm and per 20 mrad).
OFFSET = np.array([-2.4, 4.0, -2.8, -0.006, -0.044, -0.012])
#: Central-difference steps of the float64 E (h mm, h / 50 rad) and the per-component tolerance at each. E is
#: continuous but has kinks (trilinear interpolation; the face that is nearest to a rim ray or clips it, where
#: dω/dx switches), which larger h averages over: 1e-3 is the best step (measured ≤ 6.3e-4 per component), at
#: 1e-2 θ is 3.7 % off. Without the air border and the rim weight E jumps: 150-280 % off in t_x, t_y, φ, θ at
#: 1e-2 (the jumps are sparse enough on this small case that h = 1e-3 mostly misses them: 1.1 % in φ).
BEST_STEP_MM = 1e-3
STEPS_MM = {BEST_STEP_MM: 0.01, 1e-2: 0.05}
#: Per-component relative tolerance of the adjoint against central differences of E (the issue's 1 %).
TOLERANCE = 0.01


def truncated_ct():
    """(ct, whole): the phantom cut to 22 × 22 × 20 voxels in the same object frame, and the whole phantom."""
    whole = AttenuationVolume.from_hu(pelvis_ct((32, 32, 32), 8.0))
    cut = np.eye(4)
    cut[:3, 3] = (5, 5, 6)  # voxel (0, 0, 0) of the cut is voxel (5, 5, 6) of the whole
    return AttenuationVolume(whole.mu[5:-5, 5:-5, 6:-6], whole.object_from_voxel @ cut), whole


def view(primary):
    """32² pixels of 11.3 mm at 1000 mm SDD / 750 mm SID: 270 mm at the isocentre, the whole box and its rim."""
    return CArm((32, 32), (11.3, 11.3), 1000.0, 750.0, world_from_carm=carm_orientation(primary, 0.0))


@pytest.fixture(scope="module")
def case(glctx):
    ct, whole = truncated_ct()
    views = [view(0.0), view(90.0)]
    truth = Pose.centred(ct)
    xrays = [simulate_xray(drr(whole, v, truth, STEP_MM).line_integral, log=True) for v in views]
    renderer = DrrRenderer(ct, glctx, step_mm=STEP_MM)
    yield ct, views, truth, xrays, renderer
    renderer.release()


def per_component(a, b):
    return np.abs(np.asarray(a) - b) / np.abs(b)


def test_the_cut_phantom_ends_in_tissue_on_every_face():
    ct, _ = truncated_ct()
    faces = [np.moveaxis(ct.mu, axis, 0)[end] for axis in range(3) for end in (0, -1)]
    assert all(face.max() > 0.015 for face in faces)  # soft tissue or more (μ_water = 0.0206 mm⁻¹)
    bordered = ct.with_air_border()
    assert bordered.shape == tuple(n + 2 * AIR_BORDER_VOXELS for n in ct.shape)
    # the same object frame: voxel i of the cut is voxel i + 2 of the bordered volume
    np.testing.assert_allclose(bordered.object_from_voxel[:3, :3], ct.object_from_voxel[:3, :3])
    np.testing.assert_allclose(bordered.object_from_voxel @ [2.0, 2.0, 2.0, 1.0], ct.object_from_voxel @ [0, 0, 0, 1.0])
    assert bordered.with_air_border() is bordered


def test_volumes_that_end_in_air_are_sampled_as_they_are():
    mu = np.zeros((8, 9, 10))
    mu[3:5, 3:6, 2:8] = 0.02  # at least two layers of air on every face
    vol = AttenuationVolume(mu, np.diag([2.0, 2.0, 3.0, 1.0]))
    assert vol.with_air_border() is vol
    mu[3:5, 3:6, 1] = 0.02  # one layer of air on the low z face: one more is added there, nowhere else
    one_short = AttenuationVolume(mu, np.diag([2.0, 2.0, 3.0, 1.0]))
    assert one_short.with_air_border().shape == (8, 9, 11)
    assert one_short.with_air_border().object_from_voxel[2, 3] == pytest.approx(-3.0)


def test_gradient_of_a_truncated_ct_matches_central_differences(case):
    """The adjoint ("trilinear", the exact derivative of the interpolant) against central differences of E itself
    (the float64 reference E, the same discretization): within 1 % per component at the best step, 1e-3 mm."""
    ct, views, truth, xrays, renderer = case
    pose = truth.with_x(truth.x + OFFSET)
    g_ad = renderer.similarity(views, xrays, pose, gradient="trilinear").gradient
    g_cd = {h: cost_gradient(pose.x, ct, views, xrays, truth, STEP_MM, "log", steps=(h,) * 3 + (h / 50.0,) * 3)
            for h in STEPS_MM}
    for h, tolerance in STEPS_MM.items():
        assert np.all(per_component(g_ad, g_cd[h]) < tolerance), (h, g_ad, g_cd[h], per_component(g_ad, g_cd[h]))
    # the float64 chain rule with the rim term, what the adjoint is checked against per pixel below
    g_chain = contributions.gradient(ct, views, xrays, pose, STEP_MM, "trilinear")
    assert np.all(per_component(g_chain, g_cd[BEST_STEP_MM]) < TOLERANCE), (g_chain, g_cd[BEST_STEP_MM])
    assert np.all(per_component(g_ad, g_chain) < 1e-3), (g_ad, g_chain)


def test_e_of_a_truncated_ct_is_continuous_in_the_pose(case):
    """The GPU E has no jumps: central differences of the float32 E stay near the adjoint from h = 1 mm down to
    3e-3 mm (h / 50 rad; below, float32 cancellation takes over). Measured worst component 9.7 %, 7.4 %, 3.7 %,
    0.44 % at h = 1, 0.1, 0.01, 0.003; without the fix 1950 %, 2970 %, 280 % at the first three."""
    ct, views, truth, xrays, renderer = case
    pose = truth.with_x(truth.x + OFFSET)
    g_ad = renderer.similarity(views, xrays, pose, gradient="trilinear").gradient
    for h, tolerance in ((1.0, 0.2), (1e-1, 0.15), (1e-2, 0.08), (3e-3, TOLERANCE)):
        g_cd = renderer.similarity(views, xrays, pose, gradient="numeric", steps=(h,) * 3 + (h / 50.0,) * 3).gradient
        assert np.all(per_component(g_cd, g_ad) < tolerance), (h, per_component(g_cd, g_ad))


def test_per_pixel_gradient_of_a_truncated_ct_has_the_rim_term(case):
    """GPU contributions (adjoint with partials per invocation) against float64 ones, view by view, with the rim
    term dD/dω_p · dω_p/dx, which only the pixels of Ω's rim have."""
    ct, views, truth, xrays, renderer = case
    pose = truth.with_x(truth.x + OFFSET)
    for v, xray in zip(views, xrays):
        gpu = renderer.gradient_contributions(v, xray, pose, gradient="trilinear")
        ref = contributions.gradient_contributions(ct, v, xray, pose, STEP_MM, "trilinear")
        scale = np.abs(ref).max()
        assert np.abs(gpu.per_pixel - ref).max() < 1e-4 * scale, np.abs(gpu.per_pixel - ref).max() / scale
        image = drr(ct, v, pose, STEP_MM)
        rim = (image.weight > 0.0) & (image.weight < 1.0)
        rim_term = (contributions.ncc_weight_seed(image.line_integral, xray, image.weight)
                    * contributions.weight_derivative(ct, v, pose))  # dD/dω_p · dω_p/dx
        assert rim.any() and np.all(rim_term[:, ~rim] == 0.0)
        assert np.abs(rim_term).max() > 1e-2 * scale  # not negligible
        assert cost(pose.x, ct, [v], [xray], truth, STEP_MM) == pytest.approx(gpu.value, rel=1e-5)


# ---- the real chest CT (slow: pytest -m slow) ---------------------------------------------------

#: Three poses off the truth (t mm, angles rad) of the chest CT checks.
CHEST_POSES = (np.array([5.0, -3.0, 8.0, 0.02, -0.03, 0.01]), np.array([-8.0, 4.0, -6.0, -0.04, 0.02, 0.03]),
               np.array([2.0, 6.0, 12.0, 0.01, 0.05, -0.02]))


@pytest.fixture(scope="module")
def chest(glctx):
    """The chest CT of glvol.datasets reduced by (4, 4, 2) to 128 × 128 × 66 (2.8 × 2.8 × 5 mm; tissue on its
    first and last slices), AP and lateral 128² views, and noisy log X-rays (I0 = 10⁴) made by another renderer:
    the float64 reference of the full-resolution CT (0.7 × 0.7 × 2.5 mm, d = 0.7 mm), cut to the 132 slices the
    reduction keeps (the 133rd, which the reduced CT lacks, moves the optimum 0.7 mm in t_z)."""
    from glvol import datasets

    if not datasets.is_available("chest_ct"):
        pytest.skip(f"chest_ct is not installed ({datasets.install_command('chest_ct')})")
    full = AttenuationVolume.from_hu(datasets.volume("chest_ct"))
    full = AttenuationVolume(full.mu[:, :, :132], full.object_from_voxel)
    ct = full.downsampled((4, 4, 2))
    extent = float(np.max(np.asarray(ct.shape) * np.asarray(ct.spacing)))
    spacing = 1.2 * extent * 1000.0 / 750.0 / 128
    views = [CArm((128, 128), (spacing, spacing), 1000.0, 750.0, world_from_carm=carm_orientation(p, 0.0))
             for p in (0.0, 90.0)]
    truth = Pose.centred(ct)
    xrays = [simulate_xray(drr(full, v, truth, 0.7).line_integral, i0=1e4, log=True, noise=True, seed=7 + i)
             for i, v in enumerate(views)]
    renderer = DrrRenderer(ct, glctx)
    yield ct, views, truth, xrays, renderer
    renderer.release()


@pytest.mark.slow
def test_gradient_of_the_chest_ct_matches_central_differences_at_three_poses(chest):
    """The issue's case. Measured (llvmpipe) per component, adjoint vs float64 central differences of E: ≤ 9.8e-4
    at h = 1e-3 mm (2e-5 rad), the best step; ≤ 3.7e-3 at 1e-2; vs the GPU's float32 E at 1e-2: ≤ 0.7 %. Before
    the air border and the rim weight: t_z 150-770 %, θ 4-960 % off at every h from 1 to 1e-3 mm."""
    ct, views, truth, xrays, renderer = chest
    for offset in CHEST_POSES:
        pose = truth.with_x(truth.x + offset)
        g_ad = renderer.similarity(views, xrays, pose, gradient="trilinear").gradient
        h = 1e-3
        g_cd = cost_gradient(pose.x, ct, views, xrays, truth, None, "log", steps=(h,) * 3 + (h / 50.0,) * 3)
        assert np.all(per_component(g_ad, g_cd) < TOLERANCE), (offset, per_component(g_ad, g_cd))
        g_gpu = renderer.similarity(views, xrays, pose, gradient="numeric", steps=(1e-2,) * 3 + (2e-4,) * 3).gradient
        assert np.all(per_component(g_ad, g_gpu) < TOLERANCE), (offset, per_component(g_ad, g_gpu))


@pytest.mark.slow
@pytest.mark.parametrize("start_mm", [10.0, 18.0, 25.0])
def test_one_level_registration_of_the_chest_ct_converges(chest, glctx, start_mm):
    """No pyramid (levels = 1), AD trilinear, two random 6D starts of the given mTRE. Measured: all six end at
    0.065-0.068 mm in 13-30 evaluations; before the fix the second start of each stopped after 12 evaluations
    where it started (9.89, 17.98, 24.82 mm; nlopt FAILURE: the line search found no decrease along a gradient
    that was not E's)."""
    from glvol.drr import sample_starts
    from glvol.drr.mtre import roi_centre, roi_points
    from glvol.registration import Registration, RegistrationOptions

    ct, views, truth, xrays, _ = chest
    starts = sample_starts(truth, [start_mm, start_mm + 1e-6], 2, 19 + int(start_mm),
                           points=roi_points(roi_centre(ct))).x
    with Registration(ct, xrays, views, RegistrationOptions(levels=1), glctx) as problem:
        for start in starts:
            result = problem.run(truth.with_x(start), truth)
            assert result.initial_mtre_mm == pytest.approx(start_mm, abs=1e-3)
            assert result.final_mtre_mm < 0.5, (result.final_mtre_mm, result.evaluations, result.levels[-1].stop)
