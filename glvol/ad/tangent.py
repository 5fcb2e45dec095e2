"""Tangent (forward-mode) GLSL by source transformation: the primal and its directional derivatives in one pass.

The same parsed subset and versioned IR as the adjoint (:mod:`glvol.ad.lower`), walked forwards:
every float statement ``y = f(x, ...)`` is followed, for each direction j, by
``ad_d<j>_y = Σ_s ∂f/∂s · ad_d<j>_s`` (sympy derivatives, ``sympy.cse`` per statement). The
directions are the components of the differentiated uniforms in slot order (for the DRR the six
pose parameters): the tangent of uniform component k in direction j is 1 if j = k else 0, and
tangents that sympy reduces to a constant are propagated as constants, not declared (the
translation's unit tangents vanish from the rotation's code and vice versa).

* Loops run forwards once; an accumulator's tangent is accumulated in place beside it (no tape,
  no recomputation, nothing carried between passes).
* Helpers get ``jvp_<name>(params..., ad_d_<param>...)``: one direction's tangent of the return
  value (the primal call stays; the compiler shares the common subexpressions).
* ``texture(s, p)`` becomes one call that returns value and gradient together
  (``glsl/ad/value_gradient.glsl``, :data:`VALUE_GRADIENTS`): ``"trilinear"`` (the value and the
  exact derivative of the trilinear interpolant from the same 8 texels), ``"gather"`` (the same
  from two ``textureGather`` of a 2D-array copy of the volume), ``"precomputed"`` (one
  RGBA fetch of a texture whose RGB is ∇ and A the value, :func:`glvol.ad.value_gradient`) or
  ``"central"`` (the filtered value and central differences, 7 fetches).
* Every ``// ad: output`` array keeps its primal write and gets
  ``ad_tangent_<out>[index * direction_count + j]``, the tangent of that element.

The reduction over invocations (e.g. an NCC's seeds times the tangents) is the caller's: a
tangent kernel has no global sums, so a value whose derivative needs them (dE/dI_p of NCC) is
formed afterwards, per pixel, from the tangents (docs/ad.md, "Tangent mode").
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..errors import ADError
from . import syntax as S
from .adjoint import (ADOptions, _all_identifiers, _check_calls, _read_glsl, _reads_diff, marked_uniforms,
                      output_buffers, primal_declarations)
from .emit import _clean
from .ir import IRAccum, IRAssign, IRBack, IRCall, IRDeclare, IRFor, IRGuard, IRIf, IROutput
from .lower import Lowerer
from .printer import glsl
from .types import comp_suffix, is_float, ncomp

#: How ``texture()`` gives value and gradient in the tangent kernel (glsl/ad/value_gradient.glsl).
VALUE_GRADIENTS = ("trilinear", "gather", "precomputed", "central")
#: The extra sampler a mode reads, bound by the host: mode -> (GLSL type, name prefix).
EXTRA_SAMPLERS = {"precomputed": ("sampler3D", "ad_gradient_"), "gather": ("sampler2DArray", "ad_layers_")}


@dataclass(frozen=True)
class TangentOptions:
    """Options of the tangent emitter.

    ================  ===========  ======================================================
    name              default      meaning
    ================  ===========  ======================================================
    volume_gradient   "trilinear"  value and gradient of texture(): "trilinear" (8 texel
                                   fetches, exact derivative of the interpolant),
                                   "gather" (the same from 2 textureGather of
                                   ``ad_layers_<sampler>``, a sampler2DArray copy),
                                   "precomputed" (one RGBA fetch of
                                   ``ad_gradient_<sampler>``: RGB = gradient, A = value)
                                   or "central" (filtered value, central differences)
    differentiate     None         override of the ``// ad: differentiate`` pragma
    ================  ===========  ======================================================
    """

    volume_gradient: str = "trilinear"
    differentiate: tuple | None = None

    def __post_init__(self):
        if self.volume_gradient not in VALUE_GRADIENTS:
            raise ADError(f"tangent volume_gradient must be one of {VALUE_GRADIENTS}, got {self.volume_gradient!r}")

    def key(self) -> str:
        d = None if self.differentiate is None else ",".join(self.differentiate)
        return f"mode=tangent, volume_gradient={self.volume_gradient}, differentiate={d}"


@dataclass(frozen=True)
class TangentKernel:
    """The emitted tangent kernel and how to drive it.

    It reads and writes what the primal does and, per output array ``out``, writes
    ``ad_tangent_<out>[index * direction_count + j]`` = d out[index] / d (direction j) at
    ``tangent_bindings[out]``. Directions are the differentiated uniforms' components in
    ``params`` order (vector components x, y, z, w; matrices column-major).
    """

    source: str
    sha256: str
    options: TangentOptions
    params: tuple  # glvol.ad.Param: name, type, offset (first direction), size
    direction_count: int
    tangent_bindings: dict
    output_bindings: dict  # output array -> the primal's binding of its buffer
    local_size: tuple
    gradient_samplers: dict  # sampler uniform -> the extra sampler the host binds ("precomputed", "gather")


def _number(e) -> bool:
    return isinstance(e, sp.Basic) and e.is_Number


class TangentEmitter:
    """The forward sweep of one lowered function with the tangents of ``directions`` directions.

    ``seed(ver, component, j)`` gives the tangent of an input (a differentiated uniform or a
    helper's parameter); every other active version gets its tangents from its statement.
    """

    def __init__(self, lw: Lowerer, directions: int, seed, mode: str, temp_prefix: str, jvp_names: dict):
        self.lw = lw
        self.k = lw.k
        self.n = directions
        self.seed = seed
        self.mode = mode
        self.temp_prefix = temp_prefix
        self.tmp = 0
        self.jvp_names = jvp_names
        self.tan = {}  # (Ver, j) -> [sympy expression per component]
        self.uses_texture = set()
        self.outputs = []  # (array, index text) of the tangent writes
        self.vg = 0

    # -- names

    @staticmethod
    def var(ver, j) -> str:
        return f"ad_d{j}_{ver.name}"

    def comp_symbols(self, ver, j):
        return [sp.Symbol(self.var(ver, j) + comp_suffix(ver.type, c), real=True) for c in range(ncomp(ver.type))]

    def comment(self, line):
        where = self.k.where(line)
        file, _, number = where.rpartition(":")
        loc = f"line {number}" if file == self.k.name else where
        return f"// from {loc}: {self.k.source_line(line)}"

    def tangent_of(self, s, j):
        """The tangent of sympy symbol ``s`` (a version component) in direction j (0 if passive)."""
        if s not in self.lw.symtab:
            return sp.Integer(0)
        v, c = self.lw.symtab[s]
        if not v.active:
            return sp.Integer(0)
        if (v, j) in self.tan:
            return self.tan[(v, j)][c]
        got = self.seed(v, c, j)
        if got is None:
            raise ADError(f"{self.k.name}: internal: no tangent for {v.name} (direction {j})")
        return got

    def directional(self, comps, j):
        """[Σ_s ∂f_c/∂s · tangent(s, j)] for each component f_c."""
        out = []
        for f in comps:
            d = sp.Integer(0)
            for s in sorted(f.free_symbols, key=lambda x: x.name):
                t = self.tangent_of(s, j)
                if t == 0:
                    continue
                d += _clean(sp.diff(f, s)) * t
            out.append(d)
        return out

    def text_of(self, ver, comps) -> str:
        """GLSL text of a value of ver's type with components ``comps``."""
        n = ncomp(ver.type)
        if n == 1:
            return glsl(comps[0])
        texts = [glsl(c) for c in comps]
        if all(_number(c) for c in comps) and len(set(texts)) == 1:
            return f"{ver.type}({texts[0]})"
        first = comp_suffix(ver.type, 0)
        base = texts[0][:-len(first)] if texts[0].endswith(first) else None
        if base and all(t == base + comp_suffix(ver.type, i) for i, t in enumerate(texts)):
            return base
        return f"{ver.type}({', '.join(texts)})"

    def cse(self, exprs):
        temps = sp.numbered_symbols(self.temp_prefix, start=self.tmp, real=True)
        repl, reduced = sp.cse(exprs, symbols=temps, order="canonical")
        self.tmp += len(repl)
        return [f"float {t.name} = {glsl(e)};" for t, e in repl], reduced

    # -- statements

    def define(self, ver, per_dir, force=False):
        """Record (and, where not constant, declare) the tangents ``per_dir[j]`` of ``ver``."""
        flat = [e for comps in per_dir for e in comps]
        lines, reduced = self.cse(flat)
        n = ncomp(ver.type)
        for j in range(self.n):
            comps = reduced[j * n:(j + 1) * n]
            if not force and all(_number(c) for c in comps):
                self.tan[(ver, j)] = list(comps)
                continue
            text = self.text_of(ver, comps)
            lines.append(f"{ver.type} {self.var(ver, j)} = {text};")
            self.tan[(ver, j)] = self.comp_symbols(ver, j)
        return lines

    def block(self, stmts, ind, forced):
        lines = []
        for st in stmts:
            lines += self.stmt(st, ind, forced)
        return lines

    def stmt(self, st, ind, forced):
        pad = "    " * ind
        if isinstance(st, IRGuard):
            return [pad + self.comment(st.line), pad + f"if ({st.cond}) return;"]
        if isinstance(st, IRDeclare):
            lines = [pad + f"{st.ver.type} {st.ver.name};"]
            if st.ver.active:
                for j in range(self.n):
                    lines.append(pad + f"{st.ver.type} {self.var(st.ver, j)};")
                    self.tan[(st.ver, j)] = self.comp_symbols(st.ver, j)
            return lines
        if isinstance(st, IRAssign):
            lines = [pad + f for f in st.fwd]
            if st.comps is None or not st.ver.active:
                return lines
            per_dir = [self.directional(st.comps, j) for j in range(self.n)]
            if not st.decl:  # the copy into an if/else join version, declared by its IRDeclare
                for j in range(self.n):
                    lines.append(pad + f"{self.var(st.ver, j)} = {self.text_of(st.ver, per_dir[j])};")
                return lines
            return lines + [pad + x for x in self.define(st.ver, per_dir, force=st.ver in forced)]
        if isinstance(st, IRAccum):
            lines = [pad + f for f in st.fwd]
            if st.comps is None or not st.ver.active:
                return lines
            flat = [e for j in range(self.n) for e in self.directional(st.comps, j)]
            tmp, reduced = self.cse(flat)
            lines += [pad + x for x in tmp]
            n = ncomp(st.ver.type)
            for j in range(self.n):
                comps = reduced[j * n:(j + 1) * n]
                if all(c == 0 for c in comps):
                    continue
                if n == 1 or all(c != 0 for c in comps):
                    lines.append(pad + f"{self.var(st.ver, j)} += {self.text_of(st.ver, comps)};")
                else:
                    for c, e in enumerate(comps):
                        if e != 0:
                            lines.append(pad + f"{self.var(st.ver, j)}{comp_suffix(st.ver.type, c)} += {glsl(e)};")
            return lines
        if isinstance(st, IRBack):
            lines = [pad + f"{st.ver.name} = {st.src.name};"]
            if st.ver.active:
                for j in range(self.n):
                    lines.append(pad + f"{self.var(st.ver, j)} = {self.text_of(st.ver, self.tangent_list(st.src, j))};")
            return lines
        if isinstance(st, IROutput):
            value = glsl(st.comps[0])
            lines = [pad + self.comment(st.line), pad + f"{st.array}[{st.index}] = {value};"]
            flat = [self.directional(st.comps, j)[0] for j in range(self.n)]
            tmp, reduced = self.cse(flat)
            lines += [pad + x for x in tmp]
            for j, e in enumerate(reduced):
                lines.append(pad + f"ad_tangent_{st.array}[({st.index}) * {self.n} + {j}] = {glsl(e)};")
            self.outputs.append(st.array)
            return lines
        if isinstance(st, IRCall):
            return self.call(st, pad, forced)
        if isinstance(st, IRIf):
            lines = [pad + f"if ({st.cond.name}) {{"] + self.block(st.then, ind + 1, forced)
            if st.other:
                lines += [pad + "} else {"] + self.block(st.other, ind + 1, forced)
            return lines + [pad + "}"]
        if isinstance(st, IRFor):
            return self.loop(st, ind, forced)
        raise TypeError(st)

    def tangent_list(self, ver, j):
        return [self.tangent_of(s, j) for s in ver.syms]

    def call(self, st, pad, forced):
        v = st.ver
        if st.sampler is not None:
            p = st.args[1][0]
            if not (v.active and p.active):
                return [pad + f for f in st.fwd]
            self.uses_texture.add(st.sampler)
            tex = EXTRA_SAMPLERS[self.mode][1] + st.sampler if self.mode in EXTRA_SAMPLERS else st.sampler
            vg = f"ad_vg{self.vg}"
            self.vg += 1
            lines = [pad + self.comment(st.line),
                     pad + f"vec4 {vg} = ad_value_gradient_{self.mode}({tex}, {p.name});  // (gradient, value)",
                     pad + f"vec4 {v.name} = vec4({vg}.w, 0.0, 0.0, 1.0);  // texture() of a single-channel volume"]
            g = [sp.Symbol(f"{vg}.{c}", real=True) for c in "xyz"]
            per_dir = []
            for j in range(self.n):
                tp = self.tangent_list(p, j)
                per_dir.append([sum((a * b for a, b in zip(g, tp)), sp.Integer(0))] + [sp.Integer(0)] * 3)
            return lines + [pad + x for x in self.define(v, per_dir, force=v in forced)]
        lines = [pad + f for f in st.fwd]
        if not v.active or not is_float(v.type):
            return lines
        fn = self.k.functions[st.fn]
        per_dir_text = []
        for j in range(self.n):
            args, nonzero = [], False
            for (a, txt), (_, ptype, _) in zip(st.args, fn.params):
                if not is_float(ptype):
                    continue
                comps = self.tangent_list(a, j) if a is not None and a.active else [sp.Integer(0)] * ncomp(ptype)
                nonzero |= any(c != 0 for c in comps)
                args.append(self.text_of(a if a is not None else _Typed(ptype), comps))
            per_dir_text.append((args, nonzero))
        for j, (args, nonzero) in enumerate(per_dir_text):
            if not nonzero:
                self.tan[(v, j)] = [sp.Integer(0)] * ncomp(v.type)
                if v in forced:
                    lines.append(pad + f"{v.type} {self.var(v, j)} = {_zero(v.type)};")
                    self.tan[(v, j)] = self.comp_symbols(v, j)
                continue
            call_args = [t for _, t in st.args] + args
            lines.append(pad + f"{v.type} {self.var(v, j)} = {self.jvp_names[st.fn]}({', '.join(call_args)});")
            self.tan[(v, j)] = self.comp_symbols(v, j)
        return lines

    def loop(self, st, ind, forced):
        pad = "    " * ind
        c = st.counter
        inc = f"++{c.name}" if st.step == 1 else f"{c.name} += {st.step}"
        lines = [pad + self.comment(st.line),
                 pad + f"for ({c.type} {c.name} = {st.start}; {c.name} < {st.end}; {inc}) {{"]
        lines += self.block(st.body, ind + 1, forced)
        return lines + [pad + "}"]


@dataclass
class _Typed:
    type: str


def _zero(t):
    return "0.0" if t == "float" else f"{t}(0.0)"


def _forced(stmts, out=None):
    """Versions whose tangents must be variables: loop accumulators and carried values (updated in place)."""
    out = set() if out is None else out
    for st in stmts:
        if isinstance(st, IRFor):
            out |= set(st.accum) | {v for v, _ in st.carried}
            _forced(st.body, out)
        elif isinstance(st, IRIf):
            _forced(st.then, out)
            _forced(st.other, out)
    return out


def build_tangent(kernel: S.Kernel, options: TangentOptions):
    """Emit the tangent kernel of ``kernel`` (a :class:`TangentKernel`)."""
    from .adjoint import Param

    diff = marked_uniforms(kernel, options.differentiate)
    arrays = output_buffers(kernel)
    _check_calls(kernel)
    reads_diff = _reads_diff(kernel, diff)
    taken = _all_identifiers(kernel)
    lower_options = ADOptions(differentiate=diff)  # the lowering's loop rules (the same subset as the adjoint)

    params, offset = [], 0
    for n in diff:
        t = kernel.uniforms[n].type
        params.append(Param(n, t, offset, ncomp(t)))
        offset += ncomp(t)
    slots = {p.name: p.offset for p in params}
    directions = offset

    helpers = [fn for name, fn in kernel.functions.items() if name != "main"]
    jvp_names = {fn.name: f"jvp_{fn.name}" for fn in helpers}
    jvp_lines, uses_texture = [], set()
    for fn in helpers:
        direct = sorted(S.names_in(fn.body) & set(diff))
        if direct:
            raise kernel.error(fn.line, f"{fn.name}() reads the differentiated uniform(s) {direct} directly; the "
                                        "tangent mode needs them passed as parameters")
        lw = Lowerer(kernel, fn, diff, kernel.outputs, lower_options, reads_diff, taken)
        ir = lw.lower()
        param_vers = {p: i for i, p in enumerate(lw.params)}

        def seed(v, c, j, param_vers=param_vers):
            if v in param_vers:
                return sp.Symbol(f"ad_d_{v.name}" + comp_suffix(v.type, c), real=True)
            return None

        em = TangentEmitter(lw, 1, seed, options.volume_gradient, f"ad_{fn.name}_t", jvp_names)
        body = em.block(ir, 1, _forced(ir))
        ret = lw.ret_ver
        if not is_float(fn.ret):
            continue  # no tangent to return; not called with an active result
        float_params = [(t, n) for _, t, n in fn.params if is_float(t)]
        sig = [f"{t} {n}" for _, t, n in fn.params] + [f"{t} ad_d_{n}" for t, n in float_params]
        ret_text = em.text_of(ret, em.tangent_list(ret, 0)) if ret.active else _zero(fn.ret)
        jvp_lines += [f"// tangent of {fn.name}() (line {kernel.where(fn.line).rpartition(':')[2]}): "
                      f"d {fn.name} = Σ (d {fn.name} / d <param>) ad_d_<param>",
                      f"{fn.ret} jvp_{fn.name}({', '.join(sig)})", "{"] + body + [f"    return {ret_text};", "}", ""]
        uses_texture |= em.uses_texture

    main = kernel.functions["main"]
    lw = Lowerer(kernel, main, diff, kernel.outputs, lower_options, reads_diff, taken)
    ir = lw.lower()

    def seed_main(v, c, j):
        if v.name in slots and lw.globals.get(v.name) is v:
            return sp.Integer(1 if slots[v.name] + c == j else 0)
        return None

    em = TangentEmitter(lw, directions, seed_main, options.volume_gradient, "ad_t", jvp_names)
    main_body = em.block(ir, 1, _forced(ir))
    uses_texture |= em.uses_texture

    used = [b.binding for b in kernel.buffers if b.binding is not None]
    nxt = (max(used) + 1) if used else 0
    bindings = {}
    for n in kernel.outputs:
        bindings[n] = nxt
        nxt += 1
    extra = EXTRA_SAMPLERS.get(options.volume_gradient)
    gradient_samplers = {s: extra[1] + s for s in sorted(uses_texture)} if extra else {}

    out = ["#version 430",
           f"// generated by glvol.ad from {kernel.name}, do not edit",
           f"// source sha256 {kernel.sha256}",
           f"// options: {options.key()}",
           "// directions: " + ", ".join(f"{p.name} ({p.type}, {p.offset}..{p.offset + p.size - 1})" for p in params),
           "// tangents: " + ", ".join(f"ad_tangent_{n}[index * {directions} + direction] at binding {b}"
                                       for n, b in bindings.items()),
           ""]
    out += primal_declarations(kernel)
    out += ["", "// tangents of the outputs (glvol.ad tangent mode)"]
    for n, b in bindings.items():
        out.append(f"layout(std430, binding = {b}) writeonly buffer AdTangent_{n} {{ float ad_tangent_{n}[]; }};")
    for s, g in gradient_samplers.items():
        out.append(f"uniform {extra[0]} {g};  // " + (f"RGB = gradient of {s}, A = {s} (glvol.ad.value_gradient)"
                                                      if options.volume_gradient == "precomputed" else
                                                      f"{s} as a 2D array, layer k = slice z = k (NEAREST)"))
    if uses_texture:
        out += ["// ---- glsl/ad/volume_gradient.glsl", _read_glsl("volume_gradient.glsl").rstrip(),
                "// ---- glsl/ad/value_gradient.glsl", _read_glsl("value_gradient.glsl").rstrip()]
    out += ["", "// ---- primal helper functions (verbatim)"]
    for fn in helpers:
        out += [fn.text, ""]
    out += ["// ---- tangent helper functions"] + jvp_lines
    out += ["// ---- main(): the primal and its tangents in one pass", "void main()", "{"] + main_body + ["}", ""]
    text = "\n".join(out)
    missing = [n for n in kernel.outputs if n not in em.outputs]
    if missing:
        raise ADError(f"{kernel.name}: output(s) {missing} are never written")
    outputs = {n: arrays[n].binding for n in kernel.outputs}
    return TangentKernel(text, kernel.sha256, options, tuple(params), directions, bindings, outputs, kernel.local_size,
                         gradient_samplers)


__all__ = ["TangentOptions", "TangentKernel", "VALUE_GRADIENTS", "build_tangent"]
