"""Occlusion under control: which code positions a view shows, and an opaque occluder that hides a chosen share.

Thesis 7.2: "above 60 visible positions, half of the positions could be occluded" — and the
issue's done-when asks for decode success on images with ≥ 60 visible positions and half of them
occluded. A *position* is a cell of the code (a bead or an empty hole of the 18 × 78 grid, what
Eq. 7.1 counts), not a bead. Here:

* :func:`position_visibility` — every position of the plate in a simulated view: whether its centre
  is in the field of view (at least a bead radius inside the field's edge), and whether an opaque
  instrument hides it (the line integral of the probes along its centre ray exceeds
  :data:`glvol.carm.simulate.OCCLUDED_LINE_INTEGRAL`, e^−3 = 5 % transmission);
* :func:`occluder_covering` — a steel sheet (a :class:`Probe` box, 20 mm of steel: opaque) lying
  ``height_mm`` above the plate, its straight edge placed across the field so that it hides
  ``share`` of the positions in the field: the positions' centre rays are intersected with the
  sheet's plane, sorted along a direction at ``angle_deg`` in the plate, and the edge put at the
  ``share`` quantile. A contiguous occluder, like an ultrasound probe's head or a hand — the
  situation of Fig. 7.3; the share it really hides (the rays are oblique, the sheet has thickness)
  is measured afterwards with :func:`position_visibility`, never assumed.

The same occluder (a world-space object) goes into the ChArUco peer's images
(:mod:`glvol.carm.charuco`), so both targets are compared under the same occlusions.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .. import validation
from ..drr.attenuation import DEFAULT_EFFECTIVE_KEV
from ..errors import ValidationError
from .instruments import Probe
from .simulate import OCCLUDED_LINE_INTEGRAL, SimulatedView, ViewSpec, XraySimulator

__all__ = ["position_visibility", "positions_in_field", "occluder_covering", "occluded_spec", "OCCLUDER_SIZE_MM"]

#: The occluding sheet: 600 × 600 mm (beyond any field), 20 mm of steel (e^−19: opaque).
OCCLUDER_SIZE_MM = (600.0, 600.0, 20.0)


def _positions_world(target, world_from_target) -> np.ndarray:
    """(lines · positions, 3) world mm: the centre of every position (hole) of the plate."""
    r, c = np.meshgrid(np.arange(target.lines), np.arange(target.positions), indexing="ij")
    p = target.position_mm(r.ravel(), c.ravel())
    return p @ world_from_target[:3, :3].T + world_from_target[:3, 3]


def _in_field(carm, distortion, field_fraction, target, points_world) -> tuple:
    """(in field (n,) bool, ideal pixel positions (n, 2))."""
    ideal = carm.project(points_world)
    ok = np.all(np.isfinite(ideal), axis=1)
    image = np.full_like(ideal, np.nan)
    image[ok] = distortion.distort_points(ideal[ok], carm)
    s = carm.source_from_world()
    depth = points_world @ s[2, :3] + s[2, 3]
    radius = target.bead_radius_mm * carm.intrinsics()[0, 0] / np.where(depth > 0, depth, np.inf)
    w, h = carm.width, carm.height
    field_radius = field_fraction * min(w, h) / 2.0
    with np.errstate(invalid="ignore"):
        inside = ok & (np.linalg.norm(image - np.array([w / 2.0, h / 2.0]), axis=1) <= field_radius - radius)
    return inside, ideal


def position_visibility(view: SimulatedView, energy_kev: float = DEFAULT_EFFECTIVE_KEV) -> dict:
    """The code positions of ``view`` (module docstring).

    Returns
    -------
    dict
        ``in_field`` and ``occluded`` ((lines · positions,) bool, row-major over (line, position)),
        ``positions_in_field``, ``positions_occluded``, ``positions_visible`` (int) and ``occluded_share``
        (occluded over in field; 0 when none is in the field).
    """
    validation.instance(view, "position_visibility view", SimulatedView)
    points = _positions_world(view.target, view.world_from_target)
    in_field, ideal = _in_field(view.carm, view.distortion, view.spec.field_fraction, view.target, points)
    occluded = np.zeros(len(points), dtype=bool)
    idx = np.flatnonzero(in_field)
    probes = [x for x in view.spec.instruments() if isinstance(x, Probe)]
    if idx.size and probes:
        origins, directions, lengths = view.carm.rays_at(ideal[idx, 0], ideal[idx, 1])
        total = sum(x.line_integral(origins, directions, lengths, energy_kev) for x in probes)
        occluded[idx] = total > OCCLUDED_LINE_INTEGRAL
    n, k = int(in_field.sum()), int(occluded.sum())
    return {"in_field": in_field, "occluded": occluded, "positions_in_field": n, "positions_occluded": k,
            "positions_visible": n - k, "occluded_share": k / n if n else 0.0}


def _field_positions(simulator, spec, carm, points) -> np.ndarray:
    return _in_field(carm, simulator.distortion, spec.field_fraction, simulator.target, points)[0]


def positions_in_field(simulator: XraySimulator, spec: ViewSpec) -> int:
    """How many code positions the view ``spec`` has in its field (geometry only: no image is made)."""
    validation.instance(simulator, "positions_in_field simulator", XraySimulator)
    validation.instance(spec, "positions_in_field spec", ViewSpec)
    points = _positions_world(simulator.target, simulator.world_from_target)
    return int(_field_positions(simulator, spec, simulator.carm_for(spec), points).sum())


def occluder_covering(simulator: XraySimulator, spec: ViewSpec, share: float, angle_deg: float = 0.0,
                      height_mm: float = 40.0) -> Probe:
    """An opaque steel sheet ``height_mm`` above the plate hiding about ``share`` of the positions in ``spec``'s
    field, its edge across the direction ``angle_deg`` (in the plate, from its lines) — module docstring.

    Raises
    ------
    glvol.errors.ValidationError
        ``share`` outside (0, 1), or no position of the plate in the field.
    """
    validation.instance(simulator, "occluder_covering simulator", XraySimulator)
    validation.instance(spec, "occluder_covering spec", ViewSpec)
    share = validation.number(share, "occluder_covering share", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    angle = np.radians(validation.number(angle_deg, "occluder_covering angle_deg"))
    h = validation.number(height_mm, "occluder_covering height_mm", lo=0.0, lo_open=True, unit="mm")
    carm = simulator.carm_for(spec)
    w_t = simulator.world_from_target
    points = _positions_world(simulator.target, w_t)
    in_field = _field_positions(simulator, spec, carm, points)
    if not in_field.any():
        raise ValidationError("occluder_covering: no position of the plate is in the view's field")
    # centre rays of the positions in the field, in the target frame, cut with the sheet's lower face z = h
    t_w = np.linalg.inv(w_t)
    source = t_w[:3, :3] @ carm.source_world + t_w[:3, 3]
    p = points[in_field] @ t_w[:3, :3].T + t_w[:3, 3]
    d = p - source
    q = source + d * ((h - source[2]) / d[:, 2])[:, None]
    e = np.array([np.cos(angle), np.sin(angle)])
    s = q[:, :2] @ e
    cut = float(np.quantile(s, share))
    across = float(np.mean(q[:, :2] @ np.array([-e[1], e[0]])))
    size = np.asarray(OCCLUDER_SIZE_MM)
    centre_2d = e * (cut - size[0] / 2.0) + np.array([-e[1], e[0]]) * across
    target_from_sheet = np.eye(4)
    target_from_sheet[:3, :3] = np.array([[e[0], -e[1], 0.0], [e[1], e[0], 0.0], [0.0, 0.0, 1.0]])
    target_from_sheet[:3, 3] = [centre_2d[0], centre_2d[1], h + size[2] / 2.0]
    return Probe(w_t @ target_from_sheet, tuple(size))


def occluded_spec(simulator: XraySimulator, spec: ViewSpec, share: float, angle_deg: float = 0.0,
                  height_mm: float = 40.0) -> ViewSpec:
    """``spec`` with its probe replaced by :func:`occluder_covering` (``share`` 0: ``spec`` without a probe)."""
    share = validation.number(share, "occluded_spec share", lo=0.0, hi=1.0, hi_open=True)
    if share == 0.0:
        return dataclasses.replace(spec, probe=None)
    return dataclasses.replace(spec, probe=occluder_covering(simulator, spec, share, angle_deg, height_mm))
