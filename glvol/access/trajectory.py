"""Trajectory scores (thesis Table 6.2): the path safety and the relative area safety of one needle.

A needle is given by its entry point e (on the skin) and its target point t (inside the tumor).

* **Path safety** is "the percentage of volume which can be reached with the chosen path": the
  path-safety volume at the entry point, sampled trilinearly in world mm (SVV: the share of the
  target's facing surface reachable from e without a significant blocker, Eq. 6.2–6.3). Every kind the
  caller passes is reported; SVV is the one Table 6.2 lists.
* **Relative area safety** is "the amount of elbow space in relation to the largest available area":
  the needle leaves the target's ellipsoid (the base of the area-safety geometry) where the ray from t
  towards e crosses it; the ellipsoid vertex nearest to that crossing gives its cluster, and the
  score is that cluster's volume over the largest cluster's (100 % for the area with the most leeway; 0 % when the
  crossing lies in an unsafe area, i.e. its vertex could not be extruded the full distance).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import AccessError
from .area import AreaSafety, Ellipsoid
from .result import PathSafety
from .sampling import box_corners_voxel, box_text, to_voxel, to_world, trilinear, voxel_from_world


@dataclass(frozen=True)
class TrajectoryScore:
    """The scores of one needle trajectory (Table 6.2).

    Attributes
    ----------
    entry_world, target_world : (3,) float64
    length_mm : float
    path_safety : dict str -> float
        Each kind's value at the entry point (SVV in %, the others in their units).
    area_safety_percent : float or None
        Relative area safety; None without area-safety geometry.
    cluster : int or None
        The crossing's cluster (−1: an unsafe area).
    crossing_world : (3,) float64 or None
        Where the needle leaves the target's ellipsoid.
    cluster_volume_mm3, largest_cluster_volume_mm3 : float or None
    """

    entry_world: np.ndarray
    target_world: np.ndarray
    length_mm: float
    path_safety: dict
    area_safety_percent: float = None
    cluster: int = None
    crossing_world: np.ndarray = None
    cluster_volume_mm3: float = None
    largest_cluster_volume_mm3: float = None

    def summary(self) -> dict:
        def vec(v):
            return None if v is None else [float(x) for x in v]

        return {"entry_mm": vec(self.entry_world), "target_mm": vec(self.target_world), "length_mm": self.length_mm,
                "path_safety": {k: float(v) for k, v in self.path_safety.items()},
                "area_safety_percent": self.area_safety_percent, "cluster": self.cluster,
                "crossing_mm": vec(self.crossing_world), "cluster_volume_mm3": self.cluster_volume_mm3,
                "largest_cluster_volume_mm3": self.largest_cluster_volume_mm3}


def value_at(result: PathSafety, point_world, what: str = "point") -> float:
    """A path-safety volume at one world point (trilinear), refusing points outside its grid or ROI."""
    p = validation.vector(point_world, what)
    grid = result.grid
    q = to_voxel(voxel_from_world(grid.world_from_voxel), p[None, :])[0]
    if np.any(q < 0) or np.any(q > np.asarray(grid.shape) - 1):
        corners = to_world(grid.world_from_voxel, box_corners_voxel(np.zeros(3), np.asarray(grid.shape) - 1.0))
        raise AccessError(f"{what} [{', '.join(f'{v:.1f}' for v in p)}] mm lies outside the path-safety grid "
                          f"({box_text((corners.min(axis=0), corners.max(axis=0)))})")
    v = float(trilinear(result.values, q[None, :])[0])
    if np.isnan(v):
        d = float(np.linalg.norm(p - grid.centre_world))
        raise AccessError(f"{what} [{', '.join(f'{v:.1f}' for v in p)}] mm lies {d:.1f} mm from the target's centroid, "
                          f"outside the path-safety ROI (radius {grid.radius_mm:g} mm); compute path safety with a "
                          "larger --roi-radius")
    return v


def ellipsoid_exit(ellipsoid: Ellipsoid, inside_world, toward_world) -> np.ndarray:
    """Where the ray from a point inside the ellipsoid towards another point leaves it (world mm)."""
    o = np.asarray(inside_world, dtype=np.float64)
    u0 = ellipsoid.unit_of(o)[0]
    if float(u0 @ u0) > 1.0:
        raise AccessError(f"target point [{', '.join(f'{v:.1f}' for v in o)}] mm lies outside the target's "
                          f"ellipsoid (semi-axes {np.round(ellipsoid.semi_axes_mm, 1).tolist()} mm around "
                          f"[{', '.join(f'{v:.1f}' for v in ellipsoid.centre_world)}]); aim the needle into the target")
    du = ellipsoid.unit_of(toward_world)[0] - u0
    a, b, c = float(du @ du), float(2.0 * u0 @ du), float(u0 @ u0 - 1.0)
    s = (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)  # c <= 0: the one root s >= 0
    return o + s * (np.asarray(toward_world, dtype=np.float64) - o)


def trajectory_score(entry_world, target_world, path_safety: dict, area: AreaSafety = None) -> TrajectoryScore:
    """Score a needle from ``entry_world`` to ``target_world`` (Table 6.2; module docstring).

    Parameters
    ----------
    entry_world, target_world : (3,) mm
    path_safety : dict str -> PathSafety
        At least one kind (SVV for Table 6.2's column).
    area : AreaSafety, optional
        The area-safety geometry (for the relative area safety), computed or read from its PLY file.

    Raises
    ------
    glvol.errors.AccessError
        The entry point lies outside the path-safety grid or its ROI; the target point outside the
        target's ellipsoid; entry and target coincide.
    """
    e = validation.vector(entry_world, "entry point")
    t = validation.vector(target_world, "target point")
    length = float(np.linalg.norm(e - t))
    if length <= 0:
        raise AccessError("the entry point and the target point coincide; a needle needs two distinct points")
    if not path_safety:
        raise AccessError("no path-safety volume to score the trajectory against")
    values = {name: value_at(r, e, "entry point") for name, r in path_safety.items()}
    if area is None:
        return TrajectoryScore(e, t, length, values)
    validation.instance(area, "area safety", AreaSafety, "compute one with glvol.access.area.area_safety")
    crossing = ellipsoid_exit(area.ellipsoid, t, e)
    nearest = int(np.argmin(np.linalg.norm(area.base_world - crossing, axis=1)))
    cluster = int(area.cluster[nearest])
    largest = float(area.cluster_volumes_mm3.max()) if len(area.cluster_volumes_mm3) else 0.0
    volume = float(area.cluster_volumes_mm3[cluster]) if cluster >= 0 else 0.0
    percent = 100.0 * volume / largest if largest > 0 else 0.0
    return TrajectoryScore(e, t, length, values, percent, cluster, crossing, volume, largest)
