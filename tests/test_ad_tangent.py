"""glvol.ad tangent (forward) mode: the primal and its directional derivatives in one pass.

Each kernel of tests/kernels/ is run in tangent mode and checked three ways: its outputs equal the
primal's, its tangents transposed equal the adjoint (Σ_i w_i d out_i / d x_j = the adjoint seeded
with w), and its tangents equal central differences of the GPU primal per output element.
Measured on llvmpipe: outputs vs the primal ≤ 8.8e-8 (0 but for the rotation and the 8-texel
trilinear value); tangents transposed vs the adjoint ≤ 1.5e-7; vs GPU central differences as the
adjoint's own (tests/test_ad.py); "gather" gives the same numbers as "trilinear".
"""
import numpy as np
import pytest
import sympy as sp

import glvol.ad as ad
from glvol.errors import ADError
from test_ad import KERNELS, RNG_SEED, _texture, kernel_text, smooth_volume  # noqa: F401 (fixture)


def _case(glctx, name, volume=None):
    """(text, groups, count, params, fixed uniforms, input buffers, output binding, textures, options) of a kernel."""
    rng = np.random.default_rng(RNG_SEED)
    if name == "poly":
        n = 100
        return (kernel_text("poly.comp"), (2,), n, {"a": 0.7, "b": -0.4}, {"count": n},
                {0: rng.uniform(-1, 1, n).astype(np.float32)}, 1, {}, "trilinear")
    if name == "trig_loop":
        n = 40
        return (kernel_text("trig_loop.comp", ["SQUARED"]), (2,), n,
                {"omega": 2.1, "phase": 0.3, "decay": 0.4, "gain": 0.8}, {"count": n, "steps": 16, "dt": 0.1},
                {0: rng.uniform(0, 1, n).astype(np.float32)}, 1, {}, "trilinear")
    if name == "rotation":
        n = 50
        return (kernel_text("rotation.comp"), (4,), n, {"angles": (0.3, -0.2, 0.5), "translation": (0.5, 0.2, 1.5)},
                {"axis": (0.3, -0.5, 0.8), "count": n}, {0: rng.uniform(-1, 1, 3 * n).astype(np.float32)}, 1, {},
                "trilinear")
    if name == "tape":
        n = 20
        return (kernel_text("tape.comp"), (2,), n, {"c": 0.4, "x0": 0.2}, {"count": n},
                {0: rng.uniform(-1, 1, n).astype(np.float32)}, 1, {}, "trilinear")
    mode = name.split("-")[1]
    textures = {"volume": _texture(glctx, volume)}
    if mode == "precomputed":
        textures["ad_gradient_volume"] = _texture(glctx, ad.value_gradient(volume))
    if mode == "gather":
        textures["ad_layers_volume"] = _layers(glctx, volume)
    width = height = 8
    return (kernel_text("texture_ray.comp"), (1, 1), width * height,
            {"origin": (0.2, 0.23, 0.1), "direction": (0.1, 0.05, 1.3)},
            {"steps": 12, "dt": 0.05, "width": width, "height": height}, {}, 0, textures, mode)


def _layers(glctx, data):
    """data[z, y, x] as a 2D-array texture, layer k = slice z = k, NEAREST, CLAMP_TO_EDGE (the "gather" mode's)."""
    import moderngl

    d, h, w = data.shape
    tex = glctx.ctx.texture_array((w, h, d), 1, np.ascontiguousarray(data, dtype=np.float32).tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


KERNEL_CASES = ["poly", "trig_loop", "rotation", "tape", "texture-trilinear", "texture-gather", "texture-precomputed",
                "texture-central"]
#: The adjoint whose gradient a tangent volume gradient forms ("gather" fetches the texels of "trilinear").
ADJOINT_MODE = {"gather": "trilinear"}


def _run(glctx, case):
    text, groups, n, params, fixed, bufs, out_binding, textures, mode = case
    tk = ad.tangent(text, ad.TangentOptions(volume_gradient=mode))
    (name, (values, tangents)), = ad.run_tangent(glctx, tk, groups, n, {**params, **fixed}, bufs, textures).items()
    return tk, values, tangents


def _primal(glctx, case, params):
    text, groups, n, _, fixed, bufs, out_binding, textures, _ = case
    out = ad.dispatch(glctx, text, groups, {**params, **fixed}, {**bufs, out_binding: 4 * n}, textures,
                      read=(out_binding,))
    return out[out_binding][:n].astype(np.float64)


def _directions(params):
    """(name, component) per tangent direction, in slot order."""
    return [(k, i) for k, v in params.items() for i in range(np.size(v))]


def _moved(params, name, i, h):
    v = np.atleast_1d(np.asarray(params[name], dtype=np.float64)).copy()
    v[i] += h
    return {**params, name: float(v[0]) if np.isscalar(params[name]) else tuple(float(x) for x in v)}


@pytest.mark.parametrize("name", KERNEL_CASES)
def test_tangent_outputs_equal_the_primal(glctx, smooth_volume, name):
    case = _case(glctx, name, smooth_volume)
    _, values, _ = _run(glctx, case)
    primal = _primal(glctx, case, case[3])
    # the trilinear value comes from 8 texel fetches instead of the sampler: equal up to rounding
    np.testing.assert_allclose(values, primal, rtol=2e-6, atol=2e-6 * np.max(np.abs(primal)))


@pytest.mark.parametrize("name", KERNEL_CASES)
def test_tangents_transposed_equal_the_adjoint(glctx, smooth_volume, name):
    case = _case(glctx, name, smooth_volume)
    text, groups, n, params, fixed, bufs, out_binding, textures, mode = case
    tk, _, tangents = _run(glctx, case)
    w = np.random.default_rng(RNG_SEED + 7).uniform(-1, 1, n).astype(np.float32)
    adj = ad.adjoint(text, ad.ADOptions(volume_gradient=ADJOINT_MODE.get(mode, mode)))
    output = list(tk.tangent_bindings)[0]
    grad = ad.run_adjoint(glctx, adj, groups, {output: w}, {**params, **fixed}, {**bufs, out_binding: 4 * n},
                          textures)
    reverse = np.concatenate([np.atleast_1d(grad[p]) for p in params])
    forward = w.astype(np.float64) @ tangents
    assert tk.direction_count == reverse.size
    assert np.max(np.abs(forward - reverse)) <= 2e-6 * np.max(np.abs(reverse))


@pytest.mark.parametrize("name, h, tol", [("rotation", 3e-3, 5e-4), ("trig_loop", 1e-3, 1e-3),
                                          ("texture-trilinear", 1e-3, 2e-3), ("texture-gather", 1e-3, 2e-3)])
def test_tangents_match_central_differences_of_the_gpu_primal(glctx, smooth_volume, name, h, tol):
    case = _case(glctx, name, smooth_volume)
    params = case[3]
    _, _, tangents = _run(glctx, case)
    for j, (p, i) in enumerate(_directions(params)):
        fd = (_primal(glctx, case, _moved(params, p, i, h)) - _primal(glctx, case, _moved(params, p, i, -h))) / (2 * h)
        scale = max(np.max(np.abs(tangents)), 1e-12)
        assert np.max(np.abs(tangents[:, j] - fd)) <= tol * scale, (p, i)


def test_polynomial_tangents_equal_sympy_per_element(glctx):
    case = _case(glctx, "poly", None)
    _, _, tangents = _run(glctx, case)
    xs = case[5][0].astype(np.float64)
    a, b, x = sp.symbols("a b x", real=True)
    y = (a * x * x + b * x) ** 2 - 3 * a * b + b ** 3
    for j, s in enumerate((a, b)):
        ref = sp.lambdify((a, b, x), sp.diff(y, s), "numpy")(0.7, -0.4, xs)
        assert np.max(np.abs(tangents[:, j] - ref)) <= 1e-6 * np.max(np.abs(ref))


def test_constant_tangents_are_folded_not_declared():
    """start = origin + (uv, 0) has the unit tangents e_x, e_y, e_z along origin: no variable for them."""
    source = ad.tangent_source(KERNELS / "texture_ray.comp")
    assert "ad_d0_start" not in source and "ad_d0_p " not in source
    assert "vec3 ad_d3_p = " in source  # along direction.x the sample point moves with the step


def test_a_helper_that_reads_a_differentiated_uniform_is_rejected_with_its_line():
    text = """#version 430
layout(local_size_x = 8) in;
// ad: differentiate a
// ad: output values
uniform float a;
layout(std430, binding = 0) writeonly buffer Values { float values[]; };
float scaled(float x)
{
    return a * x;
}
void main()
{
    values[gl_GlobalInvocationID.x] = scaled(2.0);
}
"""
    with pytest.raises(ADError, match=r"<text>:7: .*scaled\(\) reads the differentiated uniform"):
        ad.tangent_source(text)


def test_unknown_volume_gradient_is_refused():
    with pytest.raises(ADError, match="tangent volume_gradient must be one of"):
        ad.TangentOptions(volume_gradient="sobel")


def test_tangent_source_is_cached_and_deterministic():
    first = ad.tangent(KERNELS / "rotation.comp")
    assert ad.tangent(KERNELS / "rotation.comp") is first
    header = first.source.splitlines()[:6]
    assert header[1] == "// generated by glvol.ad from rotation.comp, do not edit"
    assert header[3] == "// options: mode=tangent, volume_gradient=trilinear, differentiate=None"
    assert header[4] == "// directions: angles (vec3, 0..2), translation (vec3, 3..5)"
