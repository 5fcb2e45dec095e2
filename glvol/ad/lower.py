"""Lowering of one function of a parsed kernel to the versioned IR of :mod:`glvol.ad.ir`.

Every assignment makes a new *version* of its variable (``y``, ``y_1``, ...), so each
value the reverse sweep needs still exists when the reverse sweep runs (straight-line
code needs no tape). Calls of helpers and of ``texture()`` are hoisted into statements of
their own. Loops are the exception, classified per variable written in the body and
declared outside it (thesis 5.4, "TBR set"):

accumulator
    only updated by ``v += e`` / ``v -= e`` and never read in the body otherwise. Updated
    in place; its adjoint is the same in every iteration, so the reverse loop needs no
    tape: it recomputes each iteration's forward values and runs the iteration's adjoint.
carried, not upward-exposed
    assigned before it is read in every iteration: the reverse loop runs backwards and
    seeds only the last iteration with the adjoint of the final value.
carried, upward-exposed
    the iteration reads the previous iteration's value (``p += step``). Taped into a
    local array when the trip count is a compile-time constant <= ``max_tape``,
    rejected otherwise.
"""
from __future__ import annotations

import copy

import sympy as sp

from . import syntax as S
from .expressions import ExpressionLowerer
from .intrinsics import NON_DIFFERENTIABLE_CALLS, TEXTURE_CALLS
from .ir import IRAccum, IRAssign, IRBack, IRCall, IRDeclare, IRFor, IRGuard, IRIf, IROutput, Ver, VerRef
from .types import BASE, FLOAT_SHAPES, MAT_N, SWIZZLE, VEC_OF, comp_suffix, is_float, ncomp


class Lowerer(ExpressionLowerer):
    """Lower one function of a kernel to IR (main, or a helper that gets a bwd_<name>)."""

    def __init__(self, kernel: S.Kernel, fn: S.Function, diff: tuple, outputs: tuple, options, fn_reads_diff: dict,
                 taken: set):
        super().__init__(kernel)
        self.fn = fn
        self.diff = diff
        self.outputs = outputs
        self.opt = options
        self.fn_reads_diff = fn_reads_diff
        self.is_main = fn.name == "main"
        self.user_locals = {st.name for st in S.walk_statements(fn.body) if isinstance(st, S.Decl)}
        self.taken = set(taken) - self.user_locals
        self.order = 0
        self.symtab = {}  # sympy symbol -> (Ver, component)
        for u in kernel.uniforms.values():
            self.globals[u.name] = self._ver(u.name, u.type, u.name in diff, fixed=True)
        self.params = []
        if not self.is_main:
            for qual, type_, name in fn.params:
                if qual in ("out", "inout"):
                    raise kernel.error(fn.line, f"{qual} parameter '{name}' of {fn.name}: out/inout parameters are "
                                                "outside the subset; return the value instead")
                v = self._ver(name, type_, is_float(type_), fixed=True)
                self.scopes[0][name] = v
                self.params.append(v)
        self.varied_names = self._varied_names()
        self.wrote_output = False

    # -- names and versions

    def _fresh(self, base):
        if base not in self.taken:
            self.taken.add(base)
            return base
        i = 1
        while f"{base}_{i}" in self.taken or f"{base}_{i}" in self.user_locals:
            i += 1
        self.taken.add(f"{base}_{i}")
        return f"{base}_{i}"

    def _ver(self, name, type_, varied, fixed=False):
        name = name if fixed else self._fresh(name)
        if fixed:
            self.taken.add(name)
        self.order += 1
        v = Ver(name, type_, bool(varied), self.order)
        if is_float(type_):
            v.syms = [sp.Symbol(name + comp_suffix(type_, k), real=True) for k in range(ncomp(type_))]
            for k, s in enumerate(v.syms):
                self.symtab[s] = (v, k)
        return v

    # -- name-level activity (flow-insensitive, conservative)

    def _varied_names(self):
        varied = {n for n in self.diff}
        if not self.is_main:
            varied |= {p.name for p in self.params if is_float(p.type)}
        changed = True
        while changed:
            changed = False
            for s in S.walk_statements(self.fn.body):
                a = S.as_assignment(s)
                if a and a[0] and a[0] not in varied and a[2] is not None and self._expr_varied(a[2], varied):
                    varied.add(a[0])
                    changed = True
        return varied

    def _expr_varied(self, e, varied):
        if isinstance(e, VerRef):
            return e.ver.varied
        if isinstance(e, S.Name):
            return e.id in varied
        if isinstance(e, S.Call) and not e.ctor and self.fn_reads_diff.get(e.fn):
            return True
        if isinstance(e, S.Call) and e.fn in NON_DIFFERENTIABLE_CALLS:
            return False
        return any(self._expr_varied(c, varied) for c in vars(e).values() if isinstance(c, S.Node)) or any(
            self._expr_varied(a, varied) for c in vars(e).values() if isinstance(c, list) for a in c
            if isinstance(a, S.Node))

    # -- hoisting of calls (user functions, texture) into their own statements

    def hoist(self, e, out):
        if isinstance(e, S.Call) and not e.ctor and (e.fn in self.k.functions or e.fn in TEXTURE_CALLS):
            args = [self.hoist(a, out) for a in e.args]
            if e.fn == "texture":
                return self._hoist_texture(e, args, out)
            fn = self.k.functions[e.fn]
            if fn.name == "main":
                raise self.k.error(e.line, "main() cannot be called")
            if len(args) != len(fn.params):
                raise self.k.error(e.line, f"{fn.name} takes {len(fn.params)} arguments, got {len(args)}")
            call_args, reads = [], set()
            varied = bool(self.fn_reads_diff.get(fn.name))
            for a, (_, ptype, pname) in zip(args, fn.params):
                ta = self.typeof(a)
                if is_float(ptype):
                    v = self._as_ver(a, ptype, out)
                    varied |= v.varied
                    reads.add(v)
                    call_args.append((v, v.name))
                else:
                    call_args.append((None, self.text(a, reads)))
            if fn.ret == "void":
                raise self.k.error(e.line, f"{fn.name}() returns void; helper functions must return a value")
            ver = self._ver(f"ad_{fn.name}", fn.ret, varied)
            fwd = [f"{fn.ret} {ver.name} = {fn.name}({', '.join(t for _, t in call_args)});"]
            out.append(IRCall(ver, fn.name, call_args, fwd, reads, e.line))
            return VerRef(e.line, ver)
        if isinstance(e, S.Call) and not e.ctor and e.fn in NON_DIFFERENTIABLE_CALLS:
            reads = set()
            t = self.typeof(e)
            txt = self.text(e, reads)
            if is_float(t):
                ver = self._ver("ad_fetch", t, False)
                out.append(IRAssign(ver, list(ver.syms), [f"{t} {ver.name} = {txt};"], reads, e.line))
                return VerRef(e.line, ver)
            return e
        if isinstance(e, S.Node) and not isinstance(e, VerRef):
            e = copy.copy(e)
            for key, val in list(vars(e).items()):
                if isinstance(val, S.Node):
                    setattr(e, key, self.hoist(val, out))
                elif isinstance(val, list):
                    setattr(e, key, [self.hoist(v, out) if isinstance(v, S.Node) else v for v in val])
        return e

    def _hoist_texture(self, e, args, out):
        if len(args) != 2 or not isinstance(args[0], S.Name) or self.k.uniforms.get(args[0].id, None) is None \
                or self.k.uniforms[args[0].id].type != "sampler3D":
            raise self.k.error(e.line, "texture() is supported as texture(<sampler3D uniform>, vec3)")
        if self.typeof(args[1]) != "vec3":
            raise self.k.error(e.line, "texture() coordinates must be a vec3 (normalized texture coordinates)")
        p = self._as_ver(args[1], "vec3", out)
        ver = self._ver("ad_sample", "vec4", p.varied)
        fwd = [f"vec4 {ver.name} = texture({args[0].id}, {p.name});"]
        out.append(IRCall(ver, "texture", [(None, args[0].id), (p, p.name)], fwd, {p}, e.line, sampler=args[0].id))
        return VerRef(e.line, ver)

    def _as_ver(self, a, type_, out):
        if isinstance(a, VerRef):
            return a.ver
        if isinstance(a, S.Name) and self.lookup(a.id) is not None and self.lookup(a.id).type == type_:
            return self.lookup(a.id)
        ta = self.typeof(a)
        if ta != type_ and not (type_ == "float" and ta in ("int", "uint")):
            raise self.k.error(a.line, f"argument of type {ta} where {type_} is expected")
        reads = set()
        txt = self.text(a, reads)
        comps = self.sym(a)
        ver = self._ver("ad_arg", type_, self._comps_varied(comps))
        out.append(IRAssign(ver, comps, [f"{type_} {ver.name} = {txt};"], reads, a.line))
        return ver

    def _comps_varied(self, comps):
        for c in comps:
            for s in c.free_symbols:
                if s in self.symtab and self.symtab[s][0].varied:
                    return True
        return False

    # -- statements

    def lower_block(self, stmts, out, top=False):
        self.scopes.append({})
        for i, s in enumerate(stmts):
            self.lower_stmt(s, out, top, last=(i == len(stmts) - 1))
        self.scopes.pop()

    def lower_stmt(self, s, out, top=False, last=False):
        k = self.k
        if isinstance(s, S.Block):
            self.lower_block(s.body, out)
            return
        if isinstance(s, S.Return):
            if self.is_main:
                raise k.error(s.line, "return in main() is supported only as a guard 'if (<condition>) return;' "
                                      "at the top of main, before any output is written")
            if not (top and last) or s.value is None:
                raise k.error(s.line, f"{self.fn.name}(): the only return must be the last statement, with a value "
                                      "(the adjoint function needs a single exit)")
            value = self.hoist(s.value, out)
            t = self.typeof(value)
            reads = set()
            txt = self.text(value, reads)
            ret = self.fn.ret
            comps = self.sym(value) if is_float(ret) else None
            if comps is not None and len(comps) == 1 and ncomp(ret) > 1:
                comps = comps * ncomp(ret)
            ver = self._ver("ad_ret", ret, comps is not None and self._comps_varied(comps), fixed=True)
            out.append(IRAssign(ver, comps, [f"{ret} {ver.name} = {txt};"], reads, s.line))
            self.ret_ver = ver
            return
        if isinstance(s, S.If):
            self.lower_if(s, out, top)
            return
        if isinstance(s, S.For):
            self.lower_for(s, out)
            return
        if isinstance(s, S.ExprStmt) and not isinstance(s.expr, S.IncDec):
            raise k.error(s.line, "an expression statement without an assignment has no effect the adjoint can use")
        if isinstance(s, S.Decl):
            if s.type not in FLOAT_SHAPES and s.type not in BASE:
                raise k.error(s.line, f"local variables of type {s.type} are outside the subset")
            if self.lookup(s.name) is not None and s.name in self.scopes[-1]:
                raise k.error(s.line, f"'{s.name}' is declared twice in one scope")
            if s.name.startswith(("ad_", "d_")):
                raise k.error(s.line, f"'{s.name}': names starting with 'ad_' or 'd_' are reserved for the adjoint")
            if s.init is None:
                ver = self._ver(s.name, s.type, False)
                self.scopes[-1][s.name] = ver
                out.append(IRDeclare(ver, s.line))
                return
            value = self.hoist(s.init, out)
            self._assign_whole(s.name, s.type, value, out, s.line, declare=True)
            return
        a = S.as_assignment(s)
        name, op, value, target = a
        self._lower_assign(name, op, value, target, out, s.line)

    def _assign_whole(self, name, type_, value, out, line, declare=False):
        reads = set()
        txt = self.text(value, reads)
        tv = self.typeof(value)
        comps = None
        if is_float(type_):
            comps = self.sym(value)
            if len(comps) == 1 and ncomp(type_) > 1:
                comps = comps * ncomp(type_)
            if len(comps) != ncomp(type_):
                raise self.k.error(line, f"cannot assign a {tv} to a {type_}")
        varied = comps is not None and self._comps_varied(comps) or (
            not is_float(type_) and self._expr_varied(value, self.varied_names))
        ver = self._ver(name, type_, varied)
        if declare:
            self.scopes[-1][name] = ver
        else:
            self.bind(name, ver)
        out.append(IRAssign(ver, comps, [f"{type_} {ver.name} = {txt};"], reads, line))
        return ver

    def _lower_assign(self, name, op, value, target, out, line):
        k = self.k
        if name is None:
            raise k.error(line, "assignment target must be a variable, a component of one, or an output element")
        if name in self.arrays:
            self._lower_output(name, op, value, target, out, line)
            return
        cur = self.lookup(name)
        if cur is None:
            raise k.error(line, f"assignment to unknown variable '{name}'")
        if name in self.globals and self.globals[name] is cur:
            raise k.error(line, f"assignment to uniform '{name}'")
        if op not in ("=", "+=", "-=", "*=", "/="):
            if is_float(cur.type):
                raise k.error(line, f"'{op}' on a float value is outside the subset")
        value = self.hoist(value, out)
        whole = isinstance(target, S.Name) or target is None
        if cur.accumulating:
            if op not in ("+=", "-="):
                raise k.error(line, f"internal: accumulator '{name}' assigned with '{op}'")
            reads = set()
            txt = self.text(value, reads)
            delta = self.sym(value) if is_float(cur.type) else None
            tgt_txt = cur.name if whole else self._component_target_text(target, cur, reads)
            if delta is not None:
                delta = self._place(cur, target, delta, line, fill=sp.Integer(0))
                if op == "-=":
                    delta = [-d for d in delta]
            reads.add(cur)
            out.append(IRAccum(cur, delta, [f"{tgt_txt} {op} {txt};"], reads, line))
            return
        if whole:
            if op == "=":
                self._assign_whole(name, cur.type, value, out, line)
            else:
                combined = S.Bin(line, op[0], VerRef(line, cur), value)
                self._assign_whole(name, cur.type, combined, out, line)
            return
        # component assignment: copy, then update the component(s)
        reads = {cur}
        txt = self.text(value, reads)
        comps = None
        if is_float(cur.type):
            new = self.sym(value)
            old_part = self._select(cur, target, line)
            if op != "=":
                new = self._bin(op[0], old_part, "float", new if len(new) == len(old_part) else new * len(old_part),
                                "float", line)
            comps = self._place(cur, target, new, line, fill=None)
        varied = comps is not None and self._comps_varied(comps) or cur.varied or self._expr_varied(value,
                                                                                                self.varied_names)
        ver = self._ver(name, cur.type, varied)
        tgt_txt = self._component_target_text(target, ver, reads)
        fwd = [f"{cur.type} {ver.name} = {cur.name};", f"{tgt_txt} {op} {txt};"]
        self.bind(name, ver)
        out.append(IRAssign(ver, comps, fwd, reads, line))

    def _component_indices(self, cur, target, line):
        """Flat component indices written by a component target (p.x, p.xy, p[1], m[2], m[1][0])."""
        path = []
        t = target
        while isinstance(t, (S.Member, S.Index)):
            path.append(t)
            t = t.a
        path.reverse()
        idx = list(range(ncomp(cur.type)))
        shape = cur.type
        for p in path:
            if isinstance(p, S.Member):
                if shape in MAT_N:
                    raise self.k.error(line, "swizzle of a matrix")
                idx = [idx[SWIZZLE[c]] for c in p.field]
                shape = VEC_OF[BASE[shape][0]][len(idx)]
            else:
                i = self.const_int(p.i)
                if i is None:
                    raise self.k.error(line, "component indices of assignments must be constant")
                if shape in MAT_N:
                    n = MAT_N[shape]
                    idx = idx[i * n:(i + 1) * n]
                    shape = VEC_OF["float"][n]
                else:
                    idx = [idx[i]]
                    shape = VEC_OF[BASE[shape][0]][1]
        return idx

    def _select(self, cur, target, line):
        return [cur.syms[i] for i in self._component_indices(cur, target, line)]

    def _place(self, cur, target, new, line, fill):
        if target is None or isinstance(target, S.Name):
            return new if len(new) == ncomp(cur.type) else new * ncomp(cur.type)
        idx = self._component_indices(cur, target, line)
        if len(new) == 1 and len(idx) > 1:
            new = new * len(idx)
        comps = list(cur.syms) if fill is None else [fill] * ncomp(cur.type)
        for i, v in zip(idx, new):
            comps[i] = v
        return comps

    def _component_target_text(self, target, ver, reads):
        base = target
        while isinstance(base.a, (S.Member, S.Index)):
            base = base.a
        saved = base.a
        base.a = VerRef(target.line, ver)
        txt = self.text(target, reads)
        base.a = saved
        return txt

    def _lower_output(self, array, op, value, target, out, line):
        if array not in self.outputs:
            raise self.k.error(line, f"write to buffer array '{array}': only the arrays named by '// ad: output' "
                                     "may be written")
        if not self.is_main:
            raise self.k.error(line, "outputs may be written only in main()")
        if not isinstance(target, S.Index) or not isinstance(target.a, S.Name):
            raise self.k.error(line, f"write '{array}[index] = value'")
        if op not in ("=", "+="):
            raise self.k.error(line, f"outputs are written with = or +=, not {op}")
        reads = set()
        idx_expr = self.hoist(target.i, out)
        index = self.text(idx_expr, reads)
        value = self.hoist(value, out)
        comps = self.sym(value)
        if len(comps) != 1:
            raise self.k.error(line, "output elements are floats")
        self.wrote_output = True
        out.append(IROutput(array, index, comps, reads, line))

    def lower_if(self, s, out, top):
        k = self.k
        if len(s.then) == 1 and isinstance(s.then[0], S.Return) and not s.other and self.is_main:
            if not top or self.wrote_output:
                raise k.error(s.line, "a guard 'if (...) return;' must be at the top level of main, before any "
                                      "output is written")
            reads = set()
            cond = self.hoist(s.cond, out)
            out.append(IRGuard(self.text(cond, reads), reads, s.line))
            return
        cond = self.hoist(s.cond, out)
        if self.typeof(cond) != "bool":
            raise k.error(s.line, "if condition must be a bool")
        reads = set()
        txt = self.text(cond, reads)
        cver = self._ver("ad_cond", "bool", False)
        out.append(IRAssign(cver, None, [f"bool {cver.name} = {txt};"], reads, s.line))
        before = [dict(sc) for sc in self.scopes]
        then_ir, other_ir = [], []
        self.lower_block(s.then, then_ir)
        after_then = [dict(sc) for sc in self.scopes]
        self.scopes = [dict(sc) for sc in before]
        self.lower_block(s.other or [], other_ir)
        after_other = [dict(sc) for sc in self.scopes]
        self.scopes = [dict(sc) for sc in before]
        joins = []
        for depth, scope in enumerate(before):
            for name, v0 in scope.items():
                v1, v2 = after_then[depth][name], after_other[depth][name]
                if v1 is v0 and v2 is v0:
                    continue
                j = self._ver(name, v0.type, v0.varied or v1.varied or v2.varied)
                joins.append(j)
                out.append(IRDeclare(j, s.line))
                for branch, src in ((then_ir, v1), (other_ir, v2)):
                    branch.append(IRAssign(j, list(src.syms) if is_float(j.type) else None,
                                           [f"{j.name} = {src.name};"], {src}, s.line, decl=False))
                self.scopes[depth][name] = j
        out.append(IRIf(cver, then_ir, other_ir, s.line, {cver}))

    def lower_for(self, s, out):
        k = self.k
        init, cond, upd = s.init, s.cond, s.update
        if not isinstance(init, S.Decl) or init.type != "int" or init.init is None:
            raise k.error(s.line, "for loops need an int counter declared in the loop: for (int i = a; i < b; ++i)")
        cname = init.name
        if not (isinstance(cond, S.Bin) and cond.op in ("<", "<=") and isinstance(cond.a, S.Name)
                and cond.a.id == cname):
            raise k.error(s.line, f"the loop condition must be '{cname} < bound' or '{cname} <= bound'")
        step = None
        if isinstance(upd, S.IncDec) and upd.op == "++" and isinstance(upd.a, S.Name) and upd.a.id == cname:
            step = 1
        elif isinstance(upd, S.Assign) and upd.op == "+=" and isinstance(upd.target, S.Name) \
                and upd.target.id == cname:
            step = self.const_int(upd.value)
        if not step or step <= 0:
            raise k.error(s.line, f"the loop update must be {cname}++, ++{cname} or {cname} += <positive constant>")
        for bound in (init.init, cond.b):
            used = S.names_in(bound)
            bad = sorted(n for n in used if n in self.varied_names)
            if bad:
                raise k.error(s.line, f"loop bounds depend on the differentiable value(s) {bad}; bounds must come "
                                      "from uniforms that are not differentiated, or constants")
            if any(isinstance(n, S.Call) and n.fn in self.k.functions for n in [bound]):
                raise k.error(s.line, "loop bounds must not call functions")
        for st in S.walk_statements(s.body):
            a = S.as_assignment(st)
            if a and a[0] == cname:
                raise k.error(st.line, f"the loop counter '{cname}' is assigned in the loop body")
        # classify variables written in the body and declared outside it
        declared_inside = {st.name for st in S.walk_statements(s.body) if isinstance(st, S.Decl)}
        written = []
        for st in S.walk_statements(s.body):
            a = S.as_assignment(st)
            if a and a[0] and a[0] not in declared_inside and a[0] not in self.arrays and a[0] not in written:
                written.append(a[0])
        accum, carried = [], []
        for name in written:
            ver = self.lookup(name)
            if ver is None:
                raise k.error(s.line, f"assignment to unknown variable '{name}' in the loop")
            if ver.accumulating or self._is_accumulator(name, s.body):
                accum.append(name)
            else:
                carried.append((name, self._upward_exposed(name, s.body)))
        reads = set()
        start_txt = self.text(init.init, reads)
        end_expr = cond.b if cond.op == "<" else S.Bin(s.line, "+", cond.b, S.Num(s.line, "1", "int"))
        end_txt = self.text(end_expr, reads)
        start_v, end_v = self.const_int(init.init), self.const_int(end_expr)
        trip = None
        if start_v is not None and end_v is not None:
            trip = max(0, (end_v - start_v + step - 1) // step)
        # entry copies
        acc_vers, car_vers = [], []
        for name in accum:
            cur = self.lookup(name)
            if cur.accumulating:
                acc_vers.append(cur)
                continue
            v = self._ver(name, cur.type, cur.varied or name in self.varied_names)
            v.accumulating = True
            out.append(IRAssign(v, list(cur.syms) if is_float(cur.type) else None, [f"{cur.type} {v.name} = {cur.name};"],
                                {cur}, s.line))
            self.bind(name, v)
            acc_vers.append(v)
        for name, exposed in carried:
            cur = self.lookup(name)
            if exposed and (trip is None or trip > self.opt.max_tape):
                why = ("its trip count is not a compile-time constant" if trip is None
                       else f"its trip count {trip} exceeds max_tape={self.opt.max_tape}")
                raise k.error(s.line, f"loop carries '{name}' from one iteration to the next (the iteration reads the "
                                      f"value the previous one wrote: TBR set not empty) and {why}, so it cannot be "
                                      f"taped; write '{name}' as a function of the counter '{cname}' (e.g. "
                                      f"p = p0 + float({cname}) * step), or give the loop constant bounds")
            v = self._ver(name, cur.type, cur.varied or name in self.varied_names)
            out.append(IRAssign(v, list(cur.syms) if is_float(cur.type) else None, [f"{cur.type} {v.name} = {cur.name};"],
                                {cur}, s.line))
            self.bind(name, v)
            car_vers.append((v, exposed))
        counter = self._ver(cname, init.type, False)
        self.scopes.append({cname: counter})
        body = []
        self.lower_block(s.body, body)
        for (name, _), (v, _) in zip(carried, car_vers):
            last = self.lookup(name)
            if last is not v:
                body.append(IRBack(v, last, s.line))
            self.bind(name, v)
        self.scopes.pop()
        header = k.source_line(s.line)
        out.append(IRFor(counter, start_txt, end_txt, step, body, acc_vers, car_vers, trip, start_v, reads, s.line,
                         header))

    def _is_accumulator(self, name, body):
        updates = 0
        for st in S.walk_statements(body):
            a = S.as_assignment(st)
            if a and a[0] == name:
                if a[1] not in ("+=", "-="):
                    return False
                if name in S.names_in(a[2]):
                    return False
                t = a[3]
                if t is not None and not isinstance(t, S.Name) and name in S.names_in(
                        [x.i for x in self._index_nodes(t)]):
                    return False
                updates += 1
            elif name in S.names_in(self._reads_of(st)):
                return False
        return updates > 0

    def _index_nodes(self, t):
        out = []
        while isinstance(t, (S.Member, S.Index)):
            if isinstance(t, S.Index):
                out.append(t)
            t = t.a
        return out

    def _reads_of(self, st):
        """The expressions a statement reads, without nested statements (those are walked separately)."""
        if isinstance(st, S.Decl):
            return [st.init] if st.init is not None else []
        if isinstance(st, S.Assign):
            return [st.value] + [x.i for x in self._index_nodes(st.target)]
        if isinstance(st, S.If):
            return [st.cond]
        if isinstance(st, S.For):
            return [st.cond]
        if isinstance(st, S.Return):
            return [st.value] if st.value is not None else []
        if isinstance(st, S.ExprStmt):
            return [st.expr]
        return []

    def _upward_exposed(self, name, body):
        for st in body:
            if isinstance(st, S.Assign) and isinstance(st.target, S.Name) and st.target.id == name and st.op == "=":
                return name in S.names_in(st.value)
            if name in S.names_in(st):
                return True
        return True

    def lower(self):
        out = []
        self.ret_ver = None
        self.lower_block(self.fn.body, out, top=True)
        if not self.is_main and self.ret_ver is None:
            raise self.k.error(self.fn.line, f"{self.fn.name}() must end with 'return <value>;'")
        return out
