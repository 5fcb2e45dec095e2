"""What an expression of the glvol.ad subset means, read in the scopes of the function being lowered.

Three readings of one expression tree: its GLSL type (:meth:`ExpressionLowerer.typeof`), its GLSL
text with every variable replaced by its current version (:meth:`ExpressionLowerer.text`, the
forward code) and its sympy components (:meth:`ExpressionLowerer.sym`, what is differentiated).
Values that are not differentiated (integer expressions, buffer reads) enter sympy as *atoms*:
symbols named by their GLSL text, with the versions they read kept in ``atom_reads``.
"""
from __future__ import annotations

import sympy as sp

from . import syntax as S
from .intrinsics import COMPONENTWISE, REJECTED_CALLS
from .ir import VerRef
from .types import BASE, BUILTINS, MAT_N, SWIZZLE, VEC_OF, comp_suffix, is_float, ncomp

#: GLSL binary operator precedence (higher binds tighter); unary operators are 12, postfix 13, atoms 14.
PREC = {"||": 1, "^^": 2, "&&": 3, "|": 4, "^": 5, "&": 6, "==": 7, "!=": 7, "<": 8, ">": 8, "<=": 8, ">=": 8,
        "<<": 9, ">>": 9, "+": 10, "-": 10, "*": 11, "/": 11, "%": 11}


class ExpressionLowerer:
    """Type, GLSL text and sympy components of expressions in the scope chain of one function.

    Parameters
    ----------
    kernel : glvol.ad.syntax.Kernel
        The parsed kernel: its uniforms, constants, defines, buffers and functions.
    """

    def __init__(self, kernel: S.Kernel):
        self.k = kernel
        self.arrays = {m[1]: (b, m[0]) for b in kernel.buffers for m in b.members}  # member -> (block, type)
        self.globals = {}  # uniform name -> its Ver
        self.scopes = [{}]  # innermost last: variable name -> its current Ver
        self.atom_reads = {}  # atom symbol -> the versions its text reads

    # -- scopes

    def lookup(self, name):
        """The current version of variable ``name`` (innermost scope first, then the uniforms), or None."""
        for scope in reversed(self.scopes):
            if name in scope:
                return scope[name]
        return self.globals.get(name)

    def bind(self, name, ver):
        """Make ``ver`` the current version of ``name`` in the scope that declares it (else the innermost)."""
        for scope in reversed(self.scopes):
            if name in scope:
                scope[name] = ver
                return
        self.scopes[-1][name] = ver

    # -- typing

    def typeof(self, e):
        """The GLSL type of expression ``e`` (``"array"`` for a buffer array); ADError outside the subset."""
        k = self.k
        if isinstance(e, S.Num):
            return e.kind
        if isinstance(e, VerRef):
            return e.ver.type
        if isinstance(e, S.Name):
            v = self.lookup(e.id)
            if v is not None:
                return v.type
            if e.id in k.consts:
                return k.consts[e.id].type
            if e.id in k.defines:
                val = k.defines[e.id]
                if any(c in val for c in ".eE") and not val.lower().startswith("0x"):
                    return "float"
                return "uint" if val.endswith(("u", "U")) else ("bool" if val in ("true", "false") else "int")
            if e.id in BUILTINS:
                return BUILTINS[e.id]
            if e.id in self.arrays:
                return "array"
            raise k.error(e.line, f"unknown identifier '{e.id}'")
        if isinstance(e, S.Bin):
            if e.op in ("<", ">", "<=", ">=", "==", "!=", "&&", "||", "^^"):
                return "bool"
            ta, tb = self.typeof(e.a), self.typeof(e.b)
            if ta == tb:
                return ta
            if ta in MAT_N and tb in MAT_N:
                raise k.error(e.line, f"{ta} {e.op} {tb}: mixed matrix sizes")
            if e.op == "*" and ta in MAT_N and BASE.get(tb, ("", 0))[1] > 1:
                return tb
            if e.op == "*" and tb in MAT_N and BASE.get(ta, ("", 0))[1] > 1:
                return ta
            na, nb = ncomp(ta), ncomp(tb)
            bases = {BASE.get(ta, (ta,))[0], BASE.get(tb, (tb,))[0]}
            base = "float" if "float" in bases else ("uint" if "uint" in bases else "int")
            if ta in MAT_N:
                return ta
            if tb in MAT_N:
                return tb
            return VEC_OF[base][max(na, nb)]
        if isinstance(e, S.Un):
            return "bool" if e.op == "!" else self.typeof(e.a)
        if isinstance(e, S.Member):
            ta = self.typeof(e.a)
            if ta not in BASE or ta in MAT_N or BASE[ta][1] == 1 and ta not in ("float", "int", "uint", "bool"):
                raise k.error(e.line, f"'.{e.field}' on a value of type {ta}")
            if any(c not in SWIZZLE for c in e.field) or len(e.field) > 4:
                raise k.error(e.line, f"'.{e.field}' is not a swizzle (.length() and fields are outside the subset)")
            if max(SWIZZLE[c] for c in e.field) >= BASE[ta][1]:
                raise k.error(e.line, f"swizzle '.{e.field}' out of range for {ta}")
            return VEC_OF[BASE[ta][0]][len(e.field)]
        if isinstance(e, S.Index):
            ta = self.typeof(e.a)
            if ta == "array":
                return self.arrays[e.a.id][1]
            if ta in MAT_N:
                return VEC_OF["float"][MAT_N[ta]]
            if ta in BASE and BASE[ta][1] > 1:
                return VEC_OF[BASE[ta][0]][1]
            raise k.error(e.line, f"indexing a value of type {ta}")
        if isinstance(e, S.Call):
            return self._call_type(e)
        raise k.error(e.line, f"unsupported expression {type(e).__name__}")

    def _call_type(self, e):
        if e.ctor:
            return e.fn
        if e.fn in self.k.functions:
            return self.k.functions[e.fn].ret
        types = [self.typeof(a) for a in e.args]
        if e.fn in ("texture", "texelFetch"):
            return "vec4"
        if e.fn == "textureSize":
            return "ivec3"
        if e.fn in ("dot", "length", "distance"):
            return "float"
        if e.fn == "cross":
            return "vec3"
        if e.fn in ("normalize", "transpose"):
            return types[0]
        if e.fn in COMPONENTWISE or e.fn == "atan":
            if e.fn in ("step",):
                return types[-1]
            best = max(types, key=ncomp)
            if BASE.get(best, ("",))[0] != "float" and any(is_float(t) for t in types):
                best = VEC_OF["float"][ncomp(best)]
            return best
        if e.fn in ("floatBitsToInt",):
            return "int"
        if e.fn in ("floatBitsToUint",):
            return "uint"
        if e.fn in ("uintBitsToFloat", "intBitsToFloat"):
            return "float"
        if e.fn in REJECTED_CALLS:
            raise self.k.error(e.line, f"{e.fn}(): {REJECTED_CALLS[e.fn]}")
        raise self.k.error(e.line, f"call of '{e.fn}': not a function of this kernel nor an intrinsic of the subset")

    # -- GLSL text of passive expressions (and forward code), with versions substituted

    def text(self, e, reads):
        """The GLSL text of ``e`` with variables replaced by their versions; adds the versions read to ``reads``."""
        return self._text(e, reads)[0]

    def _text(self, e, reads):
        if isinstance(e, S.Num):
            return e.text, 14
        if isinstance(e, VerRef):
            reads.add(e.ver)
            return e.ver.name, 14
        if isinstance(e, S.Name):
            v = self.lookup(e.id)
            if v is not None:
                reads.add(v)
                return v.name, 14
            return e.id, 14
        if isinstance(e, S.Bin):
            p = PREC[e.op]
            a, pa = self._text(e.a, reads)
            b, pb = self._text(e.b, reads)
            a = a if pa >= p else f"({a})"
            b = b if pb > p else f"({b})"
            return f"{a} {e.op} {b}", p
        if isinstance(e, S.Un):
            a, pa = self._text(e.a, reads)
            return e.op + (a if pa >= 12 else f"({a})"), 12
        if isinstance(e, S.Member):
            a, pa = self._text(e.a, reads)
            return (a if pa >= 13 else f"({a})") + "." + e.field, 13
        if isinstance(e, S.Index):
            a, pa = self._text(e.a, reads)
            return (a if pa >= 13 else f"({a})") + f"[{self._text(e.i, reads)[0]}]", 13
        if isinstance(e, S.Call):
            return f"{e.fn}({', '.join(self._text(a, reads)[0] for a in e.args)})", 14
        if isinstance(e, S.IncDec):
            raise self.k.error(e.line, f"'{e.op}' inside an expression is outside the subset; write it as a statement")
        raise self.k.error(e.line, f"unsupported expression {type(e).__name__}")

    # -- sympy components of float expressions

    def atom(self, text, reads):
        """A sympy symbol standing for the passive GLSL value ``text``, which reads the versions ``reads``."""
        s = sp.Symbol(text, real=True)
        self.atom_reads.setdefault(s, set()).update(reads)
        return s

    def sym(self, e):
        """The sympy components of ``e`` (one per scalar component; non-float values become atoms)."""
        t = self.typeof(e)
        if not is_float(t):
            if isinstance(e, S.Num) and e.kind in ("int", "uint"):
                return [sp.Integer(int(e.text.rstrip("uU"), 0))]
            reads = set()
            txt = self.text(e, reads)
            n = ncomp(t)
            if n == 1:
                return [self.atom(f"float({txt})", reads)]
            return [self.atom(f"float({txt}{comp_suffix(VEC_OF['float'][n], i)})", reads) for i in range(n)]
        if isinstance(e, S.Num):
            return [sp.Rational(e.text)]
        if isinstance(e, VerRef):
            return list(e.ver.syms)
        if isinstance(e, S.Name):
            v = self.lookup(e.id)
            if v is not None:
                return list(v.syms)
            if e.id in self.k.consts:
                c = self.k.consts[e.id]
                return self.sym(c.value)
            if e.id in self.k.defines:
                return [sp.Rational(self.k.defines[e.id].rstrip("fF"))]
            raise self.k.error(e.line, f"unknown identifier '{e.id}'")
        if isinstance(e, S.Bin):
            return self._bin(e.op, self.sym(e.a), self.typeof(e.a), self.sym(e.b), self.typeof(e.b), e.line)
        if isinstance(e, S.Un):
            a = self.sym(e.a)
            return [-x for x in a] if e.op == "-" else a
        if isinstance(e, S.Member):
            a = self.sym(e.a)
            return [a[SWIZZLE[c]] for c in e.field]
        if isinstance(e, S.Index):
            ta = self.typeof(e.a)
            if ta == "array":
                reads = set()
                return [self.atom(self.text(e, reads), reads)]
            i = self.const_int(e.i)
            if i is None:
                raise self.k.error(e.line, "vector and matrix indices must be constant (write .x/.y/.z or a literal)")
            a = self.sym(e.a)
            if ta in MAT_N:
                n = MAT_N[ta]
                return a[i * n:(i + 1) * n]
            return [a[i]]
        if isinstance(e, S.Call):
            return self._call_sym(e, t)
        raise self.k.error(e.line, f"unsupported expression {type(e).__name__}")

    def _bin(self, op, A, ta, B, tb, line):
        if op == "*" and ta in MAT_N and tb in MAT_N:
            n = MAT_N[ta]
            return [sum(A[kk * n + r] * B[c * n + kk] for kk in range(n)) for c in range(n) for r in range(n)]
        if op == "*" and ta in MAT_N and len(B) > 1:
            n = MAT_N[ta]
            return [sum(A[c * n + r] * B[c] for c in range(n)) for r in range(n)]
        if op == "*" and tb in MAT_N and len(A) > 1:
            n = MAT_N[tb]
            return [sum(A[r] * B[c * n + r] for r in range(n)) for c in range(n)]
        if len(A) == 1 and len(B) > 1:
            A = A * len(B)
        if len(B) == 1 and len(A) > 1:
            B = B * len(A)
        if len(A) != len(B):
            raise self.k.error(line, f"{ta} {op} {tb}: sizes differ")
        if op == "+":
            return [a + b for a, b in zip(A, B)]
        if op == "-":
            return [a - b for a, b in zip(A, B)]
        if op == "*":
            return [a * b for a, b in zip(A, B)]
        if op == "/":
            return [a / b for a, b in zip(A, B)]
        raise self.k.error(line, f"operator '{op}' on float values is outside the subset")

    def _call_sym(self, e, t):
        if e.ctor:
            n = ncomp(t)
            flat = []
            for a in e.args:
                flat += self.sym(a)
            if t in MAT_N:
                m = MAT_N[t]
                if len(e.args) == 1 and len(flat) == 1:
                    return [flat[0] if c == r else sp.Integer(0) for c in range(m) for r in range(m)]
                ta = self.typeof(e.args[0])
                if len(e.args) == 1 and ta in MAT_N:
                    s = MAT_N[ta]
                    return [flat[c * s + r] if c < s and r < s else sp.Integer(int(c == r)) for c in range(m)
                            for r in range(m)]
                if len(flat) < n:
                    raise self.k.error(e.line, f"{t}(...) needs {n} components, got {len(flat)}")
                return flat[:n]
            if len(flat) == 1:
                return flat * n
            if len(flat) < n:
                raise self.k.error(e.line, f"{t}(...) needs {n} components, got {len(flat)}")
            return flat[:n]
        f = e.fn
        args = [self.sym(a) for a in e.args]
        if f in COMPONENTWISE:
            fun = COMPONENTWISE[f]
            n = max(len(a) for a in args)
            args = [a * n if len(a) == 1 else a for a in args]
            return [fun(*(a[i] for a in args)) for i in range(n)]
        if f == "atan":
            if len(args) == 1:
                return [sp.atan(x) for x in args[0]]
            return [sp.atan2(y, x) for y, x in zip(args[0], args[1])]
        if f == "dot":
            return [sum(a * b for a, b in zip(*args))]
        if f == "length":
            return [sp.sqrt(sum(a * a for a in args[0]))]
        if f == "distance":
            return [sp.sqrt(sum((a - b) ** 2 for a, b in zip(*args)))]
        if f == "normalize":
            r = sp.sqrt(sum(a * a for a in args[0]))
            return [a / r for a in args[0]]
        if f == "cross":
            a, b = args
            return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        if f == "transpose":
            n = MAT_N[t]
            return [args[0][r * n + c] for c in range(n) for r in range(n)]
        raise self.k.error(e.line, f"{f}() is not differentiable in the subset")

    def const_int(self, e):
        """The value of an integer constant expression (literals, defines, consts, + - *), None otherwise."""
        if isinstance(e, S.Num) and e.kind in ("int", "uint"):
            return int(e.text.rstrip("uU"), 0)
        if isinstance(e, S.Name):
            if e.id in self.k.defines:
                try:
                    return int(self.k.defines[e.id].rstrip("uU"), 0)
                except ValueError:
                    return None
            if e.id in self.k.consts:
                return self.const_int(self.k.consts[e.id].value)
            return None
        if isinstance(e, S.Un) and e.op == "-":
            v = self.const_int(e.a)
            return None if v is None else -v
        if isinstance(e, S.Bin) and e.op in "+-*":
            a, b = self.const_int(e.a), self.const_int(e.b)
            if a is None or b is None:
                return None
            return a + b if e.op == "+" else a - b if e.op == "-" else a * b
        return None
