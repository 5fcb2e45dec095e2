"""glvol.ad: reverse-mode source transformation of GLSL compute kernels (thesis 5.4).

Input: a ``#version 430`` compute kernel in the subset below, with two pragmas::

    // ad: differentiate pose, scale     (uniforms whose gradient is wanted)
    // ad: output drr                    (buffer arrays written per invocation)

Output: adjoint GLSL (:func:`adjoint_source`) that reads the primal's uniforms,
buffers and textures plus a seed array ``d_<output>[]`` (the adjoint of each output
element) and writes per-work-group partial sums of the gradient to ``ad_partials[]``
(no float atomics: portable to GL 4.3 core). :func:`glvol.ad.runtime.run_adjoint` runs
it and adds the rows. For a scalar objective E = sum_i w_i out[i], seed with w.
``ADOptions(partials="invocation")`` writes one row per invocation instead (each
invocation's own contribution, e.g. per-pixel gradient images; ``run_adjoint_rows``).

Subset
------
``#version 430``; ``layout(local_size_x/y/z = N) in;``; object-like ``#define``;
``#if/#ifdef/#ifndef/#elif/#else/#endif`` (:mod:`glvol.gl.preprocess`); uniforms float,
int, uint, bool, vec2/3/4, ivec/uvec, mat2/3/4, sampler3D; std430 buffer blocks without
instance name (float/int/uint members, arrays); global ``const``; helper functions with
``in`` scalar/vector/matrix parameters and a single final ``return``; local declarations;
``= += -= *= /=`` on variables, components (``p.x``, ``p.xy``, ``m[1][2]``) and output
elements; ``++``/``--`` statements; scalar/vector/matrix arithmetic; swizzles;
constructors; ``for (int i = a; i < b; ++i)`` (``<=``, ``i += c``) with bounds from
uniforms/constants; ``if``/``else`` (a condition on differentiable values is taken as
constant: the derivative is that of the branch taken); guards ``if (...) return;`` at
the top of main; intrinsics sin cos tan asin acos atan exp log exp2 log2 sqrt
inversesqrt pow abs sign min max clamp mix step floor ceil fract mod dot cross length
distance normalize transpose radians degrees, matrix products, ``texture(sampler3D,
vec3)`` (its adjoint: the volume gradient, :data:`INTRINSIC_ADJOINTS`), and texelFetch /
textureSize as non-differentiable values.

Rejected (``glvol.errors.ADError`` with file:line and the reason): while/do loops,
break/continue, ``?:``, recursion, out/inout parameters, early returns in helpers,
void helpers, writes to uniforms, to non-output buffers or to images, local arrays,
structs, extensions, loops with differentiable bounds, loops whose iterations read the
previous iteration's value of a variable (non-empty TBR set) unless the trip count is
constant and <= ``max_tape`` (then that variable is taped into a local array), names
starting with ``ad_`` or ``d_`` (reserved for the adjoint).

:func:`tangent` emits the forward mode of the same subset instead: one pass that writes the
outputs and their tangents along every differentiated component (docs/ad.md, "Tangent mode").

See docs/ad.md for the transformation, the fused form and an example.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import ADError
from .adjoint import INTRINSIC_ADJOINTS, ADOptions, AdjointKernel, Param, build
from .runtime import compile_compute, dispatch, run_adjoint, run_adjoint_rows, run_tangent, value_gradient, volume_gradient
from .syntax import Kernel, parse_text
from .tangent import VALUE_GRADIENTS, TangentKernel, TangentOptions, build_tangent

__all__ = ["ADError", "ADOptions", "AdjointKernel", "Kernel", "Param", "INTRINSIC_ADJOINTS", "parse", "adjoint",
           "adjoint_source", "emit", "compile_compute", "dispatch", "run_adjoint", "run_adjoint_rows", "volume_gradient",
           "TangentOptions", "TangentKernel", "VALUE_GRADIENTS", "tangent", "tangent_source", "run_tangent",
           "value_gradient"]

_CACHE: dict = {}


def _read(path_or_text):
    """(text, name, file table) of a kernel given as a path or as source text."""
    if isinstance(path_or_text, Path) or (isinstance(path_or_text, str) and "\n" not in path_or_text
                                          and path_or_text.endswith((".comp", ".glsl"))):
        path = Path(path_or_text)
        if not path.is_file():
            raise ADError(f"kernel file not found: {path}")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ADError(f"{path}: not a GLSL text file (not UTF-8 text)") from None
        if "#include" in text:
            from ..gl.shader import GLSL_ROOT, assemble

            try:
                rel = path.resolve().relative_to(GLSL_ROOT)
            except ValueError:
                raise ADError(f"{path}: #include needs a kernel under {GLSL_ROOT} (assembled by glvol.gl.shader)") \
                    from None
            src = assemble(str(rel))
            return src.text, f"glsl/{rel}", src.files, text
        return text, path.name, None, text
    if not isinstance(path_or_text, str):
        raise ADError(f"expected a path or GLSL text, got {type(path_or_text).__name__}")
    return path_or_text, "<text>", None, path_or_text


def parse(path_or_text) -> Kernel:
    """Parse a kernel (path or text) of the subset; raise ADError with file:line outside it."""
    text, name, files, _ = _read(path_or_text)
    return parse_text(text, name, files)


def adjoint(path_or_text, options: ADOptions | None = None) -> AdjointKernel:
    """The adjoint kernel and its driving metadata, cached by source sha256 and options."""
    options = options or ADOptions()
    text, name, files, original = _read(path_or_text)
    from .syntax import source_sha256

    key = (source_sha256(text), name, options.key())
    if key not in _CACHE:
        _CACHE[key] = build(parse_text(text, name, files), options)
    return _CACHE[key]


def tangent(path_or_text, options: TangentOptions | None = None) -> TangentKernel:
    """The tangent (forward-mode) kernel of a primal and its driving metadata, cached like :func:`adjoint`."""
    options = options or TangentOptions()
    text, name, files, _ = _read(path_or_text)
    from .syntax import source_sha256

    key = (source_sha256(text), name, options.key())
    if key not in _CACHE:
        _CACHE[key] = build_tangent(parse_text(text, name, files), options)
    return _CACHE[key]


def tangent_source(path_or_text, options: TangentOptions | None = None) -> str:
    """Tangent GLSL: the primal's outputs and their derivatives along every differentiated component."""
    return tangent(path_or_text, options).source


def adjoint_source(path_or_text, options: ADOptions | None = None) -> str:
    """Adjoint GLSL (self-contained, compiles with ``ctx.compute_shader``)."""
    return adjoint(path_or_text, options).source


def emit(path) -> str:
    """What ``glvol ad emit FILE`` prints: the adjoint source with default options."""
    return adjoint_source(Path(path))
