"""The code a GLSL compiler keeps of an assembled source, so tests can ask what a specialized program contains.

The assembler splices every include textually; conditional compilation is
:class:`glvol.gl.preprocess.Conditionals`, the one glvol.ad's parser uses too. Lines in disabled
blocks, directives and ``//`` comments are dropped.
"""
from __future__ import annotations

from glvol.gl.preprocess import Conditionals, parse_directive


def active_source(text: str) -> str:
    """The code lines of ``text`` outside disabled conditional blocks; directives and // comments removed."""
    conditionals = Conditionals()
    out = []
    for line in text.splitlines():
        directive = parse_directive(line)
        if directive is not None:
            conditionals.apply(directive)  # other directives (#version, #line, #error) do not change the code
            continue
        code = line.split("//", 1)[0]  # GLSL has no string literals
        if conditionals.active and code.strip():
            out.append(code)
    conditionals.close()
    return "\n".join(out)
