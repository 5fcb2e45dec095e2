"""Task keys: a hash of everything a task's result depends on.

A batch's tasks are pure functions of their inputs (seeds included), so the SHA-256 of a
canonical form of those inputs names the result: a rerun finds a result under the same key and
skips the task; a changed input gives a new key and the task runs again. Results are written
atomically (:func:`glvol.io.files.atomic_output`), so a result that exists under its key is whole.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

#: Bumped when a task's output changes for the same inputs (a renderer fix): old results no longer match.
KEY_VERSION = 1


def array_digest(array) -> str:
    """SHA-256 (hex) of an array's dtype, shape and bytes (C order)."""
    a = np.ascontiguousarray(array)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def _canonical(value):
    """``value`` as JSON-able data with one spelling per value (arrays by digest, floats by repr)."""
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        return {"array": array_digest(value)}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))  # repr round-trips: 0.1 and 0.1000000000000001 differ
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"task_key: cannot hash a {type(value).__name__} ({value!r}); give numbers, strings, arrays, "
                    "lists or dicts")


def task_key(kind: str, inputs: dict) -> str:
    """The key of a task: SHA-256 (hex, 64 characters) of its kind, :data:`KEY_VERSION` and inputs.

    Parameters
    ----------
    kind : str
        What the task computes ("drr-shard", "registration-start"); tasks of different kinds never share a key.
    inputs : dict
        Everything the result depends on: numbers, strings, arrays (hashed by content), lists, dicts.
    """
    text = json.dumps([kind, KEY_VERSION, _canonical(inputs)], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
