"""Golden images of the per-pixel gradient contributions of thesis Fig. 5.2 (thesis 5.4).

The object is μ = μ_max (1 − max(|x|, |y|, |z|)) seen along +z; it is moved off the truth by
Δt_x = −5 mm (Fig. 5.2(a)) or Δφ = +0.1 rad (Fig. 5.2(c)), and the generated adjoint of
glsl/drr/drr.comp ("central" volume gradient, the thesis') writes each pixel's contribution
c_k(p) = dD/dI_p · dI_p/dx_k before the reduction. As in tests/test_golden.py every image is
first checked against an independent computation of the same thing — the float64 numpy
contributions of the same discretization (glvol.drr.contributions) — then against its stored
golden (``pytest --update-golden`` writes it, only after that check passed).

Signs: glvol returns ∇E. Fig. 5.2 and the issue describe the compensating direction −∇E
("translation in −x gives only positive contributions", "rotation gives a net negative ∂E/∂φ"),
so here the translated object has c_tx ≤ 0 at every pixel and the rotated one Σ c_φ > 0.

Ω's rim (the pixels whose ray grazes the box, 0 < ω < 1; docs/drr.md, "Volumes that end in tissue")
adds dD/dω · dω/dx, a frame around the object the thesis' figure does not have.

Measured (llvmpipe, 32³ object, 48² detector, d = 1.5 mm): GPU vs float64 per pixel, max
|Δc_k| / max |c_k| ≤ 3.3e-5 (largest for the near-zero θ, ψ images), 1.3e-5 over all components;
translation: off the rim, Σ of the positive c_tx 2.9e-5 of Σ |c_tx|, the rim 11 % of Σ |c_tx|;
rotation: positive c_φ sum to 12 × the negative ones; per mm and per 20 mrad (1 mm at 50 mm), the
components that vanish by symmetry < 1e-6 of the main one, those the perspective couples to it
(θ and t_z moved, t_z rotated) 11 %, 0.2 % and 1.1 %.
"""
import numpy as np
import pytest

from glvol.drr import contributions as C
from glvol.drr.gpu import DrrRenderer

from imagecompare import Tolerance, check_golden, compare

#: GPU vs float64 contributions in display units (0.5 c / max |c| per half image): float32 noise is ~2e-5.
REFERENCE_TOLERANCE = Tolerance(max_abs=2e-3, rms=2e-4, bad_fraction=0.0, bad_threshold=2e-3)
#: Golden comparison (display units): loose enough for another driver's filtering and rounding, tight
#: enough to catch a changed sign, scale or pixel layout.
GOLDEN_TOLERANCE = Tolerance(max_abs=0.02, rms=0.004, bad_fraction=0.01, bad_threshold=0.02)
#: Per-mm and per-20-mrad scaling of the six components (1 mm of motion at 50 mm from the axis).
PER_MM = np.array([1.0, 1.0, 1.0, 0.02, 0.02, 0.02])


@pytest.fixture(scope="module")
def fig_5_2(glctx):
    volume, view, target, truth = C.fig_5_2_problem()
    renderer = DrrRenderer(volume, glctx, step_mm=C.FIG_5_2_STEP_MM)
    yield volume, view, target, truth, renderer
    renderer.release()


def contributions(fig_5_2, case):
    """(GPU result, float64 (6, rows, columns) contributions) at the case's pose."""
    volume, view, target, truth, renderer = fig_5_2
    pose = truth.with_x(C.FIG_5_2_OFFSETS[case])
    gpu = renderer.gradient_contributions(view, target, pose, gradient="central")
    ref = C.gradient_contributions(volume, view, target, pose, C.FIG_5_2_STEP_MM, "central")
    return gpu, ref


@pytest.mark.parametrize("case", ["translation", "rotation"])
def test_golden_fig_5_2_contributions(fig_5_2, case, update_golden, glctx):
    gpu, ref = contributions(fig_5_2, case)
    assert gpu.per_pixel.shape == (6, 48, 48) and gpu.method == "central"
    per_component = [np.abs(gpu.per_pixel[k] - ref[k]).max() / np.abs(ref[k]).max() for k in range(6)]
    assert max(per_component) < 5e-4, per_component  # measured ≤ 9e-5
    np.testing.assert_allclose(gpu.gradient, ref.sum(axis=(1, 2)), rtol=0, atol=1e-4 * np.abs(ref).sum(axis=(1, 2)).max())
    assert np.all(gpu.per_pixel[:, ~gpu.mask] == 0.0)  # nothing outside Ω
    image = C.contribution_image(gpu.per_pixel, gpu.mask)
    compare(image, C.contribution_image(ref, gpu.mask), REFERENCE_TOLERANCE, f"drr_fig_5_2_{case}-vs-reference")
    check_golden(image, f"drr_fig_5_2_{case}", GOLDEN_TOLERANCE, update_golden,
                 checked_against="glvol.drr.contributions.gradient_contributions (float64)",
                 driver=glctx.info["renderer"])


def test_fig_5_2_signs_and_symmetry(fig_5_2):
    """The statements of Fig. 5.2 on the per-pixel images (see the module docstring for the sign)."""
    gpu, _ = contributions(fig_5_2, "translation")
    c_tx = gpu.per_pixel[0]
    rim = gpu.mask & (gpu.weight < 1.0)  # Ω's rim: the rays that graze the box add dD/dω dω/dx (docs/drr.md)
    inner = c_tx[~rim]
    assert inner[inner > 0].sum() < 1e-3 * np.abs(inner).sum()  # −∂E/∂t_x: only positive entries (1.2e-5 measured)
    assert np.abs(c_tx[rim]).sum() < 0.15 * np.abs(c_tx).sum()  # the rim: measured 11 % of Σ |c_tx|
    gpu_r, _ = contributions(fig_5_2, "rotation")
    c_phi = gpu_r.per_pixel[3]
    assert c_phi[c_phi > 0].sum() > 10.0 * -c_phi[c_phi < 0].sum()  # −∂E/∂φ: a prevalence of negative values
    for result, k in ((gpu, 0), (gpu_r, 3)):
        scaled = result.gradient * PER_MM
        symmetric = {0: [1, 3, 5], 3: [0, 1, 4, 5]}[k]
        coupled = [j for j in range(6) if j != k and j not in symmetric]  # t_z, θ: the perspective couples them
        assert np.all(np.abs(scaled[coupled]) < 0.15 * abs(scaled[k])), scaled  # measured θ 11 % (moved)
        # components that vanish by the object's mirror symmetry have symmetric histograms
        for j in symmetric:
            c = result.per_pixel[j]
            assert abs(c.sum()) < 1e-3 * np.abs(c).sum(), (k, j)
