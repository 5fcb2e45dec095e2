"""The GLSL preprocessor's directives, in one place: how a directive line reads, the ``#line`` map, conditionals.

Three readers share it. The program assembler (:mod:`glvol.gl.shader`) splices ``#include``
and writes the ``#line`` map; glvol.ad's parser (:mod:`glvol.ad.syntax`) keeps the lines of a
kernel the compiler keeps and reads the map back; the tests (``tests/glslpp.py``) ask which
code a specialized program really contains.

Conditional compilation (:class:`Conditionals`) follows GLSL 4.30 section 3.3: object-like
``#define NAME value`` and ``#undef``, ``#if`` / ``#ifdef`` / ``#ifndef`` / ``#elif`` / ``#else`` /
``#endif``, and integer constant expressions over ``defined(NAME)`` (or ``defined NAME``), the
unary operators ``+ - ~ !``, ``* / %``, ``+ -``, ``<< >>``, comparisons, ``& ^ |``, ``&&`` and
``||`` (a ``u`` suffix on a number is allowed). As the GLSL specification requires, and unlike
C, an identifier that is not a defined macro is an error rather than 0: a misspelled
specialization key cannot silently select a branch. Conditions inside a disabled block are not
evaluated. Function-like macros are outside what glvol's sources use, and rejected.

Errors are :class:`~glvol.errors.ShaderError` with the reason; the reader adds ``file:line``.
"""
from __future__ import annotations

import operator
import re
from dataclasses import dataclass

from ..errors import ShaderError

#: Line numbers written for file id k start at k * LINE_STRIDE (see :func:`line_directive`).
LINE_STRIDE = 100000

_DIRECTIVE = re.compile(r"^\s*#\s*(\w*)\s*(.*?)\s*$")
_LINE_COMMENT = re.compile(r"//.*$")
_MACRO = re.compile(r"([A-Za-z_]\w*)(\()?\s*(.*)$")
_TOKEN = re.compile(r"\s*(?:(?P<number>0[xX][0-9A-Fa-f]+|\d+)[uU]?(?![\w.])|(?P<name>[A-Za-z_]\w*)"
                    r"|(?P<operator>&&|\|\||<<|>>|<=|>=|==|!=|[-+*/%<>&|^!~()]))")
_CONDITIONAL = frozenset({"if", "ifdef", "ifndef", "elif", "else", "endif"})
#: Binary operators of #if expressions -> precedence (higher binds tighter), GLSL 4.30 section 5.1.
_BINARY = {"||": 1, "&&": 2, "|": 3, "^": 4, "&": 5, "==": 6, "!=": 6, "<": 7, ">": 7, "<=": 7, ">=": 7,
           "<<": 8, ">>": 8, "+": 9, "-": 9, "*": 10, "/": 10, "%": 10}
_OPERATIONS = {"||": lambda a, b: bool(a) or bool(b), "&&": lambda a, b: bool(a) and bool(b), "|": operator.or_,
               "^": operator.xor, "&": operator.and_, "==": operator.eq, "!=": operator.ne, "<": operator.lt,
               ">": operator.gt, "<=": operator.le, ">=": operator.ge, "<<": operator.lshift, ">>": operator.rshift,
               "+": operator.add, "-": operator.sub, "*": operator.mul}
_MAX_EXPANSION_DEPTH = 16


@dataclass(frozen=True)
class Directive:
    """One preprocessor directive line: ``#  ifdef  NAME  // why`` reads as ``Directive("ifdef", "NAME")``."""

    name: str  # the word after '#' ("" for the null directive '#')
    argument: str  # the rest of the line, its // comment removed, stripped


def parse_directive(line: str) -> Directive | None:
    """The directive on ``line``, or None when ``line`` is code (its first non-blank character is not ``#``)."""
    m = _DIRECTIVE.match(line)
    if m is None:
        return None
    return Directive(m.group(1), _LINE_COMMENT.sub("", m.group(2)).strip())


# ----------------------------------------------------------------------------- the #line map


def line_directive(file_id: int, line: int) -> str:
    """``#line`` that makes the next line ``line`` of file ``file_id`` (an index into the file table).

    Some drivers (Mesa 22) ignore the source-string number of ``#line`` in their logs, so the
    file id is also encoded in the line number itself: ``#line (id * LINE_STRIDE + line) id``.
    """
    return f"#line {file_id * LINE_STRIDE + line} {file_id}"


def line_origin(number: int, files, source_id: int | None = None) -> tuple:
    """The (file, line) a line number written by :func:`line_directive` stands for.

    Parameters
    ----------
    number : int
        The line number of a ``#line`` directive or of a driver's error log.
    files : sequence of str
        The file table of the assembled source (paths relative to ``glsl/``).
    source_id : int, optional
        The source-string number of a ``#line`` directive; it names the file when ``number``
        does not encode one (is below :data:`LINE_STRIDE`).

    Returns
    -------
    (str, int)
        ``("glsl/<file>", line)``, or ``("<source k>", line)`` for an id outside the table.
    """
    file_id, line = divmod(number, LINE_STRIDE)
    if file_id == 0 and source_id is not None:
        file_id = source_id
    name = f"glsl/{files[file_id]}" if 0 <= file_id < len(files) else f"<source {file_id}>"
    return name, line


# ----------------------------------------------------------------------------- conditional compilation


@dataclass
class _Branch:
    """One open ``#if``: whether its current branch is compiled, whether an earlier one was, #else seen."""

    active: bool
    taken: bool
    enclosing_active: bool
    after_else: bool = False


class Conditionals:
    """The ``#if`` nesting and the object-like macros of one source, read top to bottom.

    Pass every directive to :meth:`apply`; :attr:`active` says whether the lines that follow
    are compiled; :attr:`macros` holds the defines in order (NAME -> replacement text, words
    separated by one space). Call :meth:`close` at the end of the source.
    """

    def __init__(self):
        self.macros: dict = {}
        self._open: list = []

    @property
    def active(self) -> bool:
        """Whether the current line is compiled (every enclosing branch is taken)."""
        return not self._open or self._open[-1].active

    def apply(self, directive: Directive) -> bool:
        """Apply a conditional directive, or ``#define`` / ``#undef`` in a compiled block.

        Returns
        -------
        bool
            True where ``directive`` is one of ``#if #ifdef #ifndef #elif #else #endif #define
            #undef`` (consumed here, even in a disabled block); False for any other directive,
            which the reader handles (``#version``, ``#line``, ``#include``, ...).
        """
        name, argument = directive.name, directive.argument
        if name in _CONDITIONAL:
            self._conditional(name, argument)
            return True
        if name not in ("define", "undef"):
            return False
        if not self.active:
            return True
        m = _MACRO.match(argument)
        if m is None:
            raise ShaderError(f"#{name} needs a macro name, got '#{name} {argument}'")
        if name == "undef":
            self.macros.pop(m.group(1), None)
        elif m.group(2):
            raise ShaderError(f"only object-like '#define NAME value' is supported, got '#define {argument}'")
        else:
            self.macros[m.group(1)] = " ".join(m.group(3).split())
        return True

    def close(self):
        """Raise if an ``#if`` is still open at the end of the source."""
        if self._open:
            raise ShaderError("#if without #endif")

    def _conditional(self, name: str, argument: str):
        if name in ("if", "ifdef", "ifndef"):
            enclosing = self.active
            value = enclosing and self._condition(name, argument)
            self._open.append(_Branch(value, value, enclosing))
            return
        if not self._open:
            raise ShaderError(f"#{name} without #if")
        branch = self._open[-1]
        if name == "endif":
            self._open.pop()
            return
        if branch.after_else:
            raise ShaderError(f"#{name} after #else")
        if name == "else":
            branch.after_else = True
            branch.active = branch.enclosing_active and not branch.taken
        else:  # elif: evaluated only when no earlier branch was taken
            branch.active = branch.enclosing_active and not branch.taken and self._condition("if", argument)
        branch.taken = branch.taken or branch.active

    def _condition(self, name: str, argument: str) -> bool:
        if name in ("ifdef", "ifndef"):
            m = _MACRO.match(argument)
            if m is None:
                raise ShaderError(f"#{name} needs a macro name, got '#{name} {argument}'")
            return (m.group(1) in self.macros) == (name == "ifdef")
        return evaluate(argument, self.macros) != 0


# ----------------------------------------------------------------------------- #if expressions


def evaluate(expression: str, macros: dict) -> int:
    """The value of the integer constant expression of an ``#if`` / ``#elif``, with ``macros`` expanded.

    Raises
    ------
    ShaderError
        On a syntax error, an identifier that is not a defined macro, or a division by zero.
    """
    tokens = _expand(_tokens(expression), macros, expression, ())
    parser = _ExpressionParser(tokens, expression)
    value = parser.binary(1)
    if parser.position != len(tokens):
        raise ShaderError(f"#if {expression}: unexpected {tokens[parser.position][1]!r}")
    return value


def _tokens(text: str) -> list:
    """(kind, text) pairs; kind is "number", "name" or "operator"."""
    out, position = [], 0
    text = text.rstrip()
    while position < len(text):
        m = _TOKEN.match(text, position)
        if m is None or m.end() == position:
            raise ShaderError(f"#if {text}: cannot read {text[position:].strip()!r} (integer expressions only)")
        out.append((m.lastgroup, m.group(m.lastgroup)))
        position = m.end()
    return out


def _number(text: str) -> int:
    """The value of an integer literal (suffix removed): decimal, 0x hexadecimal or 0 octal, as in C."""
    if text[:2] in ("0x", "0X"):
        return int(text, 16)
    return int(text, 8) if text.startswith("0") and len(text) > 1 else int(text)


def _expand(tokens: list, macros: dict, expression: str, expanding: tuple) -> list:
    """``tokens`` with ``defined`` resolved and macros replaced by their (expanded) replacement text."""
    if len(expanding) > _MAX_EXPANSION_DEPTH:
        raise ShaderError(f"#if {expression}: macros nested deeper than {_MAX_EXPANSION_DEPTH}: {' -> '.join(expanding)}")
    out, i = [], 0
    while i < len(tokens):
        kind, text = tokens[i]
        if kind == "name" and text == "defined":
            parenthesized = tokens[i + 1:i + 2] == [("operator", "(")]
            operand = tokens[i + 2 if parenthesized else i + 1:][:1]
            closing = tokens[i + 3:i + 4] if parenthesized else [("operator", ")")]
            if not operand or operand[0][0] != "name" or closing != [("operator", ")")]:
                raise ShaderError(f"#if {expression}: write defined(NAME) or defined NAME")
            out.append(("number", "1" if operand[0][1] in macros else "0"))
            i += 4 if parenthesized else 2
            continue
        if kind == "name" and text in macros and text not in expanding:
            out += _expand(_tokens(macros[text]), macros, expression, expanding + (text,))
        elif kind == "name":
            raise ShaderError(f"#if {expression}: '{text}' is not a defined macro (GLSL does not read it as 0); "
                              f"define it or test defined({text})")
        else:
            out.append(tokens[i])
        i += 1
    return out


class _ExpressionParser:
    """Precedence climbing over the expanded tokens of one ``#if`` expression."""

    def __init__(self, tokens: list, expression: str):
        self.tokens = tokens
        self.expression = expression
        self.position = 0

    def _peek(self):
        return self.tokens[self.position] if self.position < len(self.tokens) else (None, None)

    def binary(self, min_precedence: int) -> int:
        left = self.unary()
        while True:
            kind, op = self._peek()
            if kind != "operator" or _BINARY.get(op, 0) < min_precedence:
                return left
            self.position += 1
            right = self.binary(_BINARY[op] + 1)
            left = self._apply(op, left, right)

    def unary(self) -> int:
        kind, text = self._peek()
        self.position += 1
        if kind == "number":
            return _number(text)
        if (kind, text) == ("operator", "("):
            value = self.binary(1)
            if self._peek() != ("operator", ")"):
                raise ShaderError(f"#if {self.expression}: missing ')'")
            self.position += 1
            return value
        if kind == "operator" and text in "+-~!":
            value = self.unary()
            return {"+": value, "-": -value, "~": ~value, "!": int(not value)}[text]
        raise ShaderError(f"#if {self.expression}: expected a value, got {text or 'the end of the line'!r}")

    def _apply(self, op: str, a: int, b: int) -> int:
        if op in ("/", "%"):
            if b == 0:
                raise ShaderError(f"#if {self.expression}: division by zero")
            quotient = abs(a) // abs(b) * (1 if (a < 0) == (b < 0) else -1)  # C: truncation toward zero
            return quotient if op == "/" else a - b * quotient
        if op in ("<<", ">>") and b < 0:
            raise ShaderError(f"#if {self.expression}: negative shift count {b}")
        return int(_OPERATIONS[op](a, b))
