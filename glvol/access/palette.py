"""The colours of the path-safety views (thesis 6.2.4): one scheme for the 3D view, the MPR slices and
the area-safety contours.

"We assign the green color to the very safe paths, yellow to the medium-safe paths, and red to
extremely dangerous paths (the blue-to-yellow color scheme can be used for color-blind users ...)."
The classes are those of :mod:`glvol.access.classes` (SVV ≥ 90 % safe, < 50 % unsafe; the blocking
kinds take explicit thresholds). The blue-yellow preset keeps the two hues that the common colour
vision deficiencies (deutan, protan) still tell apart, with a light grey between them.
"""
from __future__ import annotations

import numpy as np

from .. import validation
from ..errors import ValidationError
from . import classes
from .kinds import ValueKind

#: Class colours (RGB in [0, 1]) by preset: safe, medium, unsafe.
PRESETS = {
    "traffic": ((0.10, 0.75, 0.20), (1.00, 0.85, 0.10), (0.90, 0.15, 0.10)),
    "blue_yellow": ((0.15, 0.35, 0.95), (0.80, 0.80, 0.80), (1.00, 0.85, 0.00)),
}


def class_colours(preset: str = "traffic") -> np.ndarray:
    """(3, 3) RGB of the safe, medium and unsafe class (rows indexed by the class codes)."""
    return np.asarray(PRESETS[validation.choice(preset, "colour preset", tuple(PRESETS))], dtype=np.float64)


def thresholds_for(kind: ValueKind, safe=None, unsafe=None) -> tuple:
    """(safe, unsafe) class thresholds of a kind: SVV's defaults (90 %, 50 %), or explicit ones for the
    blocking kinds (safe below ``safe``, unsafe above ``unsafe``)."""
    if kind.safe_is_high:
        return (classes.SVV_SAFE if safe is None else safe, classes.SVV_UNSAFE if unsafe is None else unsafe)
    if safe is None or unsafe is None:
        raise ValidationError(f"{kind.name.upper()} has no natural scale ({kind.unit}); give its class thresholds "
                              "(safe below, unsafe above)")
    return safe, unsafe


def classes_of(kind: ValueKind, values, safe=None, unsafe=None) -> np.ndarray:
    """Safety classes of values of ``kind`` (NaN: :data:`glvol.access.classes.OUTSIDE`)."""
    safe, unsafe = thresholds_for(kind, safe, unsafe)
    if kind.safe_is_high:
        return classes.svv_classes(values, safe, unsafe)
    return classes.blocking_classes(values, safe, unsafe)


def transfer_points(kind: ValueKind, preset: str = "traffic", opacity=(0.6, 0.3, 0.0), safe=None, unsafe=None,
                    outside: float = -1.0) -> np.ndarray:
    """(m, 5) ``[value, r, g, b, alpha]`` rows of a transfer function that paints each class in its colour
    with its opacity (safe, medium, unsafe; 0 removes a class, as in 6.2.4), and ``outside`` (the value
    written outside the ROI, below every value) transparent.

    The class edges are a hundredth of the class width wide (the TF is piecewise linear)."""
    alpha = validation.vector(opacity, "class opacities", lo=0.0, hi=1.0)
    rgb = class_colours(preset)
    safe, unsafe = thresholds_for(kind, safe, unsafe)
    if kind.safe_is_high:  # unsafe < unsafe-threshold <= medium < safe-threshold <= safe
        lo, hi = 0.0, max(100.0, safe)
        ramp = [(lo, classes.UNSAFE), (unsafe, classes.MEDIUM), (safe, classes.SAFE)]
    else:  # safe < safe-threshold <= medium <= unsafe-threshold < unsafe
        lo, hi = 0.0, max(2.0 * unsafe, unsafe + 1.0)
        ramp = [(lo, classes.SAFE), (safe, classes.MEDIUM), (unsafe, classes.UNSAFE)]
    width = 0.01 * max(abs(safe - unsafe), 1e-6)
    rows = [[outside, 0.0, 0.0, 0.0, 0.0], [lo - width, 0.0, 0.0, 0.0, 0.0]]
    for i, (start, code) in enumerate(ramp):
        end = ramp[i + 1][0] - width if i + 1 < len(ramp) else hi
        rows.append([start, *rgb[code], alpha[code]])
        rows.append([end, *rgb[code], alpha[code]])
    p = np.asarray(rows, dtype=np.float64)
    keep = np.concatenate([[True], np.diff(p[:, 0]) > 0])
    return p[keep]
