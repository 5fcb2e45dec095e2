"""Stored values to physical values: one policy for every reader.

Scanners store integers and a linear map (DICOM RescaleSlope/Intercept, NIfTI
scl_slope/scl_inter). When both coefficients are integers, the physical values
(Hounsfield units for a CT) are integers too and are computed in integers, so a CT
stays int16 instead of becoming a float64 copy 4x its size; otherwise they are
computed in float64 and stored as float32. Integers that fit no 16-bit type are
then narrowed (or refused) by :class:`glvol.scene.Volume`.
"""
from __future__ import annotations

import numpy as np


def rescaled(raw: np.ndarray, slope=1.0, intercept=0.0) -> np.ndarray:
    """``raw * slope + intercept`` in the narrowest exact type.

    Parameters
    ----------
    raw : ndarray
        Stored values (any numeric type).
    slope, intercept : float
        The file's linear map; ``None`` or NaN mean 1 and 0 (and slope 0 is taken as 1,
        as nibabel and the DICOM standard's readers do).

    Returns
    -------
    ndarray
        Integer (int16, int32 or int64, the first that holds the result) when ``raw``
        is integer and both coefficients are integers; float32 otherwise.
    """
    slope = 1.0 if slope is None or not np.isfinite(slope) or slope == 0 else float(slope)
    intercept = 0.0 if intercept is None or not np.isfinite(intercept) else float(intercept)
    raw = np.asarray(raw)
    if raw.dtype.kind in "iub" and slope.is_integer() and intercept.is_integer():
        if (slope, intercept) == (1.0, 0.0):
            return raw
        lo, hi = (int(raw.min()), int(raw.max())) if raw.size else (0, 0)
        s, b = int(slope), int(intercept)
        ends = [lo, hi, lo * s + b, hi * s + b]
        target = next(t for t in (np.int16, np.int32, np.int64)
                      if np.iinfo(t).min <= min(ends) and max(ends) <= np.iinfo(t).max)
        data = raw.astype(target)  # then scale in place: no float64 copy of a large CT
        if s != 1:
            data *= target(s)
        data += target(b)
        return data
    if raw.dtype.kind == "f" and (slope, intercept) == (1.0, 0.0):
        return raw
    return (raw.astype(np.float64) * slope + intercept).astype(np.float32)
