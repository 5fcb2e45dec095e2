"""The intrinsic functions of the glvol.ad subset: what each one means to the transformation.

Componentwise intrinsics become sympy functions of scalar components. The piecewise-constant
ones (floor, ceil, round, trunc, step) are undefined sympy functions, so their derivatives stay
symbolic until the emitter sets them to zero. The reducing intrinsics (dot, length, distance,
cross, normalize, transpose, two-argument atan) are written out in
:meth:`glvol.ad.expressions.Expressions.sym`.
"""
from __future__ import annotations

import sympy as sp

FLOOR = sp.Function("floor")
CEIL = sp.Function("ceil")
STEP = sp.Function("step")
ROUND = sp.Function("round")
TRUNC = sp.Function("trunc")

#: Differentiable intrinsics applied componentwise: name -> sympy function of scalar components.
COMPONENTWISE = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos, "exp": sp.exp, "log": sp.log,
    "sqrt": sp.sqrt, "abs": sp.Abs, "exp2": lambda x: sp.Integer(2) ** x, "log2": lambda x: sp.log(x) / sp.log(2),
    "inversesqrt": lambda x: 1 / sp.sqrt(x), "floor": FLOOR, "ceil": CEIL, "round": ROUND, "trunc": TRUNC,
    "fract": lambda x: x - FLOOR(x), "sign": sp.sign, "radians": lambda x: x * sp.pi / 180,
    "degrees": lambda x: x * 180 / sp.pi, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "pow": lambda x, y: x ** y, "min": lambda x, y: sp.Min(x, y), "max": lambda x, y: sp.Max(x, y),
    "mod": lambda x, y: x - y * FLOOR(x / y), "step": STEP,
    "clamp": lambda x, lo, hi: sp.Min(sp.Max(x, lo), hi), "mix": lambda a, b, t: a + (b - a) * t,
}
#: Intrinsics whose values are constants of the adjoint (hoisted as passive values).
NON_DIFFERENTIABLE_CALLS = {"texelFetch", "textureSize", "imageLoad", "floatBitsToInt", "intBitsToFloat",
                            "floatBitsToUint", "uintBitsToFloat", "isnan", "isinf"}
#: Intrinsics with a hand-written adjoint (glvol.ad.adjoint.INTRINSIC_ADJOINTS).
TEXTURE_CALLS = {"texture"}
#: Intrinsics outside the subset -> the reason given to the user.
REJECTED_CALLS = {"imageStore": "writes to images are outside the subset (the adjoint cannot read them back)",
                  "atomicAdd": "atomics are outside the subset", "barrier": "barriers are outside the subset",
                  "textureLod": "textureLod is outside the subset; use texture()",
                  "textureGrad": "textureGrad is outside the subset", "dFdx": "dFdx is not a compute-shader function",
                  "dFdy": "dFdy is not a compute-shader function"}
