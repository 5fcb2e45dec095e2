"""The adjoint's per-pixel gradient in the issue's hard cases, against the float64 contributions.

Each case compares DrrRenderer.gradient_contributions ("central", the thesis' volume gradient)
with glvol.drr.contributions.gradient_contributions on the same discretization, pixel by pixel:
max |Δc_k| / max |c_k| per component. Measured on llvmpipe (pelvis 24³ at 8 mm, 20 × 13 view; the
pelvis ends in tissue on its z faces, so the contributions include Ω's rim term, docs/drr.md):
volume half off the detector 4.3e-5, angles of 100 rad 8e-5 (the rim term, whose dω/dx is steep, of
float32 sines of 100 rad), d = 0.8 mm 2.2e-5, d = 500 mm (0 or 1 sample per ray) 1.2e-5, θ = 90°
6.2e-6 (before the rim term: 8e-6, 2.1e-5, 2.1e-5, 1.3e-5, 9e-6). The 20 × 13 detector is no
multiple of the 8 × 8 tiles: the per-invocation rows map to pixels by column and row.

A flat DRR (here: a volume of air, I ≡ 0 over Ω) has no NCC (0/0): similarity and
gradient_contributions raise SimilarityError before the adjoint runs, never NaN. The
registration (glvol.registration) maps that error to the worst value E = 2 per view with a zero
gradient, so its line search backs off (docs/drr.md, "Hard cases").
"""
import numpy as np
import pytest

from glvol.drr import AttenuationVolume, CArm, Pose, carm_orientation, drr, simulate_xray
from glvol.drr import contributions as C
from glvol.drr.gpu import DrrRenderer
from glvol.errors import SimilarityError
from glvol.phantoms import pelvis_ct

STEP_MM = 4.0
OFFSET = np.array([4.0, -3.0, 2.0, 0.03, -0.02, 0.04])
#: float32 GPU against float64, per component and pixel, relative to the component's largest |c_k|.
PER_PIXEL_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def small(glctx):
    volume = AttenuationVolume.from_hu(pelvis_ct((24, 24, 24), 8.0))
    view = CArm((20, 13), (14.0, 18.0), 1000.0, 750.0, world_from_carm=carm_orientation(20.0, 10.0))  # W x H: not tiles
    truth = Pose.centred(volume)
    target = simulate_xray(drr(volume, view, truth, STEP_MM).line_integral, log=True)
    renderer = DrrRenderer(volume, glctx, step_mm=STEP_MM)
    yield volume, view, target, truth, renderer
    renderer.release()


CASES = {
    "volume half off the detector": (OFFSET + [110.0, 0.0, 0.0, 0.0, 0.0, 0.0], STEP_MM),
    "angles of 100 rad": (OFFSET + [0.0, 0.0, 0.0, 100.0, -100.0, 100.0], STEP_MM),
    "very small step d = 0.8 mm": (OFFSET, 0.8),
    "very large step d = 500 mm": (OFFSET, 500.0),
    "gimbal lock theta = 90 deg": (OFFSET + [0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0], STEP_MM),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_per_pixel_gradient_matches_float64_in_hard_cases(small, case):
    volume, view, target, truth, renderer = small
    offset, step = CASES[case]
    pose = truth.with_x(truth.x + offset)
    gpu = renderer.gradient_contributions(view, target, pose, step_mm=step, gradient="central")
    ref = C.gradient_contributions(volume, view, target, pose, step, "central")
    assert np.all(np.isfinite(gpu.per_pixel))
    image = drr(volume, view, pose, step)
    np.testing.assert_array_equal(gpu.mask, image.mask)
    assert np.all(gpu.per_pixel[:, ~gpu.mask] == 0.0)
    errors = [float(np.abs(gpu.per_pixel[k] - ref[k]).max() / np.abs(ref[k]).max()) for k in range(6)]
    print(case, f"max per-pixel error {max(errors):.2g}, Ω {gpu.mask.mean():.0%}")
    assert max(errors) < PER_PIXEL_TOLERANCE, errors
    if case.startswith("volume half"):
        assert 0.2 < gpu.mask.mean() < 0.8
    if step > 400:
        assert image.samples.max() == 1


def test_flat_drr_is_an_error_before_the_adjoint_runs(glctx, small):
    _, view, target, truth, _ = small
    air = AttenuationVolume(np.zeros((8, 8, 8)), np.diag([8.0, 8.0, 8.0, 1.0]))
    renderer = DrrRenderer(air, glctx)
    try:
        image = renderer.render(view, Pose.centred(air))
        assert image.mask.any() and np.all(image.line_integral == 0.0)
        for gradient in ("central", "precomputed", "trilinear", "numeric", None):
            with pytest.raises(SimilarityError, match="image I is flat"):
                renderer.similarity([view], [target], Pose.centred(air), gradient=gradient)
        with pytest.raises(SimilarityError, match="image I is flat"):
            renderer.gradient_contributions(view, target, Pose.centred(air))
        with pytest.raises(SimilarityError, match="no per-pixel form"):
            renderer.gradient_contributions(view, target, Pose.centred(air), gradient="numeric")
    finally:
        renderer.release()
    with pytest.raises(SimilarityError, match="image I is flat"):
        C.gradient_contributions(air, view, target, Pose.centred(air), 8.0)
