"""Emission of one lowered function as GLSL: the forward sweep, then the reverse sweep.

The reverse sweep walks the IR backwards; for each float statement ``y = f(x, ...)`` it adds
``d_x += (df/dx)^T d_y`` over the active inputs, differentiated by sympy and shared through
``sympy.cse`` (``float ad_tN = ...;``). Loops run backwards (or, for accumulators only, in any
order) and recompute each iteration's forward values. The forward sweep is then
dead-code-eliminated against what the reverse sweep reads: a forward loop none of whose
results are read is dropped (the *fused* form, one traversal instead of two).
"""
from __future__ import annotations

import sympy as sp

from .ir import IRAccum, IRAssign, IRBack, IRCall, IRDeclare, IRFor, IRGuard, IRIf, IROutput
from .lower import Lowerer
from .printer import glsl
from .types import comp_suffix, is_float, ncomp, zero_of


def _clean(d):
    """Zero the derivatives of floor/ceil/step/round/trunc (piecewise constant)."""
    if d.has(sp.Derivative) or d.has(sp.Subs):
        d = d.replace(lambda x: isinstance(x, (sp.Derivative, sp.Subs)), lambda x: sp.Integer(0))
    return d


class Emitter:
    """Forward and reverse sweeps of one lowered function as GLSL lines."""

    def __init__(self, lw: Lowerer, options, temp_prefix="ad_t"):
        self.lw = lw
        self.k = lw.k
        self.opt = options
        self.tmp = 0
        self.temp_prefix = temp_prefix
        self.fused = []
        self.uses_texture = set()
        self.reversed_loops = set()

    # -- helpers

    def comment(self, line):
        where = self.k.where(line)
        file, _, number = where.rpartition(":")
        loc = f"line {number}" if file == self.k.name else where
        return f"// from {loc}: {self.k.source_line(line)}"

    def ver_of(self, s):
        if s in self.lw.symtab:
            return {self.lw.symtab[s][0]}
        return set(self.lw.atom_reads.get(s, ()))

    def partials(self, outputs, line, reads):
        """Lines for d_x += (df/dx)^T d_y over the active inputs of outputs [(f_c, D_c)]."""
        updates = {}
        for f, D in outputs:
            for s in sorted(f.free_symbols, key=lambda x: x.name):
                if s not in self.lw.symtab:
                    continue
                v, kk = self.lw.symtab[s]
                if not v.active:
                    continue
                d = _clean(sp.diff(f, s))
                if d == 0:
                    continue
                key = (v.order, kk)
                updates.setdefault(key, [v, kk, sp.Integer(0)])
                updates[key][2] += d * D
        if not updates:
            return []
        keys = sorted(updates)
        exprs = [updates[kk][2] for kk in keys]
        temps = sp.numbered_symbols(self.temp_prefix, start=self.tmp, real=True)
        repl, reduced = sp.cse(exprs, symbols=temps, order="canonical")
        self.tmp += len(repl)
        lines = []
        for t, e in repl:
            for s in e.free_symbols:
                reads |= self.ver_of(s)
            lines.append(f"float {t.name} = {glsl(e)};")
        for e in reduced:
            for s in e.free_symbols:
                reads |= self.ver_of(s)
        by_ver = {}
        for kk, e in zip(keys, reduced):
            v, comp, _ = updates[kk]
            by_ver.setdefault(v.order, (v, {}))[1][comp] = e
        for _, (v, comps) in sorted(by_ver.items()):
            n = ncomp(v.type)
            if n > 1 and len(comps) == n:
                texts = [glsl(comps[i]) for i in range(n)]
                base = texts[0][:-2] if texts[0].endswith(".x") else None
                if base and all(t == base + comp_suffix(v.type, i) for i, t in enumerate(texts)):
                    lines.append(f"{v.adj} += {base};")
                else:
                    lines.append(f"{v.adj} += {v.type}({', '.join(texts)});")
            else:
                for comp, e in sorted(comps.items()):
                    lines.append(f"{v.adj}{comp_suffix(v.type, comp)} += {glsl(e)};")
        return lines

    def adj_syms(self, v):
        return [sp.Symbol(v.adj + comp_suffix(v.type, kk), real=True) for kk in range(ncomp(v.type))]

    def declared_in(self, stmts):
        out = []
        for st in stmts:
            if isinstance(st, (IRAssign, IRCall, IRDeclare)) and getattr(st, "decl", True):
                if st.ver.active and st.ver not in out:
                    out.append(st.ver)
        return out

    def adj_decls(self, stmts, skip=()):
        return [f"{v.type} {v.adj} = {zero_of(v.type)};" for v in self.declared_in(stmts) if v not in skip]

    # -- reverse sweep

    def rev_block(self, stmts, reads, ind):
        lines = []
        for st in reversed(stmts):
            body = self.rev_stmt(st, reads, ind)
            if body:
                lines += body
        return lines

    def rev_stmt(self, st, reads, ind):
        pad = "    " * ind
        if isinstance(st, (IRAssign, IRAccum)):
            v = st.ver
            if st.comps is None or not v.active:
                return []
            outs = list(zip(st.comps, self.adj_syms(v)))
            body = self.partials(outs, st.line, reads)
            return [pad + self.comment(st.line)] + [pad + b for b in body] if body else []
        if isinstance(st, IRBack):
            if not st.ver.active:
                return []
            return [pad + f"{st.src.adj} += {st.ver.adj};  // the carried value's adjoint goes to this iteration",
                    pad + f"{st.ver.adj} = {zero_of(st.ver.type)};"]
        if isinstance(st, IROutput):
            seed = sp.Symbol(f"d_{st.array}[{st.index}]", real=True)
            self.lw.atom_reads[seed] = set(st.reads)
            body = self.partials([(st.comps[0], seed)], st.line, reads)
            if body:
                reads |= st.reads
            return [pad + self.comment(st.line)] + [pad + b for b in body] if body else []
        if isinstance(st, IRCall):
            v = st.ver
            if not v.active:
                return []
            if st.sampler is not None:
                p = st.args[1][0]
                if not p.active:
                    return []
                self.uses_texture.add(st.sampler)
                reads.add(p)
                mode = self.opt.volume_gradient
                tex = f"ad_gradient_{st.sampler}" if mode == "precomputed" else st.sampler
                return [pad + self.comment(st.line),
                        pad + f"{p.adj} += {v.adj}.x * ad_volume_gradient_{mode}({tex}, {p.name});"]
            fn = self.k.functions[st.fn]
            lines = [pad + self.comment(st.line)]
            adj_args = []
            for (a, txt), (_, ptype, pname) in zip(st.args, fn.params):
                if not is_float(ptype):
                    continue
                if a is not None and a.active:
                    adj_args.append(a.adj)
                else:
                    self.tmp += 1
                    dummy = f"ad_unused{self.tmp}"
                    lines.append(pad + f"{ptype} {dummy} = {zero_of(ptype)};")
                    adj_args.append(dummy)
            reads |= st.reads
            args = [t for _, t in st.args] + ([v.adj] if is_float(fn.ret) else []) + adj_args
            lines.append(pad + f"bwd_{fn.name}({', '.join(args)});")
            return lines
        if isinstance(st, IRIf):
            r1, r2 = set(), set()
            t = self.rev_block(st.then, r1, ind + 1)
            o = self.rev_block(st.other, r2, ind + 1)
            if not t and not o:
                return []
            reads |= {st.cond}
            reads |= (r1 | r2)
            lines = [pad + self.comment(st.line), pad + f"if ({st.cond.name}) {{"]
            lines += [pad + "    " + d for d in self.adj_decls(st.then)] + t
            if o:
                lines += [pad + "} else {"] + [pad + "    " + d for d in self.adj_decls(st.other)] + o
            return lines + [pad + "}"]
        if isinstance(st, IRFor):
            return self.rev_for(st, reads, ind)
        return []

    def loop_header(self, st, reverse):
        c = st.counter
        if not reverse:
            inc = f"++{c.name}" if st.step == 1 else f"{c.name} += {st.step}"
            return [f"for ({c.type} {c.name} = {st.start}; {c.name} < {st.end}; {inc}) {{"]
        trip = f"ad_trip{st.line}"
        lines = [f"int {trip} = max(0, (int({st.end}) - int({st.start}) + {st.step - 1}) / {st.step});"]
        lines.append(f"for (int {c.name} = int({st.start}) + ({trip} - 1) * {st.step}; {c.name} >= int({st.start}); "
                     f"{c.name} -= {st.step}) {{")
        return lines

    def rev_for(self, st, reads, ind):
        pad = "    " * ind
        body_reads = set()
        rev = self.rev_block(st.body, body_reads, ind + 1)
        if not rev:
            return []
        self.reversed_loops.add(st)
        skip = set(st.accum) | {v for v, _ in st.carried}
        taped = [v for v, t in st.carried if t]
        live = set(body_reads) | set(taped)
        fwd, live_in = self.fwd_block(st.body, live, ind + 1, skip=skip, recompute=True)
        reverse = bool(st.carried)
        lines = [pad + self.comment(st.line)]
        lines += [pad + h for h in self.loop_header(st, reverse)]
        inner = "    " * (ind + 1)
        for v in taped:
            lines.append(inner + f"{v.name} = ad_tape_{v.name}[({st.counter.name} - {st.start}) / {st.step}];")
        lines += [inner + d for d in self.adj_decls(st.body)]
        if fwd:
            lines.append(inner + "// recompute this iteration's forward values")
        lines += fwd
        lines += rev
        lines.append(pad + "}")
        local = self.defined_in(st.body) | {st.counter}
        reads |= (body_reads | live_in) - local
        reads |= st.reads
        reads |= set(taped)
        return lines

    def defined_in(self, stmts):
        out = set()
        for s in stmts:
            if isinstance(s, (IRAssign, IRCall, IRDeclare)) and getattr(s, "decl", True):
                out.add(s.ver)
            elif isinstance(s, IRIf):
                out |= self.defined_in(s.then) | self.defined_in(s.other)
            elif isinstance(s, IRFor):
                out |= self.defined_in(s.body) | {s.counter}
        return out

    # -- forward sweep with dead-code elimination against what the reverse sweep reads

    def fwd_block(self, stmts, live, ind, skip=(), recompute=False, top=False):
        live = set(live)
        chunks = []
        for st in reversed(stmts):
            lines, live = self.fwd_stmt(st, live, ind, skip, recompute, top)
            chunks.append(lines)
        out = []
        for c in reversed(chunks):
            out += c
        return out, live

    def _keep(self, st, live):
        return (not self.opt.fuse) or st.ver in live

    def fwd_stmt(self, st, live, ind, skip, recompute, top):
        pad = "    " * ind
        if isinstance(st, IRGuard):
            return [pad + self.comment(st.line), pad + f"if ({st.cond}) return;"], live | st.reads
        if isinstance(st, IROutput):
            return [], live
        if isinstance(st, (IRAssign, IRCall, IRDeclare)):
            if not self._keep(st, live):
                return [], live
            if isinstance(st, IRDeclare):
                return [pad + f"{st.ver.type} {st.ver.name};"], live - {st.ver}
            new_live = set(live)
            if getattr(st, "decl", True):  # a join copy (decl=False) keeps its IRDeclare live
                new_live.discard(st.ver)
            new_live |= st.reads
            return [pad + f for f in st.fwd], new_live
        if isinstance(st, IRAccum):
            if st.ver in skip or not self._keep(st, live):
                return [], live
            return [pad + f for f in st.fwd], live | st.reads
        if isinstance(st, IRBack):
            if st.ver in skip or not self._keep(st, live):
                return [], live
            return [pad + f"{st.ver.name} = {st.src.name};"], live | {st.src}
        if isinstance(st, IRIf):
            t, l1 = self.fwd_block(st.then, live, ind + 1, skip, recompute)
            o, l2 = self.fwd_block(st.other, live, ind + 1, skip, recompute)
            if not t and not o:
                return [], live
            lines = [pad + f"if ({st.cond.name}) {{"] + t
            if o:
                lines += [pad + "} else {"] + o
            return lines + [pad + "}"], l1 | l2 | {st.cond}
        if isinstance(st, IRFor):
            return self.fwd_for(st, live, ind, skip, recompute, top)
        raise TypeError(st)

    def fwd_for(self, st, live, ind, skip, recompute, top):
        pad = "    " * ind
        loop_defs = set(st.accum) | {v for v, _ in st.carried}
        reversed_ = st in self.reversed_loops
        taped = [v for v, t in st.carried if t] if reversed_ else []
        needed = (loop_defs & live) - set(skip)
        keep = bool(needed) or bool(taped) or not self.opt.fuse
        if not keep:
            if not recompute and reversed_:
                self.fused.append(st.line)
            return [], live
        body_live = set(needed) | set(taped)
        while True:
            _, live_in = self.fwd_block(st.body, body_live, ind + 1, skip)
            grow = (live_in & loop_defs) - body_live
            if not grow:
                break
            body_live |= grow
        body, live_in = self.fwd_block(st.body, body_live, ind + 1, skip)
        lines = [pad + self.comment(st.line)]
        for v in taped:
            lines.append(pad + f"{v.type} ad_tape_{v.name}[{st.trip}];")
        lines += [pad + h for h in self.loop_header(st, False)]
        for v in taped:
            lines.append(pad + f"    ad_tape_{v.name}[({st.counter.name} - {st.start}) / {st.step}] = {v.name};")
        lines += body + [pad + "}"]
        local = self.defined_in(st.body) | {st.counter}
        return lines, live | (live_in - local) | st.reads | body_live

    # -- a whole function

    def function_body(self, ir, ind=1, skip_adj=()):
        reads = set()
        rev = self.rev_block(ir, reads, ind)
        fwd, _ = self.fwd_block(ir, reads, ind, top=True)
        pad = "    " * ind
        lines = [pad + "// forward sweep (primal values the reverse sweep reads)"] + fwd
        lines += [pad + "// reverse sweep"] + [pad + d for d in self.adj_decls(ir, skip=skip_adj)] + rev
        return _dedupe_comments(lines)


def _dedupe_comments(lines):
    """Drop a '// from ...' comment that repeats the previous one in the same block."""
    out, last = [], None
    for ln in lines:
        s = ln.strip()
        if s.startswith("// from "):
            if s == last:
                continue
            last = s
        elif s.endswith("{") or s.startswith("}"):
            last = None
        out.append(ln)
    return out
