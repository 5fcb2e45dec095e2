"""The versioned IR of glvol.ad: one value per assignment (:class:`Ver`), statements that read versions.

The lowerer (:mod:`glvol.ad.lower`) turns a function's AST into a list of these statements;
the emitter (:mod:`glvol.ad.emit`) writes its forward sweep and its reverse sweep. Each
statement knows the versions it ``reads``, which drives the dead-code elimination of the
forward sweep.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import syntax as S
from .types import is_float


@dataclass(eq=False)
class Ver:
    """One value of one variable: a GLSL local (or uniform, or parameter) assigned once."""

    name: str
    type: str
    varied: bool
    order: int
    syms: list = field(default_factory=list)
    accumulating: bool = False  # an accumulator updated in place inside a loop

    @property
    def adj(self):
        """The name of its adjoint, ``d_<name>``."""
        return "d_" + self.name

    @property
    def active(self):
        """Whether it carries a derivative: a float value that depends on a differentiated uniform."""
        return self.varied and is_float(self.type)


@dataclass(eq=False)
class VerRef(S.Node):
    """An expression that is an existing version (a hoisted call's result, the current value of a variable)."""

    ver: Ver


@dataclass(eq=False)
class IRAssign:
    """A version defined by one assignment; ``comps`` are its sympy components (None: not a float).

    ``decl=False`` marks the copy into an if/else join version, declared by its :class:`IRDeclare`.
    """

    ver: Ver
    comps: list | None
    fwd: list  # GLSL lines
    reads: set
    line: int
    decl: bool = True


@dataclass(eq=False)
class IRAccum:
    """An in-place ``+=`` / ``-=`` of a loop accumulator; ``comps`` are the increment's components."""

    ver: Ver
    comps: list
    fwd: list
    reads: set
    line: int


@dataclass(eq=False)
class IRDeclare:
    """A version declared without a value (an uninitialized local, or the join version of an if/else)."""

    ver: Ver
    line: int
    reads: set = field(default_factory=set)


@dataclass(eq=False)
class IRCall:
    """A hoisted call of a helper function or of ``texture()`` (``sampler`` set), with its argument versions."""

    ver: Ver
    fn: str
    args: list  # (Ver or None, text)
    fwd: list
    reads: set
    line: int
    sampler: str | None = None


@dataclass(eq=False)
class IROutput:
    """A write of one element of an output array, ``array[index] = comps[0]``."""

    array: str
    index: str
    comps: list
    reads: set
    line: int


@dataclass(eq=False)
class IRIf:
    """An if/else on the bool version ``cond``; each branch ends by copying into the join versions."""

    cond: Ver
    then: list
    other: list
    line: int
    reads: set = field(default_factory=set)


@dataclass(eq=False)
class IRFor:
    """A counted loop with its accumulators and its carried variables (``(version, taped)``)."""

    counter: Ver
    start: str
    end: str  # exclusive bound text
    step: int
    body: list
    accum: list  # Vers updated in place
    carried: list  # (L Ver, taped)
    trip: int | None
    start_value: int | None
    reads: set
    line: int
    header_line: str = ""


@dataclass(eq=False)
class IRGuard:
    """A guard ``if (cond) return;`` at the top of main."""

    cond: str
    reads: set
    line: int


@dataclass(eq=False)
class IRBack:
    """At the end of a loop body: the carried variable ``ver`` takes this iteration's last version ``src``."""

    ver: Ver  # the loop-carried variable
    src: Ver
    line: int

    @property
    def reads(self):
        return {self.src}

