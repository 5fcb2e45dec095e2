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
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from ..errors import ShaderError
from . import layout
from .preprocess import line_directive, line_origin, parse_directive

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
        return self._get((src,), lambda: self.ctx.compute_shader(src.text)), src

    def compute_source(self, text: str, name: str = "<generated>"):
        """A compute program from a complete source text that is not assembled from ``glsl/``
        (generated code, e.g. glvol.ad's adjoints), cached by the same hash as the others."""
        src = Source(text, (name,))
        return self._get((src,), lambda: self.ctx.compute_shader(text)), src

    def graphics(self, vertex: str, fragment: str, defines_vertex=None, defines_fragment=None):
        vs, fs = self._assemble(vertex, defines_vertex), self._assemble(fragment, defines_fragment)
        return self._get((vs, fs), lambda: self.ctx.program(vertex_shader=vs.text, fragment_shader=fs.text)), (vs, fs)

    def _get(self, sources, build):
        k = self.key(*sources)
        if k not in self._programs:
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
