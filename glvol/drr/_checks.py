"""Boundary checks shared by the DRR modules: coerce once, reject with the offending value."""
from __future__ import annotations

import json
import numbers
import os

import numpy as np

from ..errors import SceneError

#: Largest deviation of ``RᵀR`` from the identity (and of det R from 1) accepted for a rotation.
RIGID_TOLERANCE = 1e-9


def positive_int(value, what: str) -> int:
    """A positive integer (bools and non-integral floats rejected)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SceneError(f"{what}: expected a positive integer, got {value!r}")
    if not float(value).is_integer() or value < 1:
        raise SceneError(f"{what}: expected a positive integer, got {value!r}")
    return int(value)


def finite_float(value, what: str, positive: bool = False) -> float:
    """A finite real number (bools and strings rejected), optionally > 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SceneError(f"{what}: expected a finite number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or (positive and v <= 0.0):
        raise SceneError(f"{what}: expected a {'positive ' if positive else ''}finite number, got {value!r}")
    return v


def vector(value, n: int, what: str, positive: bool = False) -> np.ndarray:
    """A (n,) float64 vector of finite (optionally positive) numbers."""
    if isinstance(value, (str, bytes)) or isinstance(value, bool):
        raise SceneError(f"{what}: expected {n} numbers, got {value!r}")
    try:
        items = list(np.asarray(value, dtype=object).reshape(-1))
    except (TypeError, ValueError):
        raise SceneError(f"{what}: expected {n} numbers, got {value!r}") from None
    if np.ndim(value) != 1 or len(items) != n:
        raise SceneError(f"{what}: expected {n} numbers, got {value!r}")
    return np.array([finite_float(v, what, positive) for v in items], dtype=np.float64)


def rigid_matrix(value, what: str) -> np.ndarray:
    """A (4, 4) rigid transform: orthonormal rotation with det +1, translation, last row [0, 0, 0, 1]."""
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{what}: expected a (4, 4) matrix of numbers, got {value!r}") from None
    if m.shape != (4, 4):
        raise SceneError(f"{what}: expected a (4, 4) matrix, got shape {m.shape}: {value!r}")
    if not np.all(np.isfinite(m)):
        raise SceneError(f"{what}: contains NaN or Inf: {m.tolist()}")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=RIGID_TOLERANCE):
        raise SceneError(f"{what}: last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    r = m[:3, :3]
    err = float(np.max(np.abs(r.T @ r - np.eye(3))))
    det = float(np.linalg.det(r))
    if err > RIGID_TOLERANCE or abs(det - 1.0) > RIGID_TOLERANCE:
        raise SceneError(
            f"{what}: the 3x3 part must be a rotation (orthonormal, det +1); "
            f"max |RᵀR - I| = {err:.3g}, det = {det:.6g}: {m.tolist()}")
    return m


def strict_keys(data, required: set, optional: set, what: str) -> None:
    """Reject a non-dict, unknown keys and missing keys, naming them."""
    if not isinstance(data, dict):
        raise SceneError(f"{what}: expected a JSON object, got {type(data).__name__}: {data!r}")
    unknown = sorted(set(data) - required - optional)
    if unknown:
        raise SceneError(f"{what}: unknown key(s) {unknown}; known: {sorted(required | optional)}")
    missing = sorted(required - set(data))
    if missing:
        raise SceneError(f"{what}: missing key(s) {missing}")


def check_format(data: dict, expected: str, what: str) -> None:
    if "format" in data and data["format"] != expected:
        raise SceneError(f"{what}: format must be {expected!r}, got {data['format']!r}")


def parse_json(text_or_path, what: str):
    """JSON text, or a path (str / os.PathLike) to a file holding it, parsed."""
    if isinstance(text_or_path, os.PathLike) or (
            isinstance(text_or_path, str) and not text_or_path.lstrip().startswith("{")):
        path = os.fspath(text_or_path)
        if not os.path.exists(path):
            raise SceneError(f"{what}: {path!r} is neither JSON text nor an existing file")
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except UnicodeDecodeError:
            raise SceneError(f"{what}: {path!r} is not a JSON text file (not UTF-8 text)") from None
        except OSError as exc:
            raise SceneError(f"{what}: {path!r} cannot be read: {exc.strerror or exc}") from None
    else:
        text = text_or_path
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{what}: invalid JSON ({exc})") from None


def json_text(data: dict, path=None) -> str:
    """Indented JSON text of ``data``; also written to ``path`` (with a final newline) when given."""
    from ..io.files import atomic_output

    text = json.dumps(data, indent=2)
    if path is not None:
        with atomic_output(path) as tmp:
            tmp.write_text(text + "\n", encoding="utf-8")
    return text
