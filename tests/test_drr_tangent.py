"""dE/dx by the tangent pass (DrrRenderer gradient "tangent-trilinear" / "-gather" / "-precomputed", docs/drr.md).

The generated tangent kernel of glsl/drr/drr.comp writes the DRR, Ω's weights and their six pose
tangents in one pass; glsl/drr/ncc_tangent.comp sums them with the NCC's closed-form seeds. Checked
against the adjoint of the same volume gradient, the float64 chain rule of the same discretization
(glvol.drr.contributions) and, on the truncated CT of tests/test_drr_truncated_ct.py (tissue on every
face: the rim term dD/dω_p · dω_p/dx carries the largest contributions), central differences of E.
Measured on llvmpipe (pelvis 40³, two 32² views, pose OFFSET): tangent vs adjoint 1.5e-6 (trilinear),
1.7e-6 (precomputed); vs the float64 chain rule 4.0e-5 (trilinear; the adjoint 3.9e-5), 1.8e-6
(precomputed).
"""
import numpy as np
import pytest

import glvol.ad as ad
from glvol.drr import contributions, cost_gradient
from glvol.drr.gpu import GRADIENT_MODES, SAME_GRADIENT_AS
from glvol.errors import SimilarityError
from glvol.gl.shader import GLSL_ROOT
from test_drr_gpu import FLOAT64_STEPS, OFFSET, STEP_MM, problem, rel_max  # noqa: F401 (fixture)
from test_drr_truncated_ct import BEST_STEP_MM, case, per_component  # noqa: F401 (fixture)
from test_drr_truncated_ct import OFFSET as TRUNCATED_OFFSET
from test_drr_truncated_ct import STEP_MM as TRUNCATED_STEP_MM

TANGENT_OF = SAME_GRADIENT_AS


def test_the_tangent_modes_are_gradient_modes():
    assert set(TANGENT_OF) == {"tangent-trilinear", "tangent-gather", "tangent-precomputed"}
    assert set(TANGENT_OF) <= set(GRADIENT_MODES)


@pytest.mark.parametrize("mode", sorted(TANGENT_OF))
def test_tangent_gradient_matches_the_adjoint_of_its_volume_gradient(problem, mode):
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    tangent = renderer.similarity(views, targets, pose, gradient=mode)
    adjoint = renderer.similarity(views, targets, pose, gradient=TANGENT_OF[mode])
    assert tangent.method == mode
    assert rel_max(tangent.gradient, adjoint.gradient) < 1e-4  # measured 1.5e-6, 1.7e-6
    assert tangent.value == pytest.approx(adjoint.value, rel=1e-6)


@pytest.mark.parametrize("mode", sorted(TANGENT_OF))
def test_tangent_gradient_matches_the_float64_chain_rule(problem, mode):
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    g = renderer.similarity(views, targets, pose, gradient=mode).gradient
    g_ref = contributions.gradient(vol, views, targets, pose, STEP_MM, TANGENT_OF[mode])
    # as the adjoint: trilinear ∇μ jumps across cell faces, float32 positions put a few samples across them
    assert rel_max(g, g_ref) < (1e-4 if TANGENT_OF[mode] == "trilinear" else 2e-5), (g, g_ref)


@pytest.mark.parametrize("mode", ["tangent-trilinear", "tangent-gather"])
def test_exact_tangent_gradients_match_float64_central_differences_of_e(problem, mode):
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    g = renderer.similarity(views, targets, pose, gradient=mode).gradient
    g_ref = cost_gradient(pose.x, vol, views, targets, truth, STEP_MM, "log", steps=FLOAT64_STEPS)
    assert rel_max(g, g_ref) < 2e-4, (g, g_ref)
    assert g @ OFFSET > 0  # a descent step points back to the truth


def test_the_tangent_pass_writes_the_forward_drr(problem):
    """The DRR and Ω the NCC of the tangent mode reads are those of drr.comp (value from the same texels)."""
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    for mode in ("trilinear", "gather", "precomputed"):
        forward = renderer.render(views[0], pose)
        renderer._tangent_forward(views[0], pose, STEP_MM, mode)
        image, weight = renderer._read("image", views[0]), renderer._read("mask", views[0])
        np.testing.assert_allclose(image, forward.line_integral, rtol=0, atol=1e-6 * forward.line_integral.max())
        np.testing.assert_array_equal(weight, forward.weight)


def test_raw_targets_have_the_adjoints_gradient(problem):
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    raw = [np.exp(-t) for t in targets]
    g = renderer.similarity(views, raw, pose, target_kind="raw", gradient="tangent-gather").gradient
    g_adj = renderer.similarity(views, raw, pose, target_kind="raw", gradient="trilinear").gradient
    assert rel_max(g, g_adj) < 1e-4


@pytest.mark.parametrize("mode", ["tangent-trilinear", "tangent-gather"])
def test_truncated_ct_tangent_gradient_has_the_rim_term(case, mode):
    """Tissue on every face: the tangent gradient equals the adjoint (which has the rim term dD/dω_p · dω_p/dx) and
    central differences of the float64 E at the best step within 1 % per component."""
    ct, views, truth, xrays, renderer = case
    pose = truth.with_x(truth.x + TRUNCATED_OFFSET)
    g = renderer.similarity(views, xrays, pose, gradient=mode).gradient
    g_adj = renderer.similarity(views, xrays, pose, gradient="trilinear").gradient
    assert np.all(per_component(g, g_adj) < 1e-4), per_component(g, g_adj)
    h = BEST_STEP_MM
    g_cd = cost_gradient(pose.x, ct, views, xrays, truth, TRUNCATED_STEP_MM, "log", steps=(h,) * 3 + (h / 50.0,) * 3)
    assert np.all(per_component(g, g_cd) < 0.01), per_component(g, g_cd)


def test_the_generated_tangent_kernels_are_committed():
    for mode in ("trilinear", "gather", "precomputed"):
        text = (GLSL_ROOT / f"generated/drr/drr_tangent_{mode}.comp").read_text()
        assert text == ad.tangent_source(GLSL_ROOT / "drr/drr.comp", ad.TangentOptions(volume_gradient=mode))
        assert "ad_tangent_drr[(index) * 6 + 5]" in text and "ad_tangent_omega[(index) * 6 + 5]" in text


def test_gather_gives_the_trilinear_tangent_gradient_bit_for_bit(problem):
    """The same interpolant, differences and mixes from the same texels, fetched by textureGather instead."""
    vol, views, truth, targets, renderer = problem
    pose = truth.with_x(truth.x + OFFSET)
    g = [renderer.similarity(views, targets, pose, gradient=m).gradient for m in ("tangent-trilinear", "tangent-gather")]
    np.testing.assert_array_equal(g[0], g[1])


def test_the_gather_mode_keeps_mu_as_one_layer_per_slice(problem):
    vol, views, truth, targets, renderer = problem
    renderer.similarity(views, targets, truth, gradient="tangent-gather")
    nz, ny, nx = renderer._texels.shape
    assert renderer.layers_texture.size == (nx, ny, nz)
    layers = np.frombuffer(renderer.layers_texture.read(), dtype=np.float32).reshape(nz, ny, nx)
    np.testing.assert_array_equal(layers, renderer._texels)


def test_an_unknown_gradient_mode_is_refused(problem):
    vol, views, truth, targets, renderer = problem
    with pytest.raises(SimilarityError, match="gradient must be one of"):
        renderer.similarity(views, targets, truth, gradient="tangent-central")
