"""Reading back what ``glvol access path-safety`` wrote: its NIfTI volumes and ``summary.json``.

A folder holds ``<kind>.nii.gz`` per value kind (float32 on the output grid, its ``world_from_voxel``
as the affine, ``outside_roi_value`` outside the ROI sphere) and ``summary.json``
(``glvol.access.path_safety/1``: the grid's ROI centre and radius, the kinds). :func:`load_path_safety`
turns them back into :class:`~glvol.access.PathSafety` objects (NaN outside the ROI), refusing a grid
that does not match the summary (a map holding NaN is refused by the loader).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import GlvolError
from .grid import OutputGrid
from .kinds import kind_of
from .result import PathSafety

SUMMARY = "summary.json"
FORMAT = "glvol.access.path_safety/1"


def read_summary(folder) -> dict:
    """``summary.json`` of a path-safety folder."""
    path = Path(folder) / SUMMARY
    if not path.is_file():
        raise GlvolError(f"{folder}: no {SUMMARY}; give the output folder of glvol access path-safety")
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise GlvolError(f"{path}: not readable JSON ({exc})") from exc
    if not isinstance(summary, dict) or summary.get("format") != FORMAT:
        raise GlvolError(f"{path}: not a path-safety summary (format {FORMAT!r} expected)")
    return summary


def load_path_safety(folder, kinds=None) -> dict:
    """The path-safety volumes of a folder, kind name -> :class:`PathSafety`.

    Parameters
    ----------
    folder : path
    kinds : sequence of str, optional
        Default every kind the summary lists.

    Raises
    ------
    GlvolError
        No summary, a kind the folder lacks, NaN in a map, a grid that disagrees with the summary.
    """
    from .. import io

    summary = read_summary(folder)
    present = list(summary.get("kinds", {}))
    wanted = present if kinds is None else [kind_of(k).name for k in kinds]
    missing = [k for k in wanted if k not in present]
    if missing:
        raise GlvolError(f"{folder}: no {', '.join(missing)} volume (the folder holds {', '.join(present) or 'none'})")
    g = summary["grid"]
    out = {}
    for name in wanted:
        path = Path(folder) / summary["kinds"][name]["file"]
        volume = io.load_volume(path)
        values = np.asarray(volume.data, dtype=np.float64)
        if list(values.shape) != list(g["shape"]):
            raise GlvolError(f"{path}: shape {values.shape} differs from the summary's grid {tuple(g['shape'])}")
        grid = OutputGrid(tuple(values.shape), volume.object_from_voxel, g["roi_centre_mm"], g["roi_radius_mm"])
        roi = grid.in_roi()  # NaN anywhere in the file is refused by the loader (glvol.scene.Volume)
        out[name] = PathSafety(kind_of(name), np.where(roi, values, np.nan), grid)
    return out
