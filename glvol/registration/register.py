"""Intensity-based 2D/3D registration: L-BFGS with box bounds on image and CT pyramids (thesis 5.1, 5.4.1).

The pose x = (t_x, t_y, t_z, φ, θ, ψ) of the CT minimizes (Eq. 5.1)

    E(x) = Σ_i D(I_i(x), J_i),   D = 1 − NCC (log-converted X-rays) or NCC + 1 (raw intensities),

over any number of views i (each X-ray J_i with its own C-arm geometry). The optimizer is
nlopt's L-BFGS (``nlopt.LD_LBFGS``, Luksan's low-storage BFGS with bound constraints) — the
role of L-BFGS-B in thesis 5.4.1 — with box bounds on x; E and dE/dx come from the GPU
(:meth:`glvol.drr.gpu.DrrRenderer.similarity`): the generated adjoint of the DRR kernel
("AD") or central differences of E on the GPU (``"numeric"``, "NA", 12 extra evaluations per
gradient) on the same optimizer. AD's default volume gradient is ``"trilinear"``, the exact
derivative of the interpolation: with the thesis's ``"central"`` differences the gradient
disagrees with E enough that L-BFGS's line search fails on some starts (chest CT, default
benchmark: 90 % success with "central" against 97-100 % with "trilinear" and NA; see
docs/registration.md). "central" and "precomputed" stay available and benchmarked.

Coarse to fine (thesis 5.4.1): the optimizer runs on every level of
:func:`glvol.registration.pyramid.build_levels`, coarsest first, each level started at the
pose found on the previous one. Pass order per level: build a :class:`DrrRenderer` of the
level's CT (once per :class:`Registration`), then ``nlopt.opt.optimize``, whose objective
renders the level's DRRs, NCCs and gradient.

Variables. nlopt works on y = S x with S = diag(1, 1, 1, ρ, ρ, ρ) and ρ =
``mm_per_rad`` (default 50 mm, half the mTRE ROI edge), so that a unit step in y moves ROI
points about 1 mm whatever the parameter; its gradient is S⁻¹ dE/dx.

Failure handling: a pose whose DRR misses the detector in some view (empty Ω) or is flat
there is given the worst value E = 2 per view with a zero gradient, so the line search backs
off; a NaN or Inf value or gradient leaves the optimizer at once (an exception out of the objective) and
raises :class:`RegistrationError` carrying the partial result; a flat or non-finite X-ray is
rejected before anything runs (:class:`glvol.errors.SimilarityError`).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .. import validation
from ..drr.attenuation import AttenuationVolume
from ..drr.carm import CArm
from ..drr.mtre import mtre, roi_centre, roi_points
from ..drr.pose import Pose
from ..drr.reference import DEFAULT_GRADIENT_STEPS, TARGET_KINDS
from ..errors import GlvolError, SimilarityError, ValidationError
from .pyramid import DEFAULT_LEVELS, build_levels, smooth_ct

__all__ = ["RegistrationOptions", "RegistrationResult", "LevelResult", "Registration", "RegistrationError",
           "register", "RESULT_FORMAT", "FLAT_XRAY_TOLERANCE", "GRADIENTS"]

#: ``format`` of the result JSON.
RESULT_FORMAT = "glvol.registration/1"
#: An X-ray is flat (NCC undefined) when its standard deviation is at most this times its RMS value.
FLAT_XRAY_TOLERANCE = 1e-6
#: Gradient sources: the adjoint with one of its volume gradients (AD), the tangent pass (the same
#: gradients of "trilinear" / "precomputed" in one forward-mode pass, docs/drr.md), or central differences (NA).
GRADIENTS = ("central", "precomputed", "trilinear", "tangent-trilinear", "tangent-gather", "tangent-precomputed",
             "numeric")


class RegistrationError(GlvolError, RuntimeError):
    """The optimizer was stopped (NaN/Inf value or gradient); ``result`` holds what was reached.

    Attributes
    ----------
    result : RegistrationResult or None
    """

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class _NonFinite(Exception):
    """Raised inside the objective to leave nlopt at a NaN/Inf value or gradient."""


@dataclass(frozen=True)
class RegistrationOptions:
    """Settings of :func:`register` (all have defaults).

    ==================  ==========  =================================================================
    field               default     meaning
    ==================  ==========  =================================================================
    gradient            "trilinear" AD volume gradient ("trilinear", "central", "precomputed"),
                                    the tangent pass ("tangent-gather" = "tangent-trilinear": the gradient of
                                    "trilinear", "tangent-precomputed") or
                                    "numeric" (NA: central differences of E on the GPU)
    levels              5           pyramid levels (thesis 5.4.1)
    finest_level        0           finest level used (0 = full resolution)
    ct_sigma_mm         0.0         Gaussian smoothing of the CT against noise, mm (thesis 5.6)
    xray_sigma_px       0.0         Gaussian smoothing of the full-size X-rays, pixels
    target_kind         "log"       "log" (attenuation-bright, D = 1 − NCC) or "raw" (D = NCC + 1)
    step_factor         1.0         ray step d = factor × the level's smallest voxel edge
    bounds_mm           100.0       box half-width on t about the initial pose, mm
    bounds_rad          0.5         box half-width on φ, θ, ψ about the initial pose, rad
    lower, upper        None        explicit (6,) box instead (x must lie in it)
    mm_per_rad          50.0        ρ: angle scaling of the optimizer's variables
    max_evaluations     200         per level
    ftol_rel            1e-6        relative change of E that stops a level
    xtol_mm             0.01        change of y (mm-like units) that stops level 0; × 2^k on level k
    numeric_steps       (0.1 mm,    central-difference steps h of "numeric" at level 0; × the level's
                        1e-3 rad)   CT reduction on coarser levels
    ==================  ==========  =================================================================
    """

    gradient: str = "trilinear"
    levels: int = DEFAULT_LEVELS
    finest_level: int = 0
    ct_sigma_mm: float = 0.0
    xray_sigma_px: float = 0.0
    target_kind: str = "log"
    step_factor: float = 1.0
    bounds_mm: float = 100.0
    bounds_rad: float = 0.5
    lower: tuple = None
    upper: tuple = None
    mm_per_rad: float = 50.0
    max_evaluations: int = 200
    ftol_rel: float = 1e-6
    xtol_mm: float = 0.01
    numeric_steps: tuple = DEFAULT_GRADIENT_STEPS

    def __post_init__(self):
        if self.gradient not in GRADIENTS:
            raise ValidationError(f"registration gradient must be one of {GRADIENTS}, got {self.gradient!r}")
        if self.target_kind not in TARGET_KINDS:
            raise ValidationError(f"registration target_kind must be one of {TARGET_KINDS}, got {self.target_kind!r}")
        validation.integer(self.levels, "registration levels", lo=1)
        validation.integer(self.max_evaluations, "registration max_evaluations", lo=1)
        for name in ("step_factor", "bounds_mm", "bounds_rad", "mm_per_rad", "ftol_rel", "xtol_mm"):
            validation.number(getattr(self, name), f"registration {name}", lo=0.0, lo_open=True)
        for name in ("ct_sigma_mm", "xray_sigma_px"):
            validation.number(getattr(self, name), f"registration {name}", lo=0.0)
        validation.vector(self.numeric_steps, "registration numeric_steps", 6, lo=0.0, lo_open=True)

    def with_(self, **changes) -> "RegistrationOptions":
        return replace(self, **changes)


@dataclass
class LevelResult:
    """What one pyramid level did.

    Attributes
    ----------
    level : int
        k (0 = finest).
    detectors : list of str
        "WxH" per view.
    volume_shape : list of int
    step_mm : float
    e_initial, e_final : float
        E at the level's start and best pose.
    evaluations : int
        Calls of E (and dE/dx) by the optimizer.
    iterations : int
        Evaluations that lowered the best E (nlopt does not report L-BFGS iterations).
    time_s : float
    stop : str
        nlopt's stop reason ("FTOL_REACHED", "XTOL_REACHED", "MAXEVAL_REACHED", "ROUNDOFF_LIMITED", ...).
    off_detector : int
        Evaluations at which a view's DRR missed the detector (given E = 2 per view).
    mtre_mm : float or None
        mTRE of the level's result when the ground truth is known.
    """

    level: int
    detectors: list
    volume_shape: list
    step_mm: float
    e_initial: float
    e_final: float
    evaluations: int
    iterations: int
    time_s: float
    stop: str
    off_detector: int = 0
    mtre_mm: float | None = None


@dataclass
class RegistrationResult:
    """The outcome of :func:`register`.

    Attributes
    ----------
    pose : Pose
        Best pose on the finest level.
    initial_pose : Pose
    levels : list of LevelResult
        Coarse to fine.
    gradient : str
        The gradient source (:data:`GRADIENTS`).
    time_s : float
        Wall time of the optimization (all levels; the pyramid and renderers are built before).
    evaluations : int
    evaluation_time_s : float
        Mean wall time of one E-and-gradient evaluation on the finest level, s.
    initial_mtre_mm, final_mtre_mm : float or None
        When the ground truth was given.
    overlays : list of str
        PNG files written (final DRR over the X-ray per view).
    """

    pose: Pose
    initial_pose: Pose
    levels: list
    gradient: str
    time_s: float
    evaluations: int
    evaluation_time_s: float
    initial_mtre_mm: float | None = None
    final_mtre_mm: float | None = None
    overlays: list = field(default_factory=list)
    options: dict = field(default_factory=dict)

    @property
    def e_final(self) -> float:
        return self.levels[-1].e_final if self.levels else float("nan")

    def to_dict(self) -> dict:
        return {"format": RESULT_FORMAT, "pose": self.pose.to_dict(), "initial_pose": self.initial_pose.to_dict(),
                "gradient": self.gradient, "time_s": self.time_s, "evaluations": self.evaluations,
                "evaluation_time_s": self.evaluation_time_s, "e_final": self.e_final,
                "e_per_level": [lv.e_final for lv in self.levels],
                "initial_mtre_mm": self.initial_mtre_mm, "final_mtre_mm": self.final_mtre_mm,
                "levels": [asdict(lv) for lv in self.levels], "overlays": list(self.overlays),
                "options": self.options}

    def to_json(self, path=None) -> str:
        from ..io.files import json_text

        return json_text(self.to_dict(), path)


def _check_xray(i: int, image, carm: CArm) -> np.ndarray:
    j = np.asarray(image, dtype=np.float64)
    if j.ndim != 2:
        raise ValidationError(f"register: X-ray {i} must be a (rows, columns) image, got shape {j.shape}")
    if j.shape != carm.shape:
        raise ValidationError(f"register: X-ray {i} has shape {j.shape} but its C-arm detector is {carm.shape} "
                         "(rows, columns); resample the image (glvol.registration.io.load_xray(shape=...))")
    bad = int(np.count_nonzero(~np.isfinite(j)))
    if bad:
        raise SimilarityError(f"register: X-ray {i} has {bad} NaN/Inf pixels")
    std, rms = float(j.std()), float(np.sqrt(np.mean(j * j)))
    if rms == 0.0 or std <= FLAT_XRAY_TOLERANCE * rms:
        raise SimilarityError(f"register: X-ray {i} is flat (all {j.size} pixels ≈ {j.mean():.6g}, std {std:.3g}); "
                              "NCC against it is undefined - check the file, the window or the preprocessing")
    return j


def _as_attenuation(ct) -> AttenuationVolume:
    if isinstance(ct, AttenuationVolume):
        return ct
    from ..scene import Volume

    if isinstance(ct, Volume):
        return AttenuationVolume.from_hu(ct)
    raise ValidationError(f"register: ct must be a glvol.Volume in HU or a glvol.drr.AttenuationVolume, "
                     f"got {type(ct).__name__}")


def _same_geometry(a: CArm, b: CArm) -> bool:
    return (a.shape == b.shape and np.allclose(a.pixel_spacing_mm, b.pixel_spacing_mm)
            and np.allclose(a.principal_point_px, b.principal_point_px)
            and np.isclose(a.source_to_detector_mm, b.source_to_detector_mm)
            and np.isclose(a.source_to_isocentre_mm, b.source_to_isocentre_mm)
            and np.allclose(a.world_from_carm, b.world_from_carm, atol=1e-9))


class Registration:
    """A registration problem whose pyramids and GPU renderers are built once (for many starts).

    Parameters
    ----------
    ct : glvol.Volume (HU) or AttenuationVolume (μ, mm⁻¹)
    xrays : sequence of (rows, columns) float
        One X-ray per view, in its C-arm's detector shape.
    carms : sequence of CArm
    options : RegistrationOptions, optional
    glctx : GLContext, optional
        Default :func:`glvol.gl.context.shared_context`.

    ==========  ===============================================================
    method      what
    ==========  ===============================================================
    ``run``     register from one initial pose (:class:`RegistrationResult`)
    ``release`` free the renderers' GPU memory
    ==========  ===============================================================

    Raises
    ------
    glvol.errors.SimilarityError
        A flat or non-finite X-ray.
    glvol.errors.ValidationError
        Views and X-rays differ in number or shape; bad options.

    Warns
    -----
    UserWarning
        Two views have the same geometry (they add no information; depth along the beam
        stays weakly determined).
    """

    def __init__(self, ct, xrays, carms, options: RegistrationOptions = None, glctx=None):
        from ..drr.gpu import DrrRenderer
        from ..gl.context import shared_context

        self.options = RegistrationOptions() if options is None else options
        if not isinstance(self.options, RegistrationOptions):
            raise ValidationError(f"register: options must be RegistrationOptions, got {type(self.options).__name__}")
        carms, xrays = list(carms), list(xrays)
        if not carms or len(carms) != len(xrays):
            raise ValidationError(f"register: need one X-ray per C-arm and at least one view, got {len(xrays)} X-rays "
                             f"and {len(carms)} C-arms")
        for i, c in enumerate(carms):
            if not isinstance(c, CArm):
                raise ValidationError(f"register: C-arm {i} must be a glvol.drr.CArm, got {type(c).__name__}")
        images = [_check_xray(i, j, c) for i, (j, c) in enumerate(zip(xrays, carms))]
        for i in range(len(carms)):
            for k in range(i + 1, len(carms)):
                if _same_geometry(carms[i], carms[k]):
                    warnings.warn(f"register: views {i} and {k} have the same geometry; they add no information "
                                  "(depth along the beam stays weakly determined)", UserWarning, stacklevel=2)
        if self.options.xray_sigma_px > 0:
            from .pyramid import _gaussian

            images = [_gaussian(j, self.options.xray_sigma_px) for j in images]
        self.ct = _as_attenuation(ct)
        self.carms = carms
        self.levels = build_levels(smooth_ct(self.ct, self.options.ct_sigma_mm), images, carms,
                                   self.options.levels, self.options.finest_level)
        self.glctx = shared_context() if glctx is None else glctx
        self.renderers = [DrrRenderer(lv.volume, self.glctx,
                                      step_mm=self.options.step_factor * min(lv.volume.spacing))
                          for lv in self.levels]
        self.roi = roi_points(roi_centre(self.ct))

    def release(self) -> None:
        for r in self.renderers:
            r.release()
        self.renderers = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # ---- bounds ------------------------------------------------------------------------------

    def bounds(self, x0: np.ndarray) -> tuple:
        """(lower, upper) (6,) of the box on x (module docstring); x0 must lie inside."""
        o = self.options
        if o.lower is not None or o.upper is not None:
            if o.lower is None or o.upper is None:
                raise ValidationError("register: give both lower and upper bounds, or neither")
            lo = validation.vector(o.lower, "register lower bounds", 6)
            hi = validation.vector(o.upper, "register upper bounds", 6)
        else:
            half = np.array([o.bounds_mm] * 3 + [o.bounds_rad] * 3)
            lo, hi = x0 - half, x0 + half
        if np.any(lo >= hi):
            raise ValidationError(f"register: lower bounds {lo.tolist()} must be below upper {hi.tolist()}")
        outside = np.flatnonzero((x0 < lo) | (x0 > hi))
        if outside.size:
            k = int(outside[0])
            raise ValidationError(f"register: initial x[{k}] = {x0[k]!r} lies outside the box [{lo[k]!r}, {hi[k]!r}]")
        return lo, hi

    # ---- one registration --------------------------------------------------------------------

    def _mtre(self, pose, truth):
        return None if truth is None else mtre(pose, truth, self.roi)

    def run(self, init_pose: Pose, truth: Pose = None, overlay_dir=None) -> RegistrationResult:
        """Register from ``init_pose``, coarse to fine (thesis 5.4.1).

        Parameters
        ----------
        init_pose : Pose
            Start x and the pose frame (centre of rotation, placement).
        truth : Pose, optional
            Ground truth: the result then carries the mTRE per level (van de Kraats, thesis 5.5).
        overlay_dir : path, optional
            Write ``overlay_<i>.png`` per view: the X-ray (green) and the final DRR (magenta).

        Returns
        -------
        RegistrationResult

        Raises
        ------
        RegistrationError
            A NaN/Inf value or gradient stopped the optimizer (the partial result is attached).
        """
        import nlopt

        if not isinstance(init_pose, Pose):
            raise ValidationError(f"register: init_pose must be a glvol.drr.Pose, got {type(init_pose).__name__}")
        if not self.renderers:
            raise ValidationError("register: this Registration was released")
        o = self.options
        lo, hi = self.bounds(init_pose.x.copy())
        scale = np.array([1.0, 1.0, 1.0, o.mm_per_rad, o.mm_per_rad, o.mm_per_rad])
        pose = init_pose
        results, t_start = [], time.perf_counter()
        finest_times = []
        for level, renderer in zip(self.levels, self.renderers):
            reduction = max(level.volume_factors)
            steps = np.asarray(o.numeric_steps, dtype=np.float64) * reduction
            state = {"evals": 0, "improved": 0, "best_e": np.inf, "best_x": pose.x.copy(), "off": 0,
                     "failure": None, "times": [], "e0": None}
            opt = nlopt.opt(nlopt.LD_LBFGS, 6)

            def objective(y, grad, level=level, renderer=renderer, state=state, steps=steps):
                x = y / scale
                t0 = time.perf_counter()
                try:
                    sim = renderer.similarity(level.carms, level.xrays, pose.with_x(x), o.target_kind,
                                              gradient=o.gradient, steps=steps)
                    value, g = sim.value, sim.gradient
                except SimilarityError:  # DRR off the detector or flat in a view: worst E, the search backs off
                    value, g = 2.0 * len(level.carms), np.zeros(6)
                    state["off"] += 1
                state["times"].append(time.perf_counter() - t0)
                state["evals"] += 1
                if not (np.isfinite(value) and np.all(np.isfinite(g))):
                    state["failure"] = (f"level {level.index}, evaluation {state['evals']}: E = {value!r}, "
                                        f"dE/dx = {np.asarray(g).tolist()} at x = {x.tolist()}")
                    raise _NonFinite()  # out of nlopt at once (force_stop would let the line search go on)
                if state["e0"] is None:
                    state["e0"] = value
                if value < state["best_e"]:
                    state["best_e"], state["best_x"] = value, x.copy()
                    state["improved"] += 1
                if grad.size:
                    grad[:] = g / scale
                return float(value)

            opt.set_min_objective(objective)
            opt.set_lower_bounds(lo * scale)
            opt.set_upper_bounds(hi * scale)
            opt.set_maxeval(o.max_evaluations)
            opt.set_ftol_rel(o.ftol_rel)
            opt.set_xtol_abs(o.xtol_mm * 2 ** level.index)
            t_level = time.perf_counter()
            try:
                opt.optimize(np.clip(pose.x * scale, lo * scale, hi * scale))
                stop = _STOP_NAMES.get(opt.last_optimize_result(), str(opt.last_optimize_result()))
            except nlopt.RoundoffLimited:
                stop = "ROUNDOFF_LIMITED"
            except (nlopt.ForcedStop, _NonFinite):
                stop = "FORCED_STOP"
            except nlopt.runtime_error:  # nlopt's generic FAILURE: the line search found no decrease along -H g
                stop = "FAILURE"
            if state["failure"] is not None:
                stop = "FORCED_STOP"  # a non-finite value or gradient (nlopt may wrap the objective's exception)
            pose = pose.with_x(state["best_x"])
            results.append(LevelResult(
                level=level.index, detectors=[f"{c.width}x{c.height}" for c in level.carms],
                volume_shape=list(level.volume.shape), step_mm=float(renderer.step_mm),
                e_initial=float(state["e0"]) if state["e0"] is not None else float("nan"),
                e_final=float(state["best_e"]), evaluations=state["evals"], iterations=state["improved"],
                time_s=time.perf_counter() - t_level, stop=stop, off_detector=state["off"],
                mtre_mm=self._mtre(pose, truth)))
            finest_times = state["times"]
            if state["failure"] is not None:
                result = self._result(pose, init_pose, results, t_start, finest_times, truth)
                raise RegistrationError(f"register: the optimizer was stopped by a non-finite value or gradient "
                                        f"({state['failure']}); the best pose so far is in .result", result)
        result = self._result(pose, init_pose, results, t_start, finest_times, truth)
        if overlay_dir is not None:
            result.overlays = self.write_overlays(pose, overlay_dir)
        return result

    def _result(self, pose, init_pose, results, t_start, finest_times, truth) -> RegistrationResult:
        o = asdict(self.options)
        o["numeric_steps"] = list(o["numeric_steps"])
        return RegistrationResult(
            pose=pose, initial_pose=init_pose, levels=results, gradient=self.options.gradient,
            time_s=time.perf_counter() - t_start, evaluations=sum(r.evaluations for r in results),
            evaluation_time_s=float(np.mean(finest_times)) if finest_times else float("nan"),
            initial_mtre_mm=self._mtre(init_pose, truth), final_mtre_mm=self._mtre(pose, truth), options=o)

    # ---- overlays ----------------------------------------------------------------------------

    def write_overlays(self, pose: Pose, directory) -> list:
        """PNG per view of the finest level: X-ray in green, the DRR at ``pose`` in magenta (each
        windowed to its 1st–99th percentile over the DRR's Ω); returns the paths."""
        from pathlib import Path

        from ..imageio import write_png

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        level, renderer = self.levels[-1], self.renderers[-1]
        paths = []
        for i, (carm, xray) in enumerate(zip(level.carms, level.xrays)):
            image = renderer.render(carm, pose)
            mask = image.mask if image.mask.any() else np.ones(carm.shape, bool)
            rgb = np.zeros(carm.shape + (3,))
            drr = _window(image.line_integral, mask)
            target = _window(xray, mask)
            if self.options.target_kind == "raw":
                target = 1.0 - target
            rgb[..., 0] = rgb[..., 2] = drr
            rgb[..., 1] = target
            path = directory / f"overlay_{i}.png"
            write_png(path, rgb)
            paths.append(str(path))
        return paths


def _window(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(image[mask], [1.0, 99.0])
    return np.clip((image - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)


def _stop_names() -> dict:
    import nlopt

    names = ("SUCCESS", "STOPVAL_REACHED", "FTOL_REACHED", "XTOL_REACHED", "MAXEVAL_REACHED", "MAXTIME_REACHED",
             "FAILURE", "INVALID_ARGS", "OUT_OF_MEMORY", "ROUNDOFF_LIMITED", "FORCED_STOP")
    return {getattr(nlopt, n): n for n in names if hasattr(nlopt, n)}


_STOP_NAMES = _stop_names()


def register(ct, xrays, carms, init_pose: Pose, options: RegistrationOptions = None, *, truth: Pose = None,
             overlay_dir=None, glctx=None, **changes) -> RegistrationResult:
    """Register a CT to X-rays: the pose x minimizing E(x) of Eq. 5.1, coarse to fine (thesis 5.4.1).

    Parameters
    ----------
    ct : glvol.Volume (HU) or AttenuationVolume (μ, mm⁻¹)
    xrays : sequence of (rows, columns) float
        One X-ray per view (log-converted / attenuation-bright for ``target_kind="log"``).
    carms : sequence of CArm
        The views' geometries; any number (three in the experiments of thesis 5.5).
    init_pose : Pose
        Start pose (and frame: centre of rotation, placement), e.g. ``Pose.centred(ct, x0)``.
    options : RegistrationOptions, optional
        See its table; keyword ``changes`` override single fields (``gradient="numeric"``).
    truth : Pose, optional
        Ground truth for mTRE in the result.
    overlay_dir : path, optional
        Write the final DRR overlays as PNG there.
    glctx : GLContext, optional

    Returns
    -------
    RegistrationResult

    Raises
    ------
    glvol.errors.SimilarityError
        A flat (constant) or non-finite X-ray.
    glvol.errors.ValidationError
        Mismatched inputs, an initial pose outside the box, bad options.
    RegistrationError
        The optimizer met a NaN/Inf value or gradient (partial result attached).

    Examples
    --------
    >>> result = register(ct, [j_ap, j_lat], [carm_ap, carm_lat], Pose.centred(ct, x0))  # doctest: +SKIP
    >>> result.pose.x, [lv.e_final for lv in result.levels]                              # doctest: +SKIP
    """
    opts = RegistrationOptions() if options is None else options
    if changes:
        opts = opts.with_(**changes)
    with Registration(ct, xrays, carms, opts, glctx) as problem:
        return problem.run(init_pose, truth=truth, overlay_dir=overlay_dir)
