"""Render options shared by the renderers, the CLI and the scene files.

Each :class:`RenderOptions` field is declared once, by :func:`option`: its default, its
meaning, its range or choices and where it may be set besides the Python API (a key of
the scene files' ``[render]`` table, a flag of ``glvol render`` / ``demo``). From these
declarations (:data:`OPTIONS`) come the validation of :class:`RenderOptions`, the
``[render]`` reader of :mod:`glvol.scene.io`, the command-line flags of ``cli/main.py``
and the option table in the :class:`RenderOptions` docstring.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from .. import validation
from ..errors import SceneError

MODES = ("composite", "mip")
#: What shadow rays (l1, l2) see of each leaf (docs/rendering-model.md, "Lighting models").
SHADOW_GEOMETRIES = ("boxes", "meshes")
#: Lighting models of volume samples (thesis 3.4; docs/rendering-model.md, "Lighting models").
LIGHTING_MODELS = ("phong", "l1", "l2")
#: Where gradients of shaded / scattering volume samples come from (docs/rendering-model.md, "Phong").
GRADIENT_SOURCES = ("central", "precomputed")
#: What a frame that drops fragments does (beyond K, behind the depth-peeling layer cap).
TRUNCATION_POLICIES = ("warn", "error")

# The value types an option may have, by the annotation of its field, and how messages name them.
_KINDS = {"bool": bool, "int": int, "float": float, "str": str}
_KIND_NAMES = {bool: "True or False", int: "an integer", float: "a number", str: "a string"}


@dataclass(frozen=True)
class OptionSpec:
    """One render option as declared: type, default, range or choices, meaning, where it is set.

    Attributes
    ----------
    name : str
        The :class:`RenderOptions` field (the ``[render]`` key; the flag is ``--name-with-dashes``).
    kind : type
        ``bool``, ``int``, ``float`` or ``str``, from the field's annotation.
    default
        The field's default.
    help : str
        What the option means (the docstring table and the command-line help).
    lo, hi : float or None
        Bounds of a number (None: unbounded on that side); ``lo_open`` / ``hi_open`` exclude them.
        Float options must be finite in any case.
    choices : tuple of str or None
        The values a string option may take.
    unit : str
        Unit of the bounds, shown in messages (``"mm"``, ``"voxels"``).
    symbol : str
        The option's name in the thesis, shown in messages (``"K"``).
    optional : bool
        None is a value too (``help`` says what it means).
    scene_file : bool
        A key of the scene files' ``[render]`` table.
    command_line : bool
        A flag of ``glvol render`` and ``glvol demo``.
    """

    name: str
    kind: type
    default: object
    help: str
    lo: float = None
    hi: float = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = None
    unit: str = ""
    symbol: str = ""
    optional: bool = False
    scene_file: bool = False
    command_line: bool = False

    def valid_values(self) -> str:
        """The valid values in a few words: ``"in 1..256"``, ``"> 0"``, ``"one of ('phong', 'l1', 'l2')"``."""
        unit = f" {self.unit}" if self.unit else ""
        none = " (or None)" if self.optional else ""
        if self.choices is not None:
            return f"one of {self.choices}{none}"
        if self.kind is bool:
            return "True or False"
        if self.lo is not None and self.hi is not None:
            if self.kind is int:
                return f"in {self.lo}..{self.hi}{unit}{none}"
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"in {left}{self.lo:g}, {self.hi:g}{right}{unit}{none}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}{unit}{none}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}{unit}{none}"
        return ("a finite number" if self.kind is float else _KIND_NAMES[self.kind]) + none

    def requirement(self) -> str:
        """What a valid value is, as the predicate of a message: ``"lie in 1..256"``, ``"be > 0"``."""
        valid = self.valid_values()
        return f"lie {valid}" if valid.startswith("in ") else f"be {valid}"

    def check(self, value) -> None:
        """Raise :class:`~glvol.errors.ValidationError` naming the option and ``value`` unless it is valid."""
        if value is None and self.optional:
            return
        label = f"{self.name} ({self.symbol})" if self.symbol else self.name
        if self.choices is not None:
            validation.choice(value, label, self.choices)
        elif self.kind is bool:
            validation.flag(value, label)
        elif self.kind is str:
            validation.name(value, label)
        elif self.kind is int:
            validation.integer(value, label, self.lo, self.hi, self.unit)
        else:
            validation.number(value, label, self.lo, self.hi, self.lo_open, self.hi_open, self.unit)


def option(default, help: str, **spec):
    """A :class:`RenderOptions` field: its default, its meaning and the other :class:`OptionSpec`
    attributes (name, kind and default come from the field itself)."""
    return field(default=default, metadata={"option": dict(help=help, **spec)})


@dataclass(frozen=True)
class RenderOptions:
    """Accuracy/speed knobs of a render.

    Every field is checked on construction (:data:`OPTIONS` holds the declarations); an
    invalid value raises :class:`~glvol.errors.SceneError`. ``scene`` marks the keys of a
    scene file's ``[render]`` table, ``CLI`` the flags of ``glvol render`` / ``glvol demo``
    (``--name-with-dashes``; K and the depth-peeling layer cap share ``--max-layers``).
    """

    step_factor: float = option(1.0, "common step = factor x smallest active voxel edge",
                                lo=0.0, lo_open=True, scene_file=True, command_line=True)
    max_fragments: int = option(64, "K: closest fragments kept per pixel (thesis: 63)",
                                lo=1, hi=256, symbol="K", scene_file=True)
    exact_fragments: bool = option(False, "no K cap (global-memory selection, slow reference)", command_line=True)
    early_termination: float = option(0.99, "stop a ray once its opacity reaches this (1 = off)",
                                      lo=0.0, hi=1.0, lo_open=True, scene_file=True, command_line=True)
    mode: str = option("composite", '"composite" (emission-absorption) or "mip" (maximum intensity projection)',
                       choices=MODES, scene_file=True, command_line=True)
    initial_fragment_capacity: int = option(1 << 20, "node pool size of the first frame (grows on demand)", lo=1)
    fragment_memory_cap: int = option(1 << 30, "bytes the node pool may grow to (and the device SSBO limit)", lo=16)
    max_segment_samples: int = option(1 << 20, "samples per segment, a guard against runaway steps", lo=1)
    exact_volumes: bool = option(False, "refuse to downsample volumes larger than the device allows")
    max_layers: int = option(64, "depth peeling: layers (groups of coincident fragments) per frame", lo=1, hi=1 << 16)
    empty_space_skipping: bool = option(False, "tight boundaries around non-transparent bricks (thesis 3.2.4)",
                                        scene_file=True, command_line=True)
    brick_size: int = option(8, "voxels per brick edge for empty-space skipping", lo=1, hi=256, unit="voxels",
                             scene_file=True, command_line=True)
    lighting: str = option("phong", '"phong" (local, gradient Phong), "l1" (light transport: shadow rays, thesis '
                                    'Eq. 3.5), "l2" (l1 + single scattering, Eq. 3.4)',
                           choices=LIGHTING_MODELS, scene_file=True, command_line=True)
    shadow_step_factor: float = option(1.0, "shadow-ray step = factor x each volume's smallest voxel edge (l1, l2)",
                                       lo=0.0, lo_open=True, scene_file=True, command_line=True)
    shadow_length: float = option(None, "longest shadow ray in mm (None: to the light / out of the scene; l1, l2)",
                                  lo=0.0, unit="mm", optional=True, scene_file=True, command_line=True)
    shadow_geometry: str = option("boxes", '"boxes": a shadow ray (l1, l2) sees each leaf as its box, no CSG; '
                                           '"meshes": its boundary mesh and the CSG tree, through a BVH of every '
                                           "boundary triangle (thesis 2.1, Algorithm 1)",
                                  choices=SHADOW_GEOMETRIES, scene_file=True, command_line=True)
    scatter_g: float = option(0.3, "Henyey-Greenstein asymmetry g (0 isotropic; l2)", lo=-1.0, hi=1.0,
                              symbol="Henyey-Greenstein g", scene_file=True, command_line=True)
    scatter_samples: int = option(15, "most gradient-guided scatter samples per volume sample (l2; thesis 3.4)",
                                  lo=1, hi=15, scene_file=True)
    scatter_radius: float = option(3.0, "voxels to the farthest scatter sample (l2)", lo=0.0, hi=64.0, lo_open=True,
                                   unit="voxels")
    gradients: str = option("central", '"central" (central differences, 6 fetches per sample) or "precomputed" '
                                       "(one fetch of an RGB16F gradient atlas built once per scene: 6 bytes per "
                                       "voxel, 3x the value atlas's memory)",
                            choices=GRADIENT_SOURCES, command_line=True)
    truncation: str = option("warn", '"warn": a frame that drops fragments (beyond K, behind the depth-peeling '
                                     "layer cap) warns (TruncatedImageWarning) and counts its pixels in "
                                     'RenderResult.truncated_pixels; "error": it raises TruncatedImageError',
                             choices=TRUNCATION_POLICIES, scene_file=True, command_line=True)

    def __post_init__(self):
        for spec in OPTIONS.values():
            spec.check(getattr(self, spec.name))

    def with_(self, **changes) -> "RenderOptions":
        """A copy with ``changes`` (field names) applied and checked."""
        unknown = sorted(set(changes) - set(OPTIONS))
        if unknown:
            raise SceneError(f"unknown render options {unknown}; known: {sorted(OPTIONS)}")
        return replace(self, **changes)


#: The declaration of every :class:`RenderOptions` field, in field order.
OPTIONS = {
    f.name: OptionSpec(name=f.name, kind=_KINDS[f.type], default=f.default, **f.metadata["option"])
    for f in fields(RenderOptions)
}


def _options_table() -> str:
    """The RST table of :data:`OPTIONS` for the :class:`RenderOptions` docstring."""
    rows = [("option", "default", "valid", "where", "meaning")]
    for spec in OPTIONS.values():
        where = " ".join(w for w, on in (("scene", spec.scene_file), ("CLI", spec.command_line)) if on)
        rows.append((spec.name, repr(spec.default), "" if spec.kind is bool else spec.valid_values(), where, spec.help))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    rule = "  ".join("=" * w for w in widths)
    lines = [rule, "  ".join(c.ljust(w) for c, w in zip(rows[0], widths)).rstrip(), rule]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows[1:]]
    return "\n".join("    " + line for line in lines + [rule])


if RenderOptions.__doc__ is not None:  # python -OO strips docstrings
    RenderOptions.__doc__ += "\n" + _options_table() + "\n"
