"""Assembly of the adjoint kernel: declarations, registry functions, bwd_<name> helpers, main."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import ADError
from . import syntax as S
from .emit import Emitter
from .lower import Lowerer
from .types import FLOAT_SHAPES, comp_suffix, is_float, ncomp

GLSL_AD = Path(__file__).resolve().parents[2] / "glsl" / "ad"
VOLUME_GRADIENTS = ("central", "trilinear", "precomputed")
#: Where the adjoint writes the gradient: one row per work group (summed in the group) or one row
#: per invocation (the per-invocation contributions before any reduction, e.g. per DRR pixel).
PARTIALS = ("group", "invocation")

#: Hand-written adjoints of intrinsics: name -> (GLSL file under glsl/ad/, what it provides).
INTRINSIC_ADJOINTS = {
    "texture": ("volume_gradient.glsl", "ad_volume_gradient_<mode>(sampler3D, vec3 p_tex) -> d value / d p_tex"),
}


@dataclass(frozen=True)
class ADOptions:
    """Options of the adjoint emitter.

    ================  =========  ======================================================
    name              default    meaning
    ================  =========  ======================================================
    volume_gradient   "central"  adjoint of texture(): "central" (central differences
                                 on the fly), "trilinear" (exact derivative of the
                                 trilinear interpolant) or "precomputed" (a gradient
                                 texture ``ad_gradient_<sampler>`` bound by the host)
    fuse              True       drop forward loops whose results the reverse sweep
                                 never reads (one traversal instead of two)
    max_tape          64         largest constant trip count a loop with upward-exposed
                                 carried state may be taped for
    differentiate     None       override of the ``// ad: differentiate`` pragma
    partials          "group"    "group": ``ad_partials[group * param_count + slot]``,
                                 the work group's sum; "invocation":
                                 ``ad_partials[invocation * param_count + slot]`` with
                                 the linear global invocation index (x fastest over
                                 the whole dispatch), each invocation's own adjoint
                                 (e.g. per-pixel gradient contributions), no reduction
    ================  =========  ======================================================
    """

    volume_gradient: str = "central"
    fuse: bool = True
    max_tape: int = 64
    differentiate: tuple | None = None
    partials: str = "group"

    def __post_init__(self):
        if self.volume_gradient not in VOLUME_GRADIENTS:
            raise ADError(f"volume_gradient must be one of {VOLUME_GRADIENTS}, got {self.volume_gradient!r}")
        if self.partials not in PARTIALS:
            raise ADError(f"partials must be one of {PARTIALS}, got {self.partials!r}")
        if int(self.max_tape) < 0:
            raise ADError(f"max_tape must be >= 0, got {self.max_tape!r}")

    def key(self) -> str:
        d = None if self.differentiate is None else ",".join(self.differentiate)
        key = f"volume_gradient={self.volume_gradient}, fuse={self.fuse}, max_tape={self.max_tape}, differentiate={d}"
        return key if self.partials == "group" else f"{key}, partials={self.partials}"


@dataclass(frozen=True)
class Param:
    """One differentiable uniform: its components occupy ``offset:offset+size`` of a partials row."""

    name: str
    type: str
    offset: int
    size: int


@dataclass(frozen=True)
class AdjointKernel:
    """The emitted adjoint and how to drive it.

    The kernel reads the primal's uniforms, textures and buffers, one seed array
    ``d_<output>[]`` per output array (the adjoint of each output element), and writes
    ``ad_partials[group * param_count + slot]``: per-work-group sums of the gradient.
    Vector components are in x, y, z, w order, matrix components column-major.
    """

    source: str
    sha256: str
    options: ADOptions
    params: tuple
    param_count: int
    seed_bindings: dict
    partials_binding: int
    local_size: tuple
    gradient_samplers: dict  # sampler uniform -> gradient sampler uniform (precomputed mode)
    fused_loops: tuple  # source lines of loops emitted in fused form (no forward traversal)

    @property
    def group_size(self) -> int:
        return self.local_size[0] * self.local_size[1] * self.local_size[2]


def _read_glsl(name: str) -> str:
    return (GLSL_AD / name).read_text()


def _reads_diff(kernel: S.Kernel, diff) -> dict:
    """Which helper functions read a differentiable uniform, directly or through callees."""
    out = {}
    for name, fn in kernel.functions.items():  # source order: callees come first in GLSL
        used = S.names_in(fn.body)
        out[name] = bool(used & set(diff)) or any(out.get(c) for c in used if c in kernel.functions and c != name)
    return out


def _check_calls(kernel: S.Kernel):
    """Reject recursion (GLSL forbids it too) with the line of the call."""
    graph = {}
    for name, fn in kernel.functions.items():
        graph[name] = sorted(c for c in S.calls_in(fn.body) if c in kernel.functions)
    state = {}

    def visit(n, path):
        state[n] = 1
        for c in graph[n]:
            if state.get(c) == 1:
                fn = kernel.functions[n]
                raise kernel.error(fn.line, f"recursion: {' -> '.join(path + [c])} (outside the subset)")
            if not state.get(c):
                visit(c, path + [c])
        state[n] = 2

    for n in graph:
        if not state.get(n):
            visit(n, [n])


def _all_identifiers(kernel: S.Kernel) -> set:
    names = set(kernel.uniforms) | set(kernel.consts) | set(kernel.functions) | set(kernel.defines)
    for b in kernel.buffers:
        names |= {m[1] for m in b.members} | {b.block}
    for fn in kernel.functions.values():
        names |= S.names_in(fn.body) | {p[2] for p in fn.params}
    return names


def marked_uniforms(kernel: S.Kernel, differentiate=None) -> tuple:
    """The uniforms to differentiate (``differentiate``, else the kernel's ``// ad: differentiate``
    marks), checked with the kernel's outputs: the rules the adjoint and the tangent emitters share."""
    diff = tuple(differentiate) if differentiate is not None else kernel.differentiate
    if not diff:
        raise ADError(f"{kernel.name}: nothing to differentiate; mark uniforms with '// ad: differentiate NAME, ...'")
    if not kernel.outputs:
        raise ADError(f"{kernel.name}: no outputs; name the output array with '// ad: output ARRAY'")
    for n in diff:
        u = kernel.uniforms.get(n)
        line = kernel.pragma_lines.get(n, 1)
        if u is None:
            raise kernel.error(line, f"'{n}' is marked differentiable but is not a uniform of the kernel")
        if u.type not in FLOAT_SHAPES:
            raise kernel.error(line, f"'{n}' is a {u.type}; only float, vec2/3/4 and mat2/3/4 uniforms are "
                                     "differentiable")
    arrays = output_buffers(kernel)
    for n in kernel.outputs:
        if n not in arrays:
            raise kernel.error(kernel.pragma_lines.get(n, 1), f"output '{n}' is not a member of a buffer block")
    return diff


def primal_declarations(kernel: S.Kernel) -> list:
    """The primal's defines, layout, uniforms, constants and buffer blocks, as the emitted kernels
    (adjoint and tangent) repeat them before their own declarations: lines of GLSL."""
    out = list(kernel.define_lines) + [kernel.layout_text, ""]
    out += [u.text for u in kernel.uniforms.values()]
    out += [c.text for c in kernel.consts.values()]
    out += [b.text for b in kernel.buffers]
    return out


def output_buffers(kernel: S.Kernel) -> dict:
    """Buffer-block member name -> its block."""
    return {m[1]: b for b in kernel.buffers for m in b.members}


def build(kernel: S.Kernel, options: ADOptions) -> AdjointKernel:
    """Emit the adjoint of ``kernel``."""
    diff = marked_uniforms(kernel, options.differentiate)
    for name in kernel.uniforms:
        if name.startswith(("ad_", "d_")):
            u = kernel.uniforms[name]
            raise kernel.error(u.line, f"'{name}': names starting with 'ad_' or 'd_' are reserved for the adjoint")
    _check_calls(kernel)
    reads_diff = _reads_diff(kernel, diff)
    taken = _all_identifiers(kernel) | {f"d_{n}" for n in diff}

    # helper functions that get a bwd_<name>: those called from main (transitively)
    helpers = [fn for name, fn in kernel.functions.items() if name != "main"]
    bwd_lines, uses_texture, fused = [], set(), []
    for fn in helpers:
        lw = Lowerer(kernel, fn, diff, kernel.outputs, options, reads_diff, taken)
        ir = lw.lower()
        em = Emitter(lw, options, temp_prefix=f"ad_{fn.name}_t")
        float_params = [(t, n) for _, t, n in fn.params if is_float(t)]
        sig = [f"{t} {n}" for _, t, n in fn.params]
        if is_float(fn.ret):
            sig.append(f"{fn.ret} d_ad_ret")
        sig += [f"inout {t} d_{n}" for t, n in float_params]
        body = em.function_body(ir, skip_adj=(lw.ret_ver,))
        bwd_lines += [f"// adjoint of {fn.name}() (line {kernel.where(fn.line).rpartition(':')[2]}): "
                      f"d_<param> += (d {fn.name} / d <param>)^T d_ad_ret",
                      f"void bwd_{fn.name}({', '.join(sig)})", "{"] + body + ["}", ""]
        uses_texture |= em.uses_texture

    main = kernel.functions["main"]
    lw = Lowerer(kernel, main, diff, kernel.outputs, options, reads_diff, taken)
    ir = lw.lower()
    em = Emitter(lw, options)
    main_body = em.function_body(ir)
    uses_texture |= em.uses_texture
    fused = tuple(kernel.where(line).rpartition(":")[2] for line in em.fused)

    # layout of the gradient rows
    params, offset = [], 0
    for n in diff:
        t = kernel.uniforms[n].type
        params.append(Param(n, t, offset, ncomp(t)))
        offset += ncomp(t)
    used = [b.binding for b in kernel.buffers if b.binding is not None]
    nxt = (max(used) + 1) if used else 0
    seeds = {}
    for n in kernel.outputs:
        seeds[n] = nxt
        nxt += 1
    partials_binding = nxt
    gradient_samplers = {s: f"ad_gradient_{s}" for s in sorted(uses_texture)} \
        if options.volume_gradient == "precomputed" else {}

    size = kernel.local_size[0] * kernel.local_size[1] * kernel.local_size[2]
    pow2 = 1
    while pow2 < size:
        pow2 *= 2

    out = ["#version 430",
           f"// generated by glvol.ad from {kernel.name}, do not edit",
           f"// source sha256 {kernel.sha256}",
           f"// options: {options.key()}",
           "// differentiable: " + ", ".join(f"{p.name} ({p.type}, slots {p.offset}..{p.offset + p.size - 1})"
                                              for p in params),
           "// seeds: " + ", ".join(f"d_{n}[] at binding {b}" for n, b in seeds.items()),
           (f"// gradient: ad_partials[group * {offset} + slot] at binding {partials_binding}, one row per work group"
            if options.partials == "group" else
            f"// gradient: ad_partials[invocation * {offset} + slot] at binding {partials_binding}, one row per "
            "invocation (no reduction)"),
           "// fused loops (no forward traversal): " + (", ".join(f"line {x}" for x in fused) or "none"),
           ""]
    out += primal_declarations(kernel)
    out += ["", "// adjoint seeds and per-work-group gradient partials (glvol.ad)"]
    for n, b in seeds.items():
        out.append(f"layout(std430, binding = {b}) readonly buffer AdSeed_{n} {{ float d_{n}[]; }};")
    out.append(f"layout(std430, binding = {partials_binding}) writeonly buffer AdPartials {{ float ad_partials[]; }};")
    for s, g in gradient_samplers.items():
        out.append(f"uniform sampler3D {g};  // gradient of {s} (glvol.ad.volume_gradient)")
    out += ["", "// adjoints of the differentiable uniforms, per invocation"]
    for p in params:
        out.append(f"{p.type} d_{p.name};")
    if options.partials == "group":
        out += ["", f"#define AD_GROUP_SIZE {size}", f"#define AD_GROUP_SIZE_POW2 {pow2}",
                f"#define AD_PARAM_COUNT {offset}", "// ---- glsl/ad/group_reduce.glsl",
                _read_glsl("group_reduce.glsl").rstrip()]
    else:
        out += ["", f"#define AD_PARAM_COUNT {offset}", "// ---- glsl/ad/invocation_store.glsl",
                _read_glsl("invocation_store.glsl").rstrip()]
    store = "ad_reduce_store" if options.partials == "group" else "ad_invocation_store"
    if uses_texture:
        out += ["// ---- glsl/ad/volume_gradient.glsl", _read_glsl("volume_gradient.glsl").rstrip()]
    out += ["", "// ---- primal helper functions (verbatim)"]
    for fn in helpers:
        out += [fn.text, ""]
    out += ["// ---- adjoint helper functions"] + bwd_lines
    out += ["// ---- adjoint of main(): forward sweep, then reverse sweep",
            "void ad_invocation()", "{"] + main_body + ["}", "",
            "void main()", "{"]
    for p in params:
        out.append(f"    d_{p.name} = {p.type}(0.0);" if p.type != "float" else f"    d_{p.name} = 0.0;")
    out.append("    ad_invocation();")
    out.append("    // every invocation reaches the reduction (early returns left ad_invocation only)"
               if options.partials == "group" else
               "    // every invocation writes its row (early returns left ad_invocation only)")
    for p in params:
        for i in range(p.size):
            out.append(f"    {store}(d_{p.name}{comp_suffix(p.type, i)}, {p.offset + i}u);")
    out += ["}", ""]
    text = "\n".join(out)
    return AdjointKernel(text, kernel.sha256, options, tuple(params), offset, seeds, partials_binding,
                         kernel.local_size, gradient_samplers, fused)
