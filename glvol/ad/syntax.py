"""Parsing of the glvol.ad GLSL subset: directive lines, a lark LALR grammar, a small AST.

Directive lines go through glvol's one preprocessor (:mod:`glvol.gl.preprocess`: object-like
``#define``/``#undef``, ``#if``/``#ifdef``/``#ifndef``/``#elif``/``#else``/``#endif``, the
``#line`` map of assembled sources); of the other directives only ``#version 430`` is in the
subset. The ``// ad:`` pragmas are collected; the language itself is parsed by the grammar
below. Every node keeps the line of its origin so errors read ``file:line``.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import lark

from ..errors import ADError, ShaderError
from ..gl.preprocess import Conditionals, line_origin, parse_directive

# ----------------------------------------------------------------------------- grammar

GRAMMAR = r"""
start: _item*
_item: layout_in | uniform_decl | buffer_decl | function | global_const | struct_decl

layout_in: "layout" "(" layout_args ")" "in" ";"
layout_args: layout_arg ("," layout_arg)*
layout_arg: IDENT ["=" layout_value]
?layout_value: INT | IDENT
uniform_decl: ["layout" "(" layout_args ")"] "uniform" type_name IDENT [array_spec] ";"
buffer_decl: "layout" "(" layout_args ")" buffer_qual* "buffer" IDENT "{" buf_member+ "}" [IDENT] ";"
!buffer_qual: "readonly" | "writeonly" | "restrict" | "coherent" | "volatile"
buf_member: type_name IDENT [array_spec] ";"
array_spec: "[" [INT] "]"
global_const: "const" type_name IDENT "=" expr ";"
struct_decl: "struct" IDENT "{" buf_member+ "}" ";"
function: type_name IDENT "(" [params] ")" block
params: param ("," param)*
param: [param_qual] type_name IDENT
!param_qual: "in" | "out" | "inout" | "const"

block: "{" _stmt* "}"
_stmt: decl | assign | expr_stmt | if_stmt | for_stmt | while_stmt | do_stmt
     | return_stmt | break_stmt | continue_stmt | block | discard_stmt
body: _stmt
decl: [const_kw] type_name IDENT [array_spec] ["=" expr] ";"
const_kw: "const"
assign: postfix assign_op expr ";"
!assign_op: "=" | "+=" | "-=" | "*=" | "/=" | "%=" | "<<=" | ">>=" | "&=" | "|=" | "^="
expr_stmt: expr ";"
if_stmt: "if" "(" expr ")" body ["else" body]
for_stmt: "for" "(" for_init expr ";" for_update ")" body
for_init: decl | assign
?for_update: postfix incdec -> post_incdec
           | incdec postfix -> pre_incdec
           | postfix assign_op expr -> update_assign
while_stmt: "while" "(" expr ")" body
do_stmt: "do" body "while" "(" expr ")" ";"
return_stmt: "return" [expr] ";"
break_stmt: "break" ";"
continue_stmt: "continue" ";"
discard_stmt: "discard" ";"

?expr: ternary
?ternary: logic_or
        | logic_or "?" expr ":" ternary -> ternary
?logic_or: logic_and | logic_or OR logic_and -> binop
?logic_and: bit_or | logic_and AND bit_or -> binop
?bit_or: bit_xor | bit_or BOR bit_xor -> binop
?bit_xor: bit_and | bit_xor BXOR bit_and -> binop
?bit_and: equality | bit_and BAND equality -> binop
?equality: relational | equality EQ_OP relational -> binop
?relational: shift | relational REL_OP shift -> binop
?shift: additive | shift SHIFT_OP additive -> binop
?additive: multiplicative | additive add_op multiplicative -> binop
?multiplicative: unary | multiplicative mul_op unary -> binop
!add_op: "+" | "-"
!mul_op: "*" | "/" | "%"
?unary: postfix
      | un_op unary -> unop
      | incdec unary -> pre_incdec
!un_op: "-" | "+" | "!" | "~"
!incdec: "++" | "--"
?postfix: primary
        | postfix "[" expr "]" -> index
        | postfix "." IDENT -> member
        | postfix incdec -> post_incdec
        | IDENT "(" [args] ")" -> call
        | type_name "(" [args] ")" -> ctor
?primary: IDENT -> name
        | FLOAT -> float_lit
        | INT -> int_lit
        | BOOL -> bool_lit
        | "(" expr ")"
args: expr ("," expr)*

!type_name: "void" | "bool" | "int" | "uint" | "float" | "double"
          | "vec2" | "vec3" | "vec4" | "ivec2" | "ivec3" | "ivec4"
          | "uvec2" | "uvec3" | "uvec4" | "bvec2" | "bvec3" | "bvec4"
          | "mat2" | "mat3" | "mat4" | "mat2x3" | "mat3x2" | "mat3x4" | "mat4x3" | "mat2x4" | "mat4x2"
          | "sampler1D" | "sampler2D" | "sampler3D" | "image3D" | "image2D"

OR: "||"
AND: "&&"
BOR: "|"
BXOR: "^"
BAND: "&"
EQ_OP: "==" | "!="
REL_OP: "<=" | ">=" | "<" | ">"
SHIFT_OP: "<<" | ">>"
BOOL.2: "true" | "false"
FLOAT.3: /(\d+\.\d*|\.\d+)([eE][+-]?\d+)?[fF]?|\d+[eE][+-]?\d+[fF]?/
INT.2: /0[xX][0-9a-fA-F]+[uU]?|\d+[uU]?/
IDENT: /[A-Za-z_][A-Za-z0-9_]*/
COMMENT: /\/\/[^\n]*/
BLOCK_COMMENT: /\/\*(.|\n)*?\*\//
%import common.WS
%ignore WS
%ignore COMMENT
%ignore BLOCK_COMMENT
"""

_PARSER = None


def _parser():
    global _PARSER
    if _PARSER is None:
        _PARSER = lark.Lark(GRAMMAR, parser="lalr", propagate_positions=True, maybe_placeholders=True)
    return _PARSER


# ----------------------------------------------------------------------------- AST


@dataclass(eq=False)
class Node:
    line: int


@dataclass(eq=False)
class Num(Node):
    text: str
    kind: str  # float | int | uint | bool


@dataclass(eq=False)
class Name(Node):
    id: str


@dataclass(eq=False)
class Bin(Node):
    op: str
    a: Node
    b: Node


@dataclass(eq=False)
class Un(Node):
    op: str
    a: Node


@dataclass(eq=False)
class Call(Node):
    fn: str
    args: list
    ctor: bool = False


@dataclass(eq=False)
class Member(Node):
    a: Node
    field: str


@dataclass(eq=False)
class Index(Node):
    a: Node
    i: Node


@dataclass(eq=False)
class IncDec(Node):
    op: str
    a: Node
    prefix: bool


@dataclass(eq=False)
class Decl(Node):
    type: str
    name: str
    init: Node | None
    const: bool = False


@dataclass(eq=False)
class Assign(Node):
    target: Node
    op: str  # = += -= *= /=
    value: Node


@dataclass(eq=False)
class ExprStmt(Node):
    expr: Node


@dataclass(eq=False)
class If(Node):
    cond: Node
    then: list
    other: list | None


@dataclass(eq=False)
class For(Node):
    init: Node
    cond: Node
    update: Node
    body: list


@dataclass(eq=False)
class Return(Node):
    value: Node | None


@dataclass(eq=False)
class Block(Node):
    body: list


@dataclass(eq=False)
class Uniform:
    type: str
    name: str
    line: int
    text: str


@dataclass(eq=False)
class Buffer:
    block: str
    instance: str | None
    binding: int | None
    quals: tuple
    members: list  # (type, name, is_array)
    line: int
    text: str


@dataclass(eq=False)
class Function:
    ret: str
    name: str
    params: list  # (qualifier, type, name)
    body: list
    line: int
    end_line: int
    text: str


@dataclass(eq=False)
class GlobalConst:
    type: str
    name: str
    value: Node
    line: int
    text: str


@dataclass(eq=False)
class Kernel:
    """A parsed compute kernel of the subset (see :mod:`glvol.ad`)."""

    source: str  # the preprocessed text the AST was parsed from
    sha256: str  # of the original source text
    name: str  # file name or "<text>"
    origins: list  # physical line (1-based index - 1) -> (file, line)
    lines: list  # physical source lines
    defines: dict  # NAME -> literal text, in order
    define_lines: list  # active #define directive lines, verbatim
    local_size: tuple
    layout_text: str
    uniforms: dict
    buffers: list
    consts: dict
    functions: dict
    differentiate: tuple
    outputs: tuple
    pragma_lines: dict = field(default_factory=dict)

    def where(self, line: int) -> str:
        file, number = self.origins[line - 1] if 0 < line <= len(self.origins) else (self.name, line)
        return f"{file}:{number}"

    def source_line(self, line: int) -> str:
        return self.lines[line - 1].strip() if 0 < line <= len(self.lines) else ""

    def error(self, line: int, reason: str) -> ADError:
        return ADError(f"{self.where(line)}: {reason}\n    {self.source_line(line)}", line=line)


# ----------------------------------------------------------------------------- AST queries


def nodes_in(tree):
    """Every node of a statement, an expression or a list of them, depth first, each before its children."""
    if isinstance(tree, list):
        for item in tree:
            yield from nodes_in(item)
    elif isinstance(tree, Node):
        yield tree
        for value in vars(tree).values():
            if isinstance(value, (Node, list)):
                yield from nodes_in(value)


def names_in(tree) -> set:
    """Every identifier a statement or expression mentions (assignment targets included)."""
    return {node.id for node in nodes_in(tree) if isinstance(node, Name)}


def calls_in(tree) -> set:
    """The names of the functions (and constructors) a statement or expression calls."""
    return {node.fn for node in nodes_in(tree) if isinstance(node, Call)}


def walk_statements(statements):
    """Every statement of a body and of the bodies nested in it (a for loop's init included), in source order."""
    for statement in statements:
        yield statement
        if isinstance(statement, If):
            yield from walk_statements(statement.then)
            yield from walk_statements(statement.other or [])
        elif isinstance(statement, For):
            yield statement.init
            yield from walk_statements(statement.body)
        elif isinstance(statement, Block):
            yield from walk_statements(statement.body)


def assigned_variable(target):
    """The variable an assignment target writes (``p`` of ``p.x``, ``m[1][2]``), None if it is not a name."""
    while isinstance(target, (Member, Index)):
        target = target.a
    return target.id if isinstance(target, Name) else None


def as_assignment(statement):
    """A Decl, Assign or ``++``/``--`` statement as (variable, op, value, target node); None for other statements.

    ``target`` is None for a declaration; ``i++`` reads as ``i += 1``.
    """
    if isinstance(statement, Decl):
        return (statement.name, "=", statement.init, None)
    if isinstance(statement, Assign):
        return (assigned_variable(statement.target), statement.op, statement.value, statement.target)
    if isinstance(statement, ExprStmt) and isinstance(statement.expr, IncDec):
        one = Num(statement.line, "1", "int")
        return (assigned_variable(statement.expr.a), "+=" if statement.expr.op == "++" else "-=", one, statement.expr.a)
    return None


# ----------------------------------------------------------------------------- preprocessor


def _preprocess(text: str, name: str, files=None):
    """Blank directive lines, drop inactive #if blocks, collect defines and pragmas.

    Conditional compilation is :class:`glvol.gl.preprocess.Conditionals` (the one preprocessor);
    here the directives it does not handle are checked against the subset, and ``#line``
    directives of an assembled source are read back into ``origins`` (file, line).
    """
    out, origins, define_lines, pragmas = [], [], [], []
    conditionals = Conditionals()
    file, number = name, 0
    files = files or ()
    for raw in text.splitlines():
        number += 1
        s = raw.strip()
        origins.append((file, number))
        directive = parse_directive(raw)
        if directive is not None:
            here = f"{file}:{number}"
            d, rest = directive.name, directive.argument.split()
            try:
                handled = conditionals.apply(directive)
            except ShaderError as exc:
                raise ADError(f"{here}: {exc}", line=number) from None
            if handled:
                if d == "define" and conditionals.active:
                    define_lines.append(s)
            elif not conditionals.active:
                pass
            elif d == "version":
                if rest[:1] != ["430"]:
                    raise ADError(f"{here}: glvol.ad reads '#version 430' kernels, got {s!r}", line=number)
            elif d == "line":
                source_id = int(rest[1]) if len(rest) > 1 else None
                if source_id is None:
                    line = int(rest[0])
                else:
                    file, line = line_origin(int(rest[0]), files, source_id)
                number = line - 1
            elif d == "extension":
                raise ADError(f"{here}: extensions are outside the subset (GL 4.3 core only): {s!r}", line=number)
            else:
                raise ADError(f"{here}: unsupported preprocessor directive {s!r}", line=number)
            out.append("")
            continue
        if not conditionals.active:
            out.append("")
            continue
        if s.startswith("// ad:"):
            pragmas.append((len(out) + 1, s[len("// ad:"):].strip()))
        out.append(raw)
    try:
        conditionals.close()
    except ShaderError as exc:
        raise ADError(f"{name}: {exc}") from None
    return "\n".join(out) + "\n", origins, conditionals.macros, define_lines, pragmas


# ----------------------------------------------------------------------------- tree -> AST


def _tok(t):
    return str(t)


class _Builder(lark.Transformer):
    def __init__(self, fail):
        super().__init__()
        self.fail = fail

    # expressions
    def name(self, c):
        return Name(c[0].line, str(c[0]))

    def float_lit(self, c):
        return Num(c[0].line, str(c[0]).rstrip("fF"), "float")

    def int_lit(self, c):
        t = str(c[0])
        return Num(c[0].line, t, "uint" if t[-1] in "uU" else "int")

    def bool_lit(self, c):
        return Num(c[0].line, str(c[0]), "bool")

    @lark.v_args(meta=True)
    def binop(self, meta, c):
        op = c[1] if isinstance(c[1], str) else str(c[1])
        return Bin(meta.line, op, c[0], c[2])

    def add_op(self, c):
        return str(c[0])

    mul_op = add_op
    un_op = add_op
    incdec = add_op
    assign_op = add_op
    param_qual = add_op
    buffer_qual = add_op

    def type_name(self, c):
        t = str(c[0])
        return t

    @lark.v_args(meta=True)
    def unop(self, meta, c):
        return Un(meta.line, c[0], c[1])

    @lark.v_args(meta=True)
    def ternary(self, meta, c):
        self.fail(meta.line, "the ?: operator is outside the subset; write an if statement")

    @lark.v_args(meta=True)
    def index(self, meta, c):
        return Index(meta.line, c[0], c[1])

    @lark.v_args(meta=True)
    def member(self, meta, c):
        return Member(meta.line, c[0], str(c[1]))

    @lark.v_args(meta=True)
    def post_incdec(self, meta, c):
        return IncDec(meta.line, c[1], c[0], False)

    @lark.v_args(meta=True)
    def pre_incdec(self, meta, c):
        return IncDec(meta.line, c[0], c[1], True)

    @lark.v_args(meta=True)
    def update_assign(self, meta, c):
        return Assign(meta.line, c[0], c[1], c[2])

    def args(self, c):
        return list(c)

    @lark.v_args(meta=True)
    def call(self, meta, c):
        return Call(meta.line, str(c[0]), c[1] or [])

    @lark.v_args(meta=True)
    def ctor(self, meta, c):
        return Call(meta.line, c[0], c[1] or [], ctor=True)

    # statements
    def const_kw(self, c):
        return True

    def array_spec(self, c):
        return c[0] if c else ""

    @lark.v_args(meta=True)
    def decl(self, meta, c):
        const, type_, name, arr, init = c
        if arr is not None:
            self.fail(meta.line, f"local arrays ('{name}[]') are outside the subset")
        return Decl(meta.line, type_, str(name), init, bool(const))

    @lark.v_args(meta=True)
    def assign(self, meta, c):
        return Assign(meta.line, c[0], c[1], c[2])

    @lark.v_args(meta=True)
    def expr_stmt(self, meta, c):
        return ExprStmt(meta.line, c[0])

    def body(self, c):
        return c[0].body if isinstance(c[0], Block) else [c[0]]

    @lark.v_args(meta=True)
    def block(self, meta, c):
        return Block(meta.line, list(c))

    @lark.v_args(meta=True)
    def if_stmt(self, meta, c):
        return If(meta.line, c[0], c[1], c[2])

    def for_init(self, c):
        return c[0]

    @lark.v_args(meta=True)
    def for_stmt(self, meta, c):
        return For(meta.line, c[0], c[1], c[2], c[3])

    @lark.v_args(meta=True)
    def while_stmt(self, meta, c):
        self.fail(meta.line, "while loops are outside the subset (the adjoint needs a trip count known "
                             "before the loop): write a for loop with an int counter and uniform/constant bounds")

    @lark.v_args(meta=True)
    def do_stmt(self, meta, c):
        self.fail(meta.line, "do-while loops are outside the subset: write a for loop with an int counter")

    @lark.v_args(meta=True)
    def return_stmt(self, meta, c):
        return Return(meta.line, c[0])

    @lark.v_args(meta=True)
    def break_stmt(self, meta, c):
        self.fail(meta.line, "break is outside the subset (the reverse loop needs a fixed trip count); "
                             "guard the loop body with an if instead")

    @lark.v_args(meta=True)
    def continue_stmt(self, meta, c):
        self.fail(meta.line, "continue is outside the subset; guard the rest of the loop body with an if")

    @lark.v_args(meta=True)
    def discard_stmt(self, meta, c):
        self.fail(meta.line, "discard is not a compute-shader statement")

    # top level
    def layout_arg(self, c):
        return (str(c[0]), None if c[1] is None else str(c[1]))

    def layout_args(self, c):
        return list(c)

    @lark.v_args(meta=True)
    def layout_in(self, meta, c):
        return ("layout_in", meta, c[0])

    @lark.v_args(meta=True)
    def uniform_decl(self, meta, c):
        layout, type_, name, arr = c
        if arr is not None:
            self.fail(meta.line, f"uniform arrays ('{name}[]') are outside the subset")
        return ("uniform", meta, type_, str(name))

    def buf_member(self, c):
        return (c[0], str(c[1]), c[2] is not None)

    @lark.v_args(meta=True)
    def buffer_decl(self, meta, c):
        layout, rest = c[0], c[1:]
        quals = tuple(x for x in rest if isinstance(x, str) and x in ("readonly", "writeonly", "restrict", "coherent", "volatile"))
        rest = [x for x in rest if not (isinstance(x, str) and x in quals)]
        block = str(rest[0])
        members = [m for m in rest[1:] if isinstance(m, tuple)]
        instance = rest[-1] if rest[-1] is not None and not isinstance(rest[-1], tuple) else None
        return ("buffer", meta, layout, quals, block, members, None if instance is None else str(instance))

    @lark.v_args(meta=True)
    def struct_decl(self, meta, c):
        self.fail(meta.line, "structs are outside the subset")

    @lark.v_args(meta=True)
    def global_const(self, meta, c):
        return ("const", meta, c[0], str(c[1]), c[2])

    def param(self, c):
        return (c[0] or "in", c[1], str(c[2]))

    def params(self, c):
        return list(c)

    @lark.v_args(meta=True)
    def function(self, meta, c):
        return ("function", meta, c[0], str(c[1]), c[2] or [], c[3])

    def start(self, c):
        return list(c)


def source_sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def parse_text(text: str, name: str = "<text>", files=None) -> Kernel:
    """Parse ``text`` into a :class:`Kernel`; raise :class:`~glvol.errors.ADError` with file:line."""
    sha = source_sha256(text)
    pre, origins, defines, define_lines, pragmas = _preprocess(text, name, files)
    lines = text.splitlines()
    # Physical lines of the preprocessed text; the original text lines at the same index.
    kernel_lines = [lines[i] if i < len(lines) else "" for i in range(len(origins))]

    def where(line):
        f, n = origins[line - 1] if 0 < line <= len(origins) else (name, line)
        return f"{f}:{n}"

    def fail(line, reason):
        src = kernel_lines[line - 1].strip() if 0 < line <= len(kernel_lines) else ""
        raise ADError(f"{where(line)}: {reason}\n    {src}", line=line)

    try:
        tree = _parser().parse(pre)
    except lark.exceptions.UnexpectedInput as exc:
        line = getattr(exc, "line", 0) or 0
        got = getattr(exc, "token", None)
        what = f"unexpected {str(got)!r}" if got is not None else "unexpected character"
        fail(line, f"syntax error ({what}); glvol.ad reads the subset documented in docs/ad.md")
    try:
        items = _Builder(fail).transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, ADError):
            raise exc.orig_exc from None
        raise

    def span(meta):
        return pre[meta.start_pos:meta.end_pos]

    def layout_value(v):
        if v is None:
            return None
        v = defines.get(v, v)
        try:
            return int(v.rstrip("uU"), 0)
        except ValueError:
            return None

    local_size, layout_text = None, ""
    uniforms, buffers, consts, functions = {}, [], {}, {}
    pragma_lines = {}
    for item in items:
        kind, meta = item[0], item[1]
        if kind == "layout_in":
            args = dict(item[2])
            local_size = tuple(layout_value(args.get(k)) or 1 for k in ("local_size_x", "local_size_y", "local_size_z"))
            layout_text = span(meta)
        elif kind == "uniform":
            type_, nm = item[2], item[3]
            if type_ not in ("float", "int", "uint", "bool", "vec2", "vec3", "vec4", "ivec2", "ivec3", "ivec4",
                             "uvec2", "uvec3", "uvec4", "mat3", "mat4", "mat2", "sampler3D"):
                fail(meta.line, f"uniforms of type {type_} are outside the subset")
            uniforms[nm] = Uniform(type_, nm, meta.line, span(meta))
        elif kind == "buffer":
            layout, quals, block, members, instance = item[2:]
            args = dict(layout)
            if "std430" not in args:
                fail(meta.line, f"buffer block {block} must be std430")
            for type_, mname, is_array in members:
                if type_ not in ("float", "uint", "int"):
                    fail(meta.line, f"buffer member {mname}: only float (and int/uint) members are in the subset, got {type_}")
            if instance:
                fail(meta.line, f"buffer block {block}: write the block without an instance name so members are global")
            buffers.append(Buffer(block, instance, layout_value(args.get("binding")), quals, members, meta.line, span(meta)))
        elif kind == "const":
            consts[item[3]] = GlobalConst(item[2], item[3], item[4], meta.line, span(meta))
        elif kind == "function":
            ret, fname, params, body = item[2:]
            if fname in functions:
                fail(meta.line, f"function {fname} is defined twice (overloads are outside the subset)")
            functions[fname] = Function(ret, fname, params, body.body, meta.line, meta.end_line, span(meta))
    if local_size is None:
        fail(1, "no 'layout(local_size_x = ...) in;' declaration")
    if "main" not in functions:
        fail(1, "no main() function")

    differentiate, outputs = [], []
    for line, p in pragmas:
        key, _, rest = p.partition(" ")
        names = [n.strip() for n in rest.replace(",", " ").split() if n.strip()]
        if key == "differentiate":
            differentiate += names
        elif key == "output":
            outputs += names
        else:
            fail(line, f"unknown pragma '// ad: {key}'; use '// ad: differentiate NAME, ...' or '// ad: output ARRAY'")
        for n in names:
            pragma_lines[n] = line

    return Kernel(pre, sha, name, origins, kernel_lines, defines, define_lines, local_size, layout_text,
                  uniforms, buffers, consts, functions, tuple(differentiate), tuple(outputs), pragma_lines)
