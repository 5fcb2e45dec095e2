"""GLSL program assembly: one preprocessor, ``#include`` with a line map, ``#define`` specialization.

Entry files (``.comp``, ``.vert``, ``.frag``) begin with ``#version 430``. The
assembler keeps that line first, then writes

1. the layout constants of :mod:`glvol.gl.layout` that the program mentions,
2. the defines of one frozen specialization record (every key must be used by
   the program; an unused key is an error, so a typo cannot pass silently),
3. ``#line 1 <file id>`` and the source, with each ``#include "path"`` (relative
   to ``glsl/``) spliced in place, framed by ``#line`` directives. Every header
   carries an include guard, so an include inside a disabled ``#if`` block and a
   later unconditional include of the same file both behave as in C.

Compile errors are mapped back to ``glsl/<file>:<line>`` through the ``#line`` map of
:mod:`glvol.gl.preprocess` (which also holds the directive reader and the conditional
compilation that glvol.ad and the tests apply to assembled sources).
Programs are cached per context by the SHA-256 of their final sources.

Before a program is built, the storage-buffer blocks its stages really declare (in code the
preprocessor keeps, :func:`storage_blocks`) are checked against the context's
GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS and GL_MAX_<STAGE>_SHADER_STORAGE_BLOCKS (OpenGL 4.3
guarantees 8 of each in compute): a device with fewer is refused with one line naming the
file, the block, the binding and the limit (:class:`~glvol.errors.DeviceLimitError`), not
with the driver's link log.
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from ..errors import DeviceLimitError, ShaderError
from . import layout
from .preprocess import LINE_STRIDE, Conditionals, evaluate, line_directive, line_origin, parse_directive

GLSL_ROOT = Path(__file__).resolve().parents[2] / "glsl"
MAX_INCLUDE_DEPTH = 16

_INCLUDE_PATH = re.compile(r'^"([^"]+)"$')
_VERSION_NUMBER = re.compile(r"^\d+")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _format_value(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return f"0x{value:08X}u" if value > 0x7FFFFFFF else str(value)
    if isinstance(value, float):
        return repr(value) if ("e" in repr(value) or "." in repr(value)) else f"{value}.0"
    raise ShaderError(f"define value must be bool, int or float, got {type(value).__name__}: {value!r}")


@dataclass(frozen=True)
class Source:
    """An assembled shader source with the file table of its #line ids."""

    text: str
    files: tuple  # file id -> path relative to glsl/

    def location(self, reported_line: int) -> str:
        """``glsl/<file>:<line>`` of a line number in a driver's log."""
        return "%s:%d" % line_origin(reported_line, self.files)


def _is_version(directive) -> bool:
    """Whether a :func:`~glvol.gl.preprocess.parse_directive` result is ``#version <number>``."""
    return directive is not None and directive.name == "version" and bool(_VERSION_NUMBER.match(directive.argument))


def assemble(entry: str, defines=None, root: Path = None) -> Source:
    """Assemble ``entry`` (path relative to ``root``, default ``glsl/``) with its includes and ``defines``."""
    defines = dict(defines or {})
    root = GLSL_ROOT if root is None else root
    files: list = []
    body: list = []

    def file_id(rel: str) -> int:
        if rel not in files:
            files.append(rel)
        return files.index(rel)

    def splice(rel: str, stack: tuple):
        path = (root / rel).resolve()
        if not path.is_file():
            where = f" (included from {stack[-1]})" if stack else ""
            raise ShaderError(f"shader file not found: glsl/{rel}{where}")
        if rel in stack:
            raise ShaderError(f"#include cycle: {' -> '.join(stack + (rel,))}")
        if len(stack) >= MAX_INCLUDE_DEPTH:
            raise ShaderError(f"#include depth above {MAX_INCLUDE_DEPTH}: {' -> '.join(stack)}")
        fid = file_id(rel)
        if stack:
            body.append(line_directive(fid, 1))
        lines = path.read_text().splitlines()
        for number, line in enumerate(lines, start=1):
            directive = parse_directive(line)
            if _is_version(directive):
                if number == 1 and not stack:
                    continue
                raise ShaderError(f"glsl/{rel}:{number}: #version is allowed only on line 1 of an entry file")
            included = _INCLUDE_PATH.match(directive.argument) if directive and directive.name == "include" else None
            if included:
                splice(included.group(1), stack + (rel,))
                body.append(line_directive(fid, number + 1))
            else:
                body.append(line)

    entry_path = root / entry
    if not entry_path.is_file():
        raise ShaderError(f"shader file not found: glsl/{entry}")
    first = entry_path.read_text().splitlines()[:1]
    if not first or not _is_version(parse_directive(first[0])):
        raise ShaderError(f"glsl/{entry}:1: an entry file must start with #version 430")
    body.append(line_directive(file_id(entry), 2))
    splice(entry, ())

    text = "\n".join(body)
    tokens = set(_IDENT.findall(text))
    clash = sorted(k for k in defines if k in layout.ALL)
    if clash:
        raise ShaderError(f"specialization keys {clash} redefine layout constants from glvol.gl.layout")
    unused = sorted(k for k in defines if k not in tokens)
    if unused:
        raise ShaderError(f"specialization keys {unused} are not used by glsl/{entry} (or its includes)")
    header = [first[0].strip()]
    header += [f"#define {k} {_format_value(v)}" for k, v in sorted(layout.ALL.items()) if k in tokens]
    header += [f"#define {k} {_format_value(v)}" for k, v in sorted(defines.items())]
    return Source("\n".join(header + [text]) + "\n", tuple(files))


# Mesa: "0:12(5): error: ..."; NVIDIA: "0(12) : error ..."; AMD/Intel: "ERROR: 0:12: ...".
_ERROR_LOCATIONS = (
    re.compile(r"(?P<file>\d+):(?P<line>\d+)\(\d+\)"),
    re.compile(r"(?P<file>\d+)\((?P<line>\d+)\)"),
    re.compile(r"(?P<file>\d+):(?P<line>\d+):"),
)


_STAGE_HEADERS = {"vertex_shader": 0, "fragment_shader": 1, "compute_shader": 0}


def map_error_log(log: str, sources) -> str:
    """Rewrite ``file:line`` locations in a driver log to ``glsl/<file>:<line>``.

    ``sources`` are the program's stages in order; moderngl heads each stage's log
    with its name (``vertex_shader``, ``fragment_shader``).
    """
    current = sources[0]
    out = []
    for line in log.splitlines():
        stage = _STAGE_HEADERS.get(line.strip())
        if stage is not None and stage < len(sources):
            current = sources[stage]
        for pattern in _ERROR_LOCATIONS:
            m = pattern.search(line)
            if m:
                loc = current.location(int(m.group("line")))
                line = line[: m.start()] + loc + line[m.end():]
                break
        out.append(line)
    return "\n".join(out)


# ----------------------------------------------------------------------------- storage-block limits

_BLOCK_COMMENT = re.compile(r"/\*.*?\*/", re.S)
_BUFFER_BLOCK = re.compile(r"\bbuffer\s+([A-Za-z_]\w*)\s*\{")
_LAYOUT = re.compile(r"\blayout\s*\(((?:[^()]|\([^()]*\))*)\)")
_BINDING = re.compile(r"^\s*binding\s*=\s*(.+?)\s*$", re.S)
_BLOCK_ARRAY = re.compile(r"\s*[A-Za-z_]\w*\s*\[([^\]]+)\]")
#: Stage of a program -> the GL limit on its storage blocks (OpenGL 4.3 table 23.64).
STAGE_BLOCK_LIMITS = {"compute": "GL_MAX_COMPUTE_SHADER_STORAGE_BLOCKS",
                      "vertex": "GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS",
                      "fragment": "GL_MAX_FRAGMENT_SHADER_STORAGE_BLOCKS"}
BINDING_LIMIT = "GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS"
COMBINED_BLOCK_LIMIT = "GL_MAX_COMBINED_SHADER_STORAGE_BLOCKS"


@dataclass(frozen=True)
class StorageBlock:
    """One ``buffer`` block a source declares in compiled code."""

    name: str
    binding: int | None  # None: the binding expression did not resolve (the compiler reports it)
    expression: str  # the binding as written ("0" where the block has no binding qualifier)
    count: int  # bindings (and blocks) it takes: its array size, else 1
    where: str  # glsl/<file>:<line>


def _kept_code(source: Source):
    """The code the preprocessor keeps of ``source``: (text, line origins, macros).

    Disabled ``#if`` blocks and directives become empty lines and ``//`` comments are removed,
    so that line k of the text comes from ``origins[k]``, a (file id, line) pair.
    """
    conditionals, kept, origins = Conditionals(), [], []
    file_id, number = 0, 0
    for line in source.text.splitlines():
        number += 1
        origins.append((file_id, number))
        directive = parse_directive(line) if "#" in line else None  # (a directive starts with '#')
        if directive is not None:
            try:
                handled = conditionals.apply(directive)
            except ShaderError as exc:
                where = "%s:%d" % line_origin(file_id * LINE_STRIDE + number, source.files)
                raise ShaderError(f"{where}: {exc}") from None
            # #line N [id] (line_directive), read in disabled blocks too: an include inside a disabled
            # #if returns to its file there
            words = directive.argument.split()
            if not handled and directive.name == "line" and words[:1] and words[0].isdigit():
                encoded, number = divmod(int(words[0]), LINE_STRIDE)
                file_id = encoded or (int(words[1]) if words[1:2] and words[1].isdigit() else file_id)
                number -= 1
            kept.append("")
            continue
        kept.append(line.split("//", 1)[0] if conditionals.active else "")  # GLSL has no string literals
    try:
        conditionals.close()
    except ShaderError as exc:
        raise ShaderError(f"glsl/{source.files[0] if source.files else '<source>'}: {exc}") from None
    text = _BLOCK_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), "\n".join(kept))
    return text, origins, conditionals.macros


def storage_blocks(source: Source) -> list:
    """The storage-buffer blocks ``source`` declares outside disabled ``#if`` blocks, with their bindings.

    A binding is an integer constant expression over the source's defines (the layout
    constants of :mod:`glvol.gl.layout` where the source does not define them) or a literal.
    """
    text, origins, macros = _kept_code(source)
    macros = {**{k: str(v) for k, v in layout.ALL.items() if isinstance(v, int)}, **macros}
    blocks = []
    for m in _BUFFER_BLOCK.finditer(text):
        start = max(text.rfind(";", 0, m.start()), text.rfind("}", 0, m.start())) + 1
        expression = "0"  # GLSL 4.30 section 4.4.5: a block without a binding qualifier is bound to 0
        for qualifiers in _LAYOUT.findall(text[start:m.start()]):
            for qualifier in qualifiers.split(","):
                binding = _BINDING.match(qualifier)
                expression = " ".join(binding.group(1).split()) if binding else expression
        end = text.find("}", m.end())
        array = _BLOCK_ARRAY.match(text, end + 1) if end >= 0 else None
        try:
            value = evaluate(expression, macros)
            count = evaluate(array.group(1), macros) if array else 1
        except ShaderError:  # not a constant glvol can read: the driver's compile error names it
            value, count = None, 1
        file_id, line = origins[text.count("\n", 0, m.start())]
        where = "%s:%d" % line_origin(file_id * LINE_STRIDE + line, source.files)
        blocks.append(StorageBlock(m.group(1), value, expression, count, where))
    return blocks


def check_storage_limits(info, stages) -> None:
    """Refuse a program whose storage blocks exceed the device's limits, in one line.

    Parameters
    ----------
    info : mapping
        moderngl's ``ctx.info`` (a limit it lacks is not checked).
    stages : sequence of (stage, Source)
        ``stage`` is a key of :data:`STAGE_BLOCK_LIMITS`.

    Raises
    ------
    DeviceLimitError
        A binding at or above GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS, more blocks in a stage than
        its GL_MAX_<STAGE>_SHADER_STORAGE_BLOCKS, or in all stages than
        GL_MAX_COMBINED_SHADER_STORAGE_BLOCKS. Blocks are counted as declared: a driver may
        drop a block the code never reads, so this is the worst case of what it counts.
    """
    bindings, combined, total = info.get(BINDING_LIMIT), info.get(COMBINED_BLOCK_LIMIT), 0
    for stage, source in stages:
        blocks = storage_blocks(source)
        for block in blocks:
            if bindings is not None and block.binding is not None and block.binding + block.count > bindings:
                used = block.binding if block.count == 1 else f"{block.binding}..{block.binding + block.count - 1}"
                named = "" if block.expression == str(block.binding) else f" ({block.expression})"
                raise DeviceLimitError(
                    f"{block.where}: storage block {block.name} uses binding {used}{named}, but this device has "
                    f"{BINDING_LIMIT} = {bindings} (bindings 0 to {int(bindings) - 1})")
        count, limit = sum(b.count for b in blocks), info.get(STAGE_BLOCK_LIMITS[stage])
        if limit is not None and count > limit:
            raise DeviceLimitError(
                f"{f'glsl/{source.files[0]}' if source.files else '<source>'}: the {stage} shader "
                f"declares {count} storage blocks ({', '.join(b.name for b in blocks)}), but this device has "
                f"{STAGE_BLOCK_LIMITS[stage]} = {limit}")
        total += count
    if combined is not None and total > combined:
        names = ", ".join(f"glsl/{s.files[0]}" if s.files else "<source>" for _, s in stages)
        raise DeviceLimitError(f"{names}: the program declares {total} storage blocks in all stages, but this "
                               f"device has {COMBINED_BLOCK_LIMIT} = {combined}")


def _stamps(root: Path, files: tuple) -> tuple:
    return tuple((root / f).stat().st_mtime_ns for f in files)


class ProgramCache:
    """Compiled programs of one context, keyed by the hash of their final sources."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._programs = {}
        self._sources = {}  # (root, entry, defines) -> (Source, file modification times)
        self.compiles = 0

    def _assemble(self, entry: str, defines) -> Source:
        """``assemble(entry, defines)``, reused while none of its files changed (assembly reads every include)."""
        key = (GLSL_ROOT, entry, tuple(sorted(dict(defines or {}).items())))
        hit = self._sources.get(key)
        if hit is not None and hit[1] == _stamps(GLSL_ROOT, hit[0].files):
            return hit[0]
        src = assemble(entry, defines)
        self._sources[key] = (src, _stamps(GLSL_ROOT, src.files))
        return src

    @staticmethod
    def key(*sources: Source) -> str:
        h = hashlib.sha256()
        for s in sources:
            h.update(s.text.encode())
            h.update(b"\0")
        return h.hexdigest()

    def compute(self, entry: str, defines=None):
        src = self._assemble(entry, defines)
        return self._get((src,), lambda: self.ctx.compute_shader(src.text), ("compute",)), src

    def compute_source(self, text: str, name: str = "<generated>"):
        """A compute program from a complete source text that is not assembled from ``glsl/``
        (generated code, e.g. glvol.ad's adjoints), cached by the same hash as the others."""
        src = Source(text, (name,))
        return self._get((src,), lambda: self.ctx.compute_shader(text), ("compute",)), src

    def graphics(self, vertex: str, fragment: str, defines_vertex=None, defines_fragment=None):
        vs, fs = self._assemble(vertex, defines_vertex), self._assemble(fragment, defines_fragment)
        build = lambda: self.ctx.program(vertex_shader=vs.text, fragment_shader=fs.text)  # noqa: E731
        return self._get((vs, fs), build, ("vertex", "fragment")), (vs, fs)

    def _get(self, sources, build, stages):
        k = self.key(*sources)
        if k not in self._programs:
            check_storage_limits(self.ctx.info, tuple(zip(stages, sources)))  # once per compile
            try:
                self._programs[k] = build()
            except Exception as exc:  # moderngl raises its own Error type with the driver log
                names = ", ".join(f"glsl/{s.files[0]}" if s.files else "<source>" for s in sources)
                raise ShaderError(f"compiling {names} failed:\n" + map_error_log(str(exc), sources)) from exc
            self.compiles += 1
        return self._programs[k]


def frozen(defines: dict) -> MappingProxyType:
    """A read-only copy of a specialization record."""
    return MappingProxyType(dict(sorted(defines.items())))
