"""The GLSL types of the glvol.ad subset: shapes, components, swizzles and the compute built-ins.

A value of a float type is scalarized into :func:`ncomp` components (vectors x, y, z, w;
matrices column-major), each one sympy symbol named by :func:`comp_suffix`.
"""
from __future__ import annotations

#: Float types (the differentiable ones) -> number of scalar components.
FLOAT_SHAPES = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4, "mat2": 4, "mat3": 9, "mat4": 16}
#: Square matrix types -> n (the matrix is n x n).
MAT_N = {"mat2": 2, "mat3": 3, "mat4": 4}
#: Scalar type -> {component count -> vector type}.
VEC_OF = {"float": {1: "float", 2: "vec2", 3: "vec3", 4: "vec4"}, "int": {1: "int", 2: "ivec2", 3: "ivec3", 4: "ivec4"},
          "uint": {1: "uint", 2: "uvec2", 3: "uvec3", 4: "uvec4"}, "bool": {1: "bool", 2: "bvec2", 3: "bvec3", 4: "bvec4"}}
#: Scalar, vector and matrix type -> (scalar type, component count).
BASE = {type_: (scalar, n) for scalar, by_count in VEC_OF.items() for n, type_ in by_count.items()}
BASE.update({type_: ("float", n * n) for type_, n in MAT_N.items()})
#: Swizzle letter -> component index (xyzw, rgba and stpq sets).
SWIZZLE = {c: i for s in ("xyzw", "rgba", "stpq") for i, c in enumerate(s)}
#: Compute-shader built-in variables -> type.
BUILTINS = {"gl_GlobalInvocationID": "uvec3", "gl_LocalInvocationID": "uvec3", "gl_WorkGroupID": "uvec3",
            "gl_NumWorkGroups": "uvec3", "gl_LocalInvocationIndex": "uint", "gl_WorkGroupSize": "uvec3"}


def is_float(t):
    """Whether type ``t`` is a float scalar, vector or matrix (a differentiable type)."""
    return t in FLOAT_SHAPES


def ncomp(t):
    """The number of scalar components of type ``t`` (1 for scalars and unknown types)."""
    return BASE[t][1] if t in BASE else 1


def comp_suffix(t, k):
    """The GLSL suffix that selects flat component ``k`` of a value of type ``t`` (``.y``, ``[1][0]``)."""
    if t in MAT_N:
        n = MAT_N[t]
        return f"[{k // n}][{k % n}]"
    if t == "float":
        return ""
    return "." + "xyzw"[k]


def zero_of(t):
    """The GLSL zero of float type ``t`` (``0.0``, ``vec3(0.0)``)."""
    return "0.0" if t == "float" else f"{t}(0.0)"
