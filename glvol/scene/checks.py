"""Arguments of the public scene constructors, checked once at the boundary.

Every scene object (:class:`Leaf`, :class:`Scene`, :class:`CSGNode`, :class:`Mesh` and its
primitives, :class:`TransferFunction`, :class:`Material`, :class:`Surface`, :class:`Phong`,
:class:`Light`, :class:`Camera`) passes its arguments through these functions before numpy
sees them. A string, ``None`` or an object of the wrong type is then a one-line
:class:`~glvol.errors.SceneError` that names the argument, shows the value and says what it
must be, instead of numpy's ``TypeError`` / ``ValueError`` or an ``AttributeError`` deep in a
renderer. The rules are those of :class:`~glvol.render.RenderOptions` and of the scene files:

* ``True`` and ``False`` are not numbers, and only they (and ``numpy.bool_``) are flags: the
  string ``"no"`` is not false;
* an integer argument takes no float, not even ``2.0``; a number must be finite;
* arrays must hold numbers (integer or float dtype); a nested list that is ragged, or holds
  strings or ``None``, is refused with its shape or type.
"""
from __future__ import annotations

import numbers

import numpy as np

from ..errors import SceneError

#: Longest value shown in a message; longer ones are cut with "...".
SHOWN_CHARS = 80


def shown(value) -> str:
    """``value`` for a message: one line, at most :data:`SHOWN_CHARS`, with its type.

    Small arrays are shown as lists, large ones by dtype and shape; the repr of other objects
    is flattened to one line (a Leaf's repr holds numpy arrays, which print on several lines).
    """
    if isinstance(value, np.ndarray):
        text = repr(value.tolist()) if value.size <= 12 else f"<{value.dtype} array of shape {value.shape}>"
    elif isinstance(getattr(value, "name", None), str) and not isinstance(value, (str, bytes, list, tuple, dict)):
        return f"{type(value).__name__} {value.name!r}"  # a scene object: its kind and name, not its arrays
    else:
        try:
            text = repr(value)
        except Exception as exc:  # a broken __repr__ must not hide the real error
            text = f"<unprintable {type(value).__name__}: {type(exc).__name__}>"
    text = " ".join(text.split())
    if len(text) > SHOWN_CHARS:
        text = text[: SHOWN_CHARS - 3] + "..."
    return f"{text} ({type(value).__name__})"


def one_line(text: str) -> str:
    """``text`` with its control characters escaped (a newline as ``\\n``): a path or a library's
    message inside a glvol message keeps it on one line."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def range_text(lo, hi, lo_open=False, hi_open=False) -> str:
    """Bounds in words: ``"in (0, 180)"``, ``">= 0"``, ``"< 1"``; ``""`` when unbounded (the scene files' too)."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


def _spaced(text: str) -> str:
    return f" {text}" if text else ""


def _in_range(x, lo, hi, lo_open, hi_open) -> bool:
    above = lo is None or (x > lo if lo_open else x >= lo)
    below = hi is None or (x < hi if hi_open else x <= hi)
    return bool(above and below)


def _scalar(value, kinds: str):
    """A 0-d numpy array of a dtype kind in ``kinds`` as its scalar (``arr.sum()`` of a 0-d slice), else ``value``."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in kinds:
        return value[()]
    return value


def is_number(value) -> bool:
    """A real number that is not a bool (Python or numpy scalars, 0-d arrays; not strings)."""
    value = _scalar(value, "iuf")
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def number(value, what: str, lo=None, hi=None, lo_open=False, hi_open=False, unit="") -> float:
    """A finite real number, optionally within bounds, as a float."""
    rng = _spaced(range_text(lo, hi, lo_open, hi_open))
    rng += (f" {unit}" if rng else f" ({unit})") if unit else ""
    if not is_number(value):
        raise SceneError(f"{what} must be a number{rng}, got {shown(value)}")
    try:
        x = float(_scalar(value, "iuf"))
    except OverflowError:  # an int beyond float64 (10**400)
        x = np.inf
    if not np.isfinite(x):
        raise SceneError(f"{what} must be a finite number{rng}, got {x:g}")
    if not _in_range(x, lo, hi, lo_open, hi_open):
        raise SceneError(f"{what} must {'lie' if rng.startswith(' in') else 'be'}{rng}, got {x:g}")
    return x


def integer(value, what: str, lo=None, hi=None) -> int:
    """An integer (Python or numpy; not a float, not a bool) in [lo, hi], as an int."""
    rng = f" in {lo}..{hi}" if lo is not None and hi is not None else _spaced(range_text(lo, hi))
    value = _scalar(value, "iu")
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        raise SceneError(f"{what} must be an integer{rng}, got {shown(value)}")
    x = int(value)
    if not _in_range(x, lo, hi, False, False):
        raise SceneError(f"{what} must {'lie' if rng.startswith(' in') else 'be'}{rng}, got {x}")
    return x


def flag(value, what: str) -> bool:
    """True or False (``numpy.bool_`` too); anything else, "no" and 0 included, is refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise SceneError(f"{what} must be True or False, got {shown(value)}")
    return bool(value)


def name(value, what: str) -> str:
    """A name: a string (used in messages, logs and the scene files' namespaces)."""
    if not isinstance(value, str):
        raise SceneError(f"{what} must be a string, got {shown(value)}")
    return value


def choice(value, what: str, options) -> str:
    """One of the strings ``options``."""
    if not isinstance(value, str) or value not in options:
        raise SceneError(f"{what} must be one of {tuple(options)}, got {shown(value)}")
    return value


def instance(value, what: str, types, fix: str = "", optional: bool = False):
    """``value`` itself when it is one of ``types`` (or None when ``optional``); ``fix`` says how to make one."""
    if (value is None and optional) or isinstance(value, types):
        return value
    types = types if isinstance(types, tuple) else (types,)
    wanted = " or ".join(t.__name__ for t in types) + (" or None" if optional else "")
    raise SceneError(f"{what} must be a {wanted}, got {shown(value)}" + (f"; {fix}" if fix else ""))


def real_array(value, what: str, expected: str) -> np.ndarray:
    """``value`` as a float64 array, refusing what is not numbers (``expected`` names the shape wanted).

    Integer and float dtypes pass; bools, strings, ``None``, complex numbers and ragged nested
    lists are refused; non-finite entries are refused too.
    """
    try:
        a = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as exc:  # a ragged nested list, an odd __array__
        raise SceneError(f"{what} must be {expected}, got {shown(value)}") from exc
    if a.dtype.kind not in "iuf":
        raise SceneError(f"{what} must be {expected}, got {shown(value)}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise SceneError(f"{what} must be finite: {bad} NaN/Inf entries in {shown(value)}")
    return a


def vector(value, what: str, n: int = 3, lo=None, hi=None, broadcast=False) -> np.ndarray:
    """``n`` finite numbers (a list, tuple or array; ``broadcast``: one number for all ``n``) as a float64 array."""
    rng = _spaced(range_text(lo, hi))
    expected = f"{n} numbers{rng}" + (" (or one for all)" if broadcast else "")
    a = real_array(value, what, expected)
    if a.ndim > 1 or not (a.size == n or (broadcast and a.size == 1)):
        raise SceneError(f"{what} must be {expected}, got {shown(value)}")
    v = np.broadcast_to(a.reshape(-1), (n,)).copy()
    if not all(_in_range(x, lo, hi, False, False) for x in v):
        raise SceneError(f"{what} must be {expected}, got {v.tolist()}")
    return v


def items(value, what: str, types, fix: str) -> list:
    """A list (or tuple, or other non-string iterable) of ``types`` as a list; ``fix`` for one item given bare."""
    types = types if isinstance(types, tuple) else (types,)
    if isinstance(value, types):
        raise SceneError(f"{what} must be a list, got a single {type(value).__name__}; {fix}")
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
        raise SceneError(f"{what} must be a list of {' or '.join(t.__name__ for t in types)}, got {shown(value)}")
    out = list(value)
    for i, x in enumerate(out):
        if not isinstance(x, types):
            raise SceneError(f"{what}[{i}] must be a {' or '.join(t.__name__ for t in types)}, got {shown(x)}")
    return out
