"""Volumes: a 3D scalar array on a regular grid and its placement in millimetres."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SceneError
from .transform import as_affine

SUPPORTED_DTYPES = (np.uint8, np.uint16, np.int16, np.float32)


@dataclass(eq=False)
class Volume:
    """A scalar volume ``data[i, j, k]`` with voxel centres at integer indices.

    Parameters
    ----------
    data : (nx, ny, nz) uint8 | uint16 | int16 | float32
        Voxel values (index order i, j, k as in NIfTI). Other integer types are
        converted when lossless; NaN and Inf are rejected.
    spacing : (3,) float, mm, optional
        Voxel size along i, j, k. Default 1 mm. Not allowed together with
        ``object_from_voxel`` (which already contains the spacing).
    object_from_voxel : (4, 4) float, optional
        Affine from voxel indices to the volume's object frame in mm (a NIfTI
        affine). Default ``diag(spacing)``.
    name : str
        Used in messages and logs.
    patient_frame : {"RAS", None}
        ``"RAS"`` when ``object_from_voxel`` maps into glvol's RAS+ patient frame
        (:mod:`glvol.io.orientation`; the readers set it when the file states its
        frame); None when the orientation is not known.

    The volume occupies the box ``[-0.5, n - 0.5]`` in voxel coordinates (whole
    voxels), which is its default boundary.
    """

    data: np.ndarray
    spacing: tuple = None
    object_from_voxel: np.ndarray = None
    name: str = "volume"
    patient_frame: str = None
    _range: tuple = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self.data = _coerce_data(self.data, self.name)
        if self.patient_frame not in (None, "RAS"):
            raise SceneError(f"volume {self.name!r}: patient_frame must be 'RAS' or None, got {self.patient_frame!r}")
        if self.object_from_voxel is not None and self.spacing is not None:
            raise SceneError(
                f"volume {self.name!r}: give either spacing or object_from_voxel, not both "
                "(the affine already contains the spacing)"
            )
        if self.object_from_voxel is None:
            sp = np.asarray(1.0 if self.spacing is None else self.spacing, dtype=np.float64).reshape(-1)
            if sp.size == 1:
                sp = np.repeat(sp, 3)
            if sp.shape != (3,):
                raise SceneError(f"volume {self.name!r}: spacing must be one number or three (mm), got {np.asarray(self.spacing).tolist()}")
            if not np.all(np.isfinite(sp)) or np.any(sp <= 0):
                raise SceneError(f"volume {self.name!r}: spacing must be positive and finite, got {sp.tolist()}")
            self.object_from_voxel = np.diag([sp[0], sp[1], sp[2], 1.0])
        self.object_from_voxel = as_affine(self.object_from_voxel, f"volume {self.name!r} object_from_voxel")
        self.spacing = tuple(float(s) for s in np.linalg.norm(self.object_from_voxel[:3, :3], axis=0))

    @property
    def shape(self) -> tuple:
        return self.data.shape

    @property
    def voxel_from_object(self) -> np.ndarray:
        return np.linalg.inv(self.object_from_voxel)

    @property
    def min_spacing(self) -> float:
        return min(self.spacing)

    @property
    def value_range(self) -> tuple:
        """(min, max) of the data, computed once; max > min always (a constant volume gets min + 1)."""
        if self._range is None:
            lo, hi = float(self.data.min()), float(self.data.max())
            self._range = (lo, hi if hi > lo else lo + 1.0)
        return self._range

    def normalized(self) -> np.ndarray:
        """Data mapped linearly from value_range to [0, 1], float32."""
        lo, hi = self.value_range
        return ((self.data.astype(np.float32) - np.float32(lo)) / np.float32(hi - lo)).astype(np.float32)

    def box_corners_voxel(self) -> tuple:
        """(lo, hi) corners of the volume's box in voxel coordinates."""
        n = np.asarray(self.shape, dtype=np.float64)
        return np.full(3, -0.5), n - 0.5

    @classmethod
    def load(cls, path, spacing=None, name=None, series=None) -> "Volume":
        """Load a volume file or DICOM folder through :func:`glvol.io.load_volume` (every format glvol reads)."""
        from ..io import load_volume

        return load_volume(path, spacing=spacing, name=name, series=series)


def _coerce_data(data, name) -> np.ndarray:
    a = np.asarray(data)
    if a.ndim != 3:
        raise SceneError(f"volume {name!r}: expected a 3D array, got shape {a.shape}")
    if min(a.shape) < 1:
        raise SceneError(f"volume {name!r}: empty array of shape {a.shape}")
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    if a.dtype.kind == "f":
        with np.errstate(over="ignore"):
            stored = np.ascontiguousarray(a, dtype=np.float32)
        if not np.all(np.isfinite(stored)):  # checked after the cast: float64 beyond 3.4e38 becomes Inf
            bad = int(np.count_nonzero(~np.isfinite(stored)))
            raise SceneError(f"volume {name!r}: {bad} NaN/Inf voxels (or values beyond float32's "
                             "range +-3.4e38); replace them before rendering")
        return stored
    if a.dtype in SUPPORTED_DTYPES:
        return np.ascontiguousarray(a)
    if a.dtype.kind in "iu":
        lo, hi = int(a.min()), int(a.max())
        for target in (np.uint8, np.uint16, np.int16):
            info = np.iinfo(target)
            if info.min <= lo and hi <= info.max:
                return np.ascontiguousarray(a, dtype=target)
        if max(abs(lo), abs(hi)) > 2**24:
            raise SceneError(
                f"volume {name!r}: integer values {lo}..{hi} do not fit float32 exactly; rescale them "
                "(glvol stores uint8, uint16, int16 or float32)"
            )
        return np.ascontiguousarray(a, dtype=np.float32)
    raise SceneError(f"volume {name!r}: unsupported dtype {a.dtype} (use uint8, uint16, int16 or float32)")
