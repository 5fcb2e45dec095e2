"""Respiration (thesis 6.5.1): path safety that holds in every phase of a breathing cycle.

"We can thus warp a single scan of a patient to enough discrete sampling points of a whole
respiration cycle (usually 10-20) and apply our method to each of the resulting volumes. The
resulting path safety volumes are combined in a volume that only classifies paths as *safe* if no
vulnerable structures are hit in any of the respiration states. This volume is subsequently warped
back to patient space."

Here, with a smooth synthetic breathing motion instead of a patient-specific model (XCAT and
optical-flow registration are out of reach):

* **Motion** (:class:`Breathing`): phase k of N moves a reference point x to x + u_k(x),
  u_k(x) = A · sin²(π k / N) · exp(−|x − c|² / (2 σ²)) · d: amplitude A (default 10 mm, a liver's
  typical excursion) along d (default craniocaudal with a little anterior motion, RAS
  (0, 0.25, 1) normalized), largest at the centre c (the target's centroid) and fading with
  σ (default 80 mm) so that distant structures (the spine) barely move. Phase 0 is the reference.
  The motion is invertible while A e^(−1/2) / σ < 1 (checked).
* **Warped inputs**: every blocker and the target are resampled at x = u_k⁻¹(y) on their own grids
  (labels and masks nearest, maps trilinear), cropped to where the rays of the case can reach.
* **Per phase**: the path safety of each phase on the reference case's output grid translated by
  the motion of the ROI's centre (the ROI follows the target), by any kernel (default the GPU brute force,
  :func:`glvol.access.gpu.path_safety`).
* **Back to patient space and combined**: v(x) = worst_k v_k(x + u_k(x)) (trilinear), the worst
  being the minimum for SVV (safe is high) and the maximum for the blocking kinds; NaN where any
  phase has no value (the moved point left that phase's ROI).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates

from .. import validation
from ..errors import ValidationError
from .blocker import Blocker
from .case import prepare
from .grid import OutputGrid
from .kinds import kind_of
from .result import PathSafety
from .sampling import to_voxel, to_world, trilinear, voxel_from_world
from .target import Target

PHASES = 10
AMPLITUDE_MM = 10.0
FALLOFF_MM = 80.0
DIRECTION = (0.0, 0.25, 1.0)

#: The inverse motion's fixed-point iteration (each step shrinks the error by the largest stretch,
#: A e^(−1/2)/σ < 0.9, or better) stops when no point moves more than this, mm, or after
#: :data:`INVERSE_ITERATIONS` steps.
INVERSE_TOLERANCE_MM = 1e-9
INVERSE_ITERATIONS = 200


@dataclass(frozen=True)
class Breathing:
    """A smooth synthetic breathing motion (module docstring).

    Attributes
    ----------
    centre_world : (3,) mm
    phases : int >= 1
    amplitude_mm : float >= 0
    falloff_mm : float > 0
    direction : (3,) unit vector
    """

    centre_world: tuple
    phases: int = PHASES
    amplitude_mm: float = AMPLITUDE_MM
    falloff_mm: float = FALLOFF_MM
    direction: tuple = DIRECTION

    def __post_init__(self):
        object.__setattr__(self, "centre_world", validation.vector(self.centre_world, "breathing centre"))
        object.__setattr__(self, "phases", validation.integer(self.phases, "phases", lo=1))
        object.__setattr__(self, "amplitude_mm", validation.number(self.amplitude_mm, "amplitude", lo=0.0, unit="mm"))
        object.__setattr__(self, "falloff_mm", validation.number(self.falloff_mm, "falloff", lo=0.0, lo_open=True,
                                                                 unit="mm"))
        d = validation.vector(self.direction, "breathing direction")
        if np.linalg.norm(d) == 0:
            raise ValidationError("breathing direction must not be zero")
        object.__setattr__(self, "direction", d / np.linalg.norm(d))
        stretch = self.amplitude_mm * np.exp(-0.5) / self.falloff_mm  # the largest |∇u|
        if stretch >= 0.9:
            raise ValidationError(f"breathing amplitude {self.amplitude_mm:g} mm over falloff {self.falloff_mm:g} mm "
                                  f"folds space (largest stretch {stretch:.2f}, must stay below 0.9); lower the "
                                  "amplitude or widen the falloff")

    def scale(self, phase: int) -> float:
        """sin²(π k / N): 0 at phase 0 (the reference), 1 at mid-cycle."""
        k = validation.integer(phase, "phase", lo=0, hi=self.phases - 1)
        return float(np.sin(np.pi * k / self.phases) ** 2)

    def displacement(self, phase: int, points_world: np.ndarray) -> np.ndarray:
        """(n, 3) u_k at (n, 3) reference points, mm."""
        p = np.asarray(points_world, dtype=np.float64)
        r2 = np.sum((p - self.centre_world) ** 2, axis=-1, keepdims=True)
        return self.scale(phase) * self.amplitude_mm * np.exp(-r2 / (2.0 * self.falloff_mm ** 2)) * self.direction

    def inverse(self, phase: int, points_world: np.ndarray) -> np.ndarray:
        """(n, 3) reference points x with x + u_k(x) = y for phase points y (fixed-point iteration)."""
        y = np.asarray(points_world, dtype=np.float64)
        x = y.copy()
        for _ in range(INVERSE_ITERATIONS):
            step = y - self.displacement(phase, x)
            change = float(np.max(np.abs(step - x))) if len(x) else 0.0
            x = step
            if change <= INVERSE_TOLERANCE_MM:
                break
        return x


def _grid_points(shape, world_from_voxel) -> np.ndarray:
    idx = np.stack(np.meshgrid(*[np.arange(n, dtype=np.float64) for n in shape], indexing="ij"), axis=-1)
    return to_world(world_from_voxel, idx.reshape(-1, 3))


def _warped(data: np.ndarray, world_from_voxel: np.ndarray, breathing: Breathing, phase: int, order: int):
    """A grid's values in phase k: data at u_k⁻¹(y) for every voxel centre y (zero outside)."""
    y = _grid_points(data.shape, world_from_voxel)
    q = to_voxel(voxel_from_world(world_from_voxel), breathing.inverse(phase, y)).T
    values = map_coordinates(data, q, order=order, mode="constant", cval=0, prefilter=False)
    return values.reshape(data.shape).astype(data.dtype)


def _cropped(blocker: Blocker, box_world) -> Blocker:
    """The blocker restricted to the voxels that cover a world box (all of it when it already fits)."""
    corners = to_voxel(voxel_from_world(blocker.world_from_voxel),
                       np.array([[box_world[i % 2][0], box_world[(i // 2) % 2][1], box_world[i // 4][2]]
                                 for i in range(8)]))
    lo = np.maximum(np.floor(corners.min(axis=0)).astype(np.int64) - 1, 0)
    hi = np.minimum(np.ceil(corners.max(axis=0)).astype(np.int64) + 2, blocker.shape)
    if np.any(hi <= lo):
        return blocker
    shift = np.eye(4)
    shift[:3, 3] = lo
    data = np.ascontiguousarray(blocker.data[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
    return dataclasses.replace(blocker, data=data, world_from_voxel=blocker.world_from_voxel @ shift)


def warp_blocker(blocker: Blocker, breathing: Breathing, phase: int, box_world=None) -> Blocker:
    """A blocker in phase k (labels and masks nearest, maps trilinear), optionally cropped to a world box."""
    validation.instance(blocker, "blocker", Blocker, "build one with blocker_from_labels")
    b = blocker if box_world is None else _cropped(blocker, box_world)
    if breathing.scale(phase) == 0.0:
        return b
    order = 1 if b.kind == "map" else 0
    return dataclasses.replace(b, data=_warped(b.data, b.world_from_voxel, breathing, phase, order))


def warp_target(target: Target, breathing: Breathing, phase: int) -> Target:
    """The target in phase k: its mask, padded by the motion's reach, resampled nearest."""
    validation.instance(target, "target", Target, "build one with target_from_mask")
    if breathing.scale(phase) == 0.0:
        return target
    pad = int(np.ceil(breathing.amplitude_mm / float(np.min(target.spacing)))) + 1
    mask = np.pad(target.mask, pad)
    shift = np.eye(4)
    shift[:3, 3] = -pad
    m = target.world_from_voxel @ shift
    return Target(_warped(mask.astype(np.uint8), m, breathing, phase, 0) > 0, m, f"{target.name} (phase {phase})")


def phase_cases(target: Target, blockers, breathing: Breathing, **prepare_options) -> list:
    """One :class:`AccessCase` per phase (phase 0 first), each on the reference case's output grid moved with
    the target's centroid (:func:`moved_grid`)."""
    reference, plan = phase_plan(target, blockers, breathing, **prepare_options)
    return [reference] + [phase_case(target, blockers, breathing, k, plan) for k in range(1, breathing.phases)]


def phase_plan(target: Target, blockers, breathing: Breathing, **prepare_options) -> tuple:
    """The reference case (phase 0) and what :func:`phase_case` needs of it for the other phases (a dict: the
    reference grid, the world box the warped blockers are cropped to, the prepare options)."""
    reference = prepare(target, blockers, **prepare_options)
    grid = reference.grid
    options = {k: v for k, v in prepare_options.items() if k not in ("roi_radius_mm", "spacing_mm", "grid")}
    options.setdefault("step_mm", reference.step_mm)
    reach = grid.radius_mm + target.radius_mm() + breathing.amplitude_mm + reference.blocking.margin_mm + 2.0 * float(
        np.max(reference.blocking.spacing))
    return reference, {"grid": grid, "box": (grid.centre_world - reach, grid.centre_world + reach), "options": options}


def phase_case(target: Target, blockers, breathing: Breathing, phase: int, plan: dict):
    """The :class:`AccessCase` of phase k >= 1 from :func:`phase_plan`'s plan (a pure function: a batch task
    prepares its phase with it, glvol.batch.respiration_tasks)."""
    moved = [warp_blocker(b, breathing, phase, plan["box"]) for b in blockers]
    return prepare(warp_target(target, breathing, phase), moved, grid=moved_grid(plan["grid"], breathing, phase),
                   **plan["options"])


def moved_grid(grid: OutputGrid, breathing: Breathing, phase: int) -> OutputGrid:
    """The reference output grid translated by the motion of its centre (the ROI follows the target, so that
    points warped back from the phase stay inside it)."""
    shift = breathing.displacement(phase, grid.centre_world[None, :])[0]
    m = grid.world_from_voxel.copy()
    m[:3, 3] += shift
    return OutputGrid(grid.shape, m, grid.centre_world + shift, grid.radius_mm)


#: A warped-back sample needs this share of its trilinear weight on computed (ROI) voxels.
ROI_WEIGHT = 0.999


def _trilinear_in_roi(result: PathSafety, q: np.ndarray) -> np.ndarray:
    """Trilinear values at (n, 3) voxel coordinates from the ROI voxels only (a corner outside the ROI with
    weight 0 does not turn the sample into NaN); NaN where less than :data:`ROI_WEIGHT` of the weight is in it."""
    inside = result.in_roi.astype(np.float64)
    weight = trilinear(inside, q)
    value = trilinear(result.filled(0.0), q)
    return np.where(weight >= ROI_WEIGHT, value / np.maximum(weight, ROI_WEIGHT), np.nan)


def combine(results: list, breathing: Breathing) -> dict:
    """Per-phase path safety (a list of dicts kind -> PathSafety, phase 0 first, one grid) warped back
    to patient space and combined: the worst value of every phase at every voxel (module docstring)."""
    if len(results) != breathing.phases:
        raise ValidationError(f"combine needs one result per phase ({breathing.phases}), got {len(results)}")
    grid = results[0][next(iter(results[0]))].grid  # the reference phase's: patient space
    x = grid.points_world()
    out = {}
    for name in results[0]:
        kind = kind_of(name)
        warped = []
        for k, phase in enumerate(results):
            r = phase[name]
            q = to_voxel(voxel_from_world(r.grid.world_from_voxel), x + breathing.displacement(k, x))
            warped.append(_trilinear_in_roi(r, q).reshape(grid.shape))
        stack = np.stack(warped)
        worst = stack.min(axis=0) if kind.safe_is_high else stack.max(axis=0)  # NaN anywhere stays NaN
        out[name] = PathSafety(kind, worst, grid)
    return out


def path_safety_breathing(target: Target, blockers, breathing: Breathing = None, kinds=None, compute=None,
                          on_phase=None, **prepare_options) -> tuple:
    """Path safety over a breathing cycle (6.5.1).

    Parameters
    ----------
    target : Target
    blockers : sequence of Blocker
    breathing : Breathing, optional
        Default: :data:`PHASES` phases around the target's centroid.
    kinds : str or sequence of str, optional
    compute : callable(AccessCase, kinds) -> dict str -> PathSafety, optional
        The per-phase kernel; default :func:`glvol.access.gpu.path_safety`.
    on_phase : callable(int, AccessCase), optional
        Called before each phase is computed (progress).
    **prepare_options
        As :func:`glvol.access.prepare` (the ROI and spacing fix the shared output grid).

    Returns
    -------
    combined : dict str -> PathSafety
    per_phase : list of dict str -> PathSafety
        Each phase's own result, in that phase's space.
    """
    if breathing is None:
        breathing = Breathing(target.centroid_world)
    validation.instance(breathing, "breathing", Breathing, "e.g. Breathing(target.centroid_world)")
    if compute is None:
        from . import gpu

        compute = gpu.path_safety
    per_phase = []
    for k, case in enumerate(phase_cases(target, blockers, breathing, **prepare_options)):
        if on_phase is not None:
            on_phase(k, case)
        per_phase.append(compute(case, kinds))
    return combine(per_phase, breathing), per_phase

