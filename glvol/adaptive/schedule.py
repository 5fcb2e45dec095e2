"""Guaranteed frame time for adaptive sampling (thesis 4.4), reactive and hard.

:class:`FrameScheduler` renders a sequence of frames for a target frame time ``target_ms``:

``mode="reactive"`` (thesis 4.4, first paragraph)
    Threshold mode (:func:`.pattern.select_threshold`); after each moving frame the threshold
    ``-alpha_00`` is raised by ``alpha_step`` when the frame took longer than the target and
    lowered by it when the frame took less than ``(1 - dead_band)`` of it. While the view is
    still, the rays already traced are kept and every frame lowers the threshold by one more
    step, so only the newly admitted rays are traced and the image converges.
``mode="hard"`` (thesis 4.4, second and third paragraphs)
    Every eligible ray goes into one priority queue (:func:`.pattern.priority_order`:
    buckets, random order inside a bucket; ``alpha_00`` does not matter), the coarsest pattern
    level in front (``coarse_first``). Rays are taken from the front in batches until the time
    left is less than one batch: the deadline is ``start + target_ms - reserve``. The reserve is
    the slowest reconstruction measured when a viewport is first seen (its slow cases, two
    runs each after a warm-up) or in the last ``RESERVE_WINDOW`` frames, times
    ``reserve_margin``; there is one with the coarsest level traced and a larger one without it
    (then pixels without a complete cell take the nearest traced pixel, found by jump flooding
    over the whole image). The rest of the coarsest level goes as one batch when it fits with
    the smaller reserve (its per-ray cost is kept apart: sparse rays cost more). Each batch is
    ``batch_share`` of the rays predicted to fit the time left (per-ray cost and per-batch
    overhead measured on the device, the per-ray cost updated after every batch, raised at
    once and lowered slowly), so a batch that is ``1 / batch_share`` times slower than
    predicted still ends by the deadline. A frame whose fixed steps alone overran the target
    is late whatever it does; it still traces the coarsest level (with ``coarse_first``), so
    that it shows a coarse image instead of an empty one. A frame that a per-ray estimate
    keeps from every batch lowers that estimate (``STARVED_DECAY``, never below the cheapest
    rays measured), so a pessimistic calibration cannot starve the frames after it. While the
    view is still, the next frames go on down the same queue, keeping the rays already traced
    (progressive refinement); a view change restarts the queue.

Time comes from a clock: :class:`WallClock` (``time.perf_counter``; GPU work is finished
before it is read, since every pass reads its result back) or :class:`ModelClock`, whose time
advances only by a cost model, for deterministic tests and simulations. The passes tell the
clock what they did (``clock.charge(step, rays)``); the wall clock ignores it.

With ``saliency_spacing`` (4 or 8) a moving frame first traces the square lattice of that
spacing, computes its spectral-residual saliency and adds it to the feature priorities as the
lowest ones (thesis 4.8.1, :mod:`.saliency`); the lattice rays are reused by the reconstruction.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import GlvolError
from ..render.fraglist import pixels_from_image_coordinates
from ..scene.camera import Camera
from .passes import reconstruction_state
from .pattern import coarse_first, priority_order, select_threshold
from .saliency import SALIENCY_WEIGHT, add_saliency, check_spacing, lattice_mask, saliency_priority
from .sampler import AdaptiveSampler

MODES = ("reactive", "hard")
#: Frames whose slowest reconstruction (times ``reserve_margin``) is the hard mode's reserve.
RESERVE_WINDOW = 10
#: Hard mode: a frame that could start no batch lowers the per-ray cost estimate that kept it from one by this factor.
STARVED_DECAY = 0.8
#: Calibration: share of the pixels traced at random (all levels) over the coarsest level, the
#: reconstruction's slow case (its cost grows with the lattices the traced set leaves open:
#: 256 x 256 here, ~6 ms with the coarsest level alone, 10-20 ms with 2-40 % scattered rays).
SCATTERED_SHARE = 0.05
#: Steps a clock is charged for (the passes of one frame).
STEPS = ("features", "fragments", "priority", "saliency", "raycast", "reconstruct")


def _follow(estimate: float, measured: float, down: float = 0.25) -> float:
    """A cost estimate after a measurement: raised to a slower one at once, lowered towards a
    faster one by ``down`` of the difference (one fast frame does not invite an overrun)."""
    return measured if measured > estimate else estimate + down * (measured - estimate)


class WallClock:
    """Milliseconds from ``time.perf_counter``; ``charge`` does nothing (work takes its own time)."""

    def now(self) -> float:
        return time.perf_counter() * 1e3

    def charge(self, step: str, rays: int = 0) -> None:
        pass


class ModelClock:
    """A clock that advances only by modelled costs (deterministic scheduling tests).

    Parameters
    ----------
    step_ms : dict
        Fixed cost of each step in :data:`STEPS`, ms (missing steps cost 0).
    ray_ms : float
        Cost per traced ray, ms.
    batch_ms : float
        Fixed cost of one ray batch (a ``raycast`` charge), ms.
    load : float
        Multiplies every cost; change it between or during frames to model an unexpected load.
    """

    def __init__(self, step_ms: dict = None, ray_ms: float = 0.001, batch_ms: float = 0.0, load: float = 1.0):
        unknown = set(step_ms or {}) - set(STEPS)
        if unknown:
            raise GlvolError(f"unknown steps {sorted(unknown)} in the cost model; known: {', '.join(STEPS)}")
        self.step_ms = {**{s: 0.0 for s in STEPS}, **(step_ms or {})}
        self.ray_ms, self.batch_ms, self.load = float(ray_ms), float(batch_ms), float(load)
        self.t_ms = 0.0
        self.charges = []

    def now(self) -> float:
        return self.t_ms

    def charge(self, step: str, rays: int = 0) -> None:
        cost = self.step_ms[step] + (self.batch_ms + self.ray_ms * rays if step == "raycast" else 0.0)
        self.t_ms += self.load * cost
        self.charges.append((step, int(rays)))

    def idle(self, ms: float) -> None:
        """Let time pass between frames."""
        self.t_ms += float(ms)


def same_view(a: Camera, b: Camera) -> bool:
    """Whether two cameras give the same rays (the "view is still" test of progressive refinement)."""
    return (a.width, a.height, a.projection) == (b.width, b.height, b.projection) and all(
        np.allclose(x, y, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(y)))))
        for x, y in ((a.eye, b.eye), (a.target, b.target), (a.up, b.up),
                     (float(a.fov_y), float(b.fov_y)), (float(a.ortho_height), float(b.ortho_height))))


@dataclass
class Calibration:
    """Costs measured when a viewport is first seen (ms)."""

    batch_ms: float          # one empty ray batch
    ray_ms: float            # per ray (updated after every batch)
    reserve_ms: float        # reconstruction reserve with the coarsest level traced, margin included
    calibration_ms: float
    sparse_reserve_ms: float = None   # the same without it (the nearest-traced fallback; default reserve_ms)
    coarse_ray_ms: float = None       # per ray of a coarsest-level batch (sparse rays cost more; default ray_ms)

    def __post_init__(self):
        if self.sparse_reserve_ms is None:
            self.sparse_reserve_ms = self.reserve_ms
        if self.coarse_ray_ms is None:
            self.coarse_ray_ms = self.ray_ms

    def reserve_for(self, coarse_complete: bool) -> float:
        return self.reserve_ms if coarse_complete else self.sparse_reserve_ms


class _ViewState:
    """What a still view carries from frame to frame."""

    def __init__(self, camera, p_feat, eligible, order=None, threshold=None):
        h, w = camera.height, camera.width
        self.camera = camera
        self.p_feat = p_feat
        self.eligible = eligible
        self.traced = np.zeros((h, w), bool)
        self.colors = np.zeros((h, w, 4), np.float32)
        self.order = order
        self.cursor = 0
        self.threshold = threshold
        self.saliency_rays = 0


class FrameScheduler:
    """Adaptive frames at a guaranteed frame time (thesis 4.4); see the module docstring.

    Parameters
    ----------
    renderer : FragmentListRenderer
        Mesh and (multi-)volume scenes alike.
    target_ms : float
        Frame time to hold, ms.
    mode : "hard" | "reactive"
    sampler : AdaptiveSampler, optional
        Feature buffer, pattern, ``alpha_ij`` and reconstruction (default: a new one built with
        ``sampler_options``).
    clock : WallClock | ModelClock, optional (default WallClock)
    threshold : float
        Reactive mode: the starting threshold ``-alpha_00`` (default 1.0).
    alpha_step : float
        Reactive mode: the fixed change of ``alpha_00`` per frame (default 0.05).
    dead_band : float
        Reactive mode: frames between ``(1 - dead_band) target`` and ``target`` keep the threshold.
    reserve_margin : float
        Hard mode: the reconstruction reserve is the slowest recent reconstruction times this.
    batch_share : float in (0, 1]
        Hard mode: share of the predicted remaining capacity one batch takes (default 0.5).
    min_batch : int
        Hard mode: no batch below this many rays is started (unless the queue holds fewer).
    saliency_spacing : None | 4 | 8
        Add image-space saliency priorities from a lattice of this spacing (thesis 4.8.1).
    saliency_weight : float
        Saliency priorities lie in [0, saliency_weight].
    coarse_first : bool
        Hard mode: the coarsest pattern level (every ``coarse_spacing``-th pixel) leads the
        queue, each level in priority order; reactive mode: it is always traced (default True).
        The thesis orders by priority alone;
        with the coarse lattice traced, every pixel is reconstructed from pattern cells, while a
        frame without it falls back on the nearest traced pixel, a jump flood over the whole
        image (256 x 256 here: ~25 ms against ~2 ms for the coarse rays of a CT).

    ``frame(camera)`` returns ``(image (H, W, 4) float32, stats dict)``; ``stats`` holds
    ``frame_ms``, ``target_ms``, ``over_budget``, ``rays`` (this frame), ``traced`` (in the
    image), ``eligible``, ``converged``, ``restarted``, ``batches``, ``threshold`` (reactive),
    ``reserve_ms``, ``unresolved`` (pixels reconstructed by the whole-image nearest-traced
    fallback), ``line_overflow`` (GPU feature lines found past their buffer's capacity per kind,
    not drawn in a new view's feature buffer), ``timings_ms`` per step.
    """

    def __init__(self, renderer, target_ms: float, mode: str = "hard", sampler: AdaptiveSampler = None,
                 clock=None, threshold: float = 1.0, alpha_step: float = 0.05, dead_band: float = 0.1,
                 reserve_margin: float = 1.5, batch_share: float = 0.5, min_batch: int = 64,
                 saliency_spacing: int = None, saliency_weight: float = SALIENCY_WEIGHT, coarse_first: bool = True,
                 **sampler_options):
        if mode not in MODES:
            raise GlvolError(f"frame scheduler mode must be one of {MODES}, got {mode!r}")
        if not (np.isfinite(target_ms) and target_ms > 0):
            raise GlvolError(f"target frame time must be > 0 ms, got {target_ms!r}")
        if not 0 < batch_share <= 1:
            raise GlvolError(f"batch_share must lie in (0, 1], got {batch_share!r}")
        if not (alpha_step > 0 and 0 <= dead_band < 1 and reserve_margin >= 1 and min_batch >= 1):
            raise GlvolError(f"need alpha_step > 0, 0 <= dead_band < 1, reserve_margin >= 1, min_batch >= 1; got "
                             f"{alpha_step!r}, {dead_band!r}, {reserve_margin!r}, {min_batch!r}")
        self.renderer = renderer
        self.sampler = sampler or AdaptiveSampler(renderer, **sampler_options)
        self._line_overflow = {}
        self.clock = clock or WallClock()
        self.target_ms = float(target_ms)
        self.mode = mode
        self.threshold = float(threshold)
        self.alpha_step = float(alpha_step)
        self.dead_band = float(dead_band)
        self.reserve_margin = float(reserve_margin)
        self.batch_share = float(batch_share)
        self.min_batch = int(min_batch)
        self.saliency_spacing = None if saliency_spacing is None else check_spacing(saliency_spacing)
        self.saliency_weight = float(saliency_weight)
        self.coarse_first = bool(coarse_first)
        self.calibration = None
        self._calibrated_for = None
        self._view = None
        # Threshold range of the polynomial without a00 over [0, 1]^2 (extrema at the corners).
        alpha = self.sampler.ray_priority.with_threshold(0.0)
        corners = alpha(np.array([0, 0, 1, 1], np.float32), np.array([0, 1, 0, 1], np.float32))
        self._threshold_range = (float(corners.min()) - alpha_step, float(corners.max()) + alpha_step)

    # ---- costs ---------------------------------------------------------------------------

    def _timed(self, step, fn, rays=0):
        t0 = self.clock.now()
        out = fn()
        self.clock.charge(step, rays)
        return out, self.clock.now() - t0

    def _trace(self, lists, camera, rows, cols):
        renderer = self.renderer
        pixels = pixels_from_image_coordinates(rows, cols, camera.height)
        out, ms = self._timed("raycast", lambda: renderer.raycast_pass.run(renderer.gpu, lists, camera,
                                                                           renderer.options, pixels), len(rows))
        return out.image[rows, cols], ms

    def calibrate(self, camera: Camera) -> Calibration:
        """Measure batch overhead, per-ray cost and the reconstruction reserve for ``camera``'s viewport."""
        t0 = self.clock.now()
        h, w = camera.height, camera.width
        # A first feature buffer: curvature of the feature meshes, shaders and buffers are set up
        # once, here, not in the first frame (a 20k-face iso-surface: ~0.3 s); its background
        # is that of the reconstructions timed below.
        features, _ = self._timed("features", lambda: self.sampler.feature_buffer.render(camera))
        eligible = self.sampler.eligible(features.p_feat)
        lists, _ = self._timed("fragments", lambda: self.renderer.build_fragments(camera))
        empty = np.zeros(0, np.int64)
        batch_ms = max(self._trace(lists, camera, empty, empty)[1] for _ in range(2))
        levels, _ = self.sampler.pattern(h, w)
        rows, cols = np.nonzero(levels == 0)
        ray_ms = max(1e-6, (self._trace(lists, camera, rows, cols)[1] - batch_ms) / max(1, len(rows)))
        colors = np.zeros((h, w, 4), np.float32)

        def reconstruct(traced):
            state = reconstruction_state(traced, eligible)
            run = lambda: self._timed("reconstruct", lambda: self.sampler.reconstruct_pass.run(colors, state))[1]
            run()   # first run: shader compilation and texture allocation are not a frame's cost
            return max(run() for _ in range(2))
        # The slow cases with the coarsest level traced: rays of every level scattered over the
        # image (no tile can skip a lattice), and without it: a single traced pixel (the
        # nearest-traced fallback everywhere). They are the reserves' floors.
        coarse = levels == 0
        scattered = coarse | (np.random.default_rng(self.sampler.seed).random((h, w)) < SCATTERED_SHARE)
        single = np.zeros((h, w), bool)
        single[h // 2, w // 2] = True
        self._reserve_floor_ms = {True: max(reconstruct(coarse), reconstruct(scattered)), False: reconstruct(single)}
        self._reconstruct_ms = {True: deque(maxlen=RESERVE_WINDOW), False: deque(maxlen=RESERVE_WINDOW)}
        reserve = self.reserve_margin * self._reserve_floor_ms[True]
        sparse = max(reserve, self.reserve_margin * self._reserve_floor_ms[False])
        self.calibration = Calibration(batch_ms, ray_ms, reserve, self.clock.now() - t0, sparse, ray_ms)
        self._cheapest = {"coarse": np.inf, "rest": np.inf}   # per-ray costs measured in frames (none yet)
        self._calibrated_for = (w, h)
        return self.calibration

    def restart(self) -> None:
        """Forget the still view (call after the scene or a transfer function changed)."""
        self._view = None

    # ---- frames --------------------------------------------------------------------------

    def frame(self, camera: Camera):
        """Render one frame within the target time; returns ``(image, stats)``."""
        if self._calibrated_for != (camera.width, camera.height):
            self.calibrate(camera)
            self._view = None
        start = self.clock.now()
        timings = {}
        still = self._view is not None and same_view(camera, self._view.camera)
        if not still:
            self._view = self._new_view(camera, timings)
        view = self._view
        lists, timings["fragments"] = self._timed("fragments", lambda: self.renderer.build_fragments(camera))
        if not still and self.saliency_spacing is not None:
            self._add_saliency(lists, camera, start, timings)
        if self.mode == "hard":
            rays, batches = self._hard(lists, camera, start, still, timings)
        else:
            rays, batches = self._reactive(lists, camera, still, timings)
        image, timings["reconstruct"] = self._timed("reconstruct", lambda: self._reconstruct(view))
        if not np.array_equal(view.traced, view.eligible):
            self._note_reconstruction(self._coarse_left(view) == 0, timings["reconstruct"])
        frame_ms = self.clock.now() - start
        if self.mode == "reactive":
            self._control(still, frame_ms)
        traced, eligible = int(view.traced.sum()), int(view.eligible.sum())
        stats = {"mode": self.mode, "frame_ms": frame_ms, "target_ms": self.target_ms,
                 "over_budget": frame_ms > self.target_ms, "rays": rays, "traced": traced, "eligible": eligible,
                 "ray_fraction": rays / view.traced.size, "traced_fraction": traced / view.traced.size,
                 "converged": traced == eligible, "restarted": not still, "batches": batches,
                 "saliency_rays": view.saliency_rays if not still else 0,
                 "threshold": view.threshold, "reserve_ms": self.calibration.reserve_for(self._coarse_left(view) == 0),
                 "ray_us": self.calibration.ray_ms * 1e3,
                 "unresolved": self.sampler.reconstruct_pass.last_unresolved if traced < eligible else 0,
                 "line_overflow": dict(self._line_overflow) if not still else {},
                 "timings_ms": timings}
        return image, stats

    def _new_view(self, camera, timings) -> _ViewState:
        sampler = self.sampler
        frame, timings["features"] = self._timed("features", lambda: sampler.feature_buffer.render(camera))
        self._line_overflow = frame.overflow or {}   # GPU lines past their buffer's capacity (reported per frame)
        p_feat = frame.p_feat
        return _ViewState(camera, p_feat, sampler.eligible(p_feat), threshold=self.threshold if self.mode == "reactive" else None)

    def _add_saliency(self, lists, camera, start, timings) -> None:
        """Trace the saliency lattice (if it fits the time left) and add its saliency to ``p_feat``."""
        view, cal = self._view, self.calibration
        lattice = lattice_mask(camera.height, camera.width, self.saliency_spacing)
        rows, cols = np.nonzero(lattice & view.eligible)
        left = start + self.target_ms - cal.sparse_reserve_ms - self.clock.now()
        if cal.batch_ms + cal.ray_ms * len(rows) > self.batch_share * left:
            timings["saliency"] = 0.0   # no time for it in this frame
            return
        t0 = self.clock.now()
        colors, _ = self._trace(lists, camera, rows, cols)
        view.colors[rows, cols] = colors
        view.traced[rows, cols] = True
        view.saliency_rays = len(rows)
        s = self.saliency_spacing
        low = view.colors[::s, ::s]

        def priorities():
            view.p_feat = add_saliency(view.p_feat, saliency_priority(low, camera.height, camera.width, s,
                                                                      self.saliency_weight))
        self._timed("saliency", priorities)
        timings["saliency"] = self.clock.now() - t0

    def _hard(self, lists, camera, start, still, timings):
        view, cal, sampler = self._view, self.calibration, self.sampler
        if view.order is None:
            def order():
                _, p_patt = sampler.pattern(camera.height, camera.width)
                p_ray = sampler.ray_priority(np.clip(view.p_feat, 0.0, 1.0), p_patt)
                queue = priority_order(p_ray, view.eligible & ~view.traced, sampler.buckets, sampler.seed)
                if not self.coarse_first:
                    return queue
                return coarse_first(queue, sampler.pattern(camera.height, camera.width)[0])
            view.order, timings["priority"] = self._timed("priority", order)
        end = start + self.target_ms
        rays = batches = 0
        traced_coarse = traced_rest = False
        t_rays = self.clock.now()
        width = camera.width
        while view.cursor < len(view.order):
            t_batch = self.clock.now()
            coarse_left = self._coarse_left(view)
            n, kind = 0, "rest"
            if self.coarse_first and coarse_left:
                # The rest of the coarsest level (the queue's front) in one batch, if it fits with the
                # smaller reserve that its completion buys; it may take all of that time, since a
                # frame without it pays the larger reserve. A frame whose deadline passed before
                # its first ray (fixed steps longer than the target) is late whatever it traces:
                # it traces the coarsest level too, so that it shows a coarse image, not none.
                late = rays == 0 and t_batch >= end
                if late or cal.batch_ms + cal.coarse_ray_ms * coarse_left <= end - cal.reserve_ms - t_batch:
                    n, kind = coarse_left, "coarse"
            if not n:
                left = end - cal.reserve_for(coarse_left == 0) - t_batch
                capacity = (left - cal.batch_ms) / cal.ray_ms
                queued = len(view.order) - view.cursor
                n = min(queued, int(self.batch_share * capacity))
                if n < min(self.min_batch, queued):
                    if capacity < min(self.min_batch, queued) / self.batch_share:
                        break
                    n = min(self.min_batch, queued)
            flat = view.order[view.cursor:view.cursor + n]
            rows, cols = flat // width, flat % width
            colors, _ = self._trace(lists, camera, rows, cols)
            view.colors[rows, cols] = colors
            view.traced[rows, cols] = True
            view.cursor += n
            rays += n
            batches += 1
            # The whole batch, its bookkeeping on the host included (~0.7 ms at 256 x 256 here).
            measured = max(1e-6, (self.clock.now() - t_batch - cal.batch_ms) / n)
            self._cheapest[kind] = min(self._cheapest[kind], measured)
            if kind == "coarse":
                cal.coarse_ray_ms = _follow(cal.coarse_ray_ms, measured)
                traced_coarse = True
            else:
                cal.ray_ms = _follow(cal.ray_ms, measured)
                traced_rest = True
        # No batch, no measurement: an estimate that is too high (a slow calibration) would starve
        # every later frame. The one that kept this frame from a batch is lowered, so that a later
        # frame tries a batch and measures (lowered by STARVED_DECAY, a batch of half the
        # predicted capacity still ends in time).
        if view.cursor < len(view.order):
            coarse_left = self._coarse_left(view) if self.coarse_first else 0
            # Never below the cheapest rays measured so far (a frame that is late for another reason,
            # a large reserve, must not talk the estimate down to nothing).
            floor = {k: v if np.isfinite(v) else 0.0 for k, v in self._cheapest.items()}
            if coarse_left and not traced_coarse:
                cal.coarse_ray_ms = max(cal.coarse_ray_ms * STARVED_DECAY, floor["coarse"])
            if not coarse_left and not traced_rest:
                cal.ray_ms = max(cal.ray_ms * STARVED_DECAY, floor["rest"])
        timings["raycast"] = self.clock.now() - t_rays
        return rays, batches

    def _note_reconstruction(self, coarse_complete: bool, ms: float) -> None:
        """The reserves: ``reserve_margin`` times the slowest of the last ``RESERVE_WINDOW``
        reconstructions or of the calibration's slow cases, whichever is slower."""
        self._reconstruct_ms[coarse_complete].append(ms)
        slowest = {k: max([self._reserve_floor_ms[k], *self._reconstruct_ms[k]]) for k in (True, False)}
        cal = self.calibration
        cal.reserve_ms = self.reserve_margin * slowest[True]
        cal.sparse_reserve_ms = max(cal.reserve_ms, self.reserve_margin * slowest[False])

    def _coarse_left(self, view) -> int:
        """Object pixels of the coarsest pattern level not traced yet."""
        s = self.sampler.coarse_spacing
        return int(np.count_nonzero(view.eligible[::s, ::s] & ~view.traced[::s, ::s]))

    def _reactive(self, lists, camera, still, timings):
        view, sampler = self._view, self.sampler
        if still:
            view.threshold -= self.alpha_step   # progressive: admit the next rays, keep the traced ones

        def select():
            _, p_patt = sampler.pattern(camera.height, camera.width)
            feature = np.clip(view.p_feat, 0.0, 1.0)
            p_ray = sampler.ray_priority.with_threshold(view.threshold)(feature, p_patt)
            chosen = select_threshold(p_ray, feature, view.eligible)
            if self.coarse_first:
                levels, _ = sampler.pattern(camera.height, camera.width)
                chosen |= (levels == 0) & view.eligible
            return chosen & ~view.traced
        new, timings["priority"] = self._timed("priority", select)
        rows, cols = np.nonzero(new)
        t0 = self.clock.now()
        if len(rows):
            colors, _ = self._trace(lists, camera, rows, cols)
            view.colors[rows, cols] = colors
            view.traced[rows, cols] = True
        timings["raycast"] = self.clock.now() - t0
        return len(rows), int(len(rows) > 0)

    def _control(self, still, frame_ms) -> None:
        """Reactive mode: move ``-alpha_00`` by a fixed step from the frame time (thesis 4.4)."""
        if still:
            if frame_ms > self.target_ms:       # even the refinement is too slow: stop refining
                self._view.threshold += self.alpha_step
            return
        if frame_ms > self.target_ms:
            self.threshold += self.alpha_step
        elif frame_ms < (1.0 - self.dead_band) * self.target_ms:
            self.threshold -= self.alpha_step
        self.threshold = float(np.clip(self.threshold, *self._threshold_range))

    def _reconstruct(self, view) -> np.ndarray:
        if np.array_equal(view.traced, view.eligible):
            return view.colors.copy()     # everything traced: untraced pixels are background, 0
        return self.sampler.reconstruct_pass.run(view.colors, reconstruction_state(view.traced, view.eligible))

    def release(self) -> None:
        self.sampler.release()


def deadline_report(stats: list, target_ms: float = None) -> dict:
    """Deadline report of a sequence of frames (``FrameScheduler.frame`` stats, thesis 4.4).

    ``frames``, ``target_ms``, ``median_ms`` / ``max_ms`` frame time, ``over`` (frames over the
    target), ``over_percent``, ``worst_overrun_ms`` (0 when none), ``ray_percent`` (mean share of
    the viewport's pixels traced per frame) and ``unresolved_frames`` (frames that needed the
    whole-image nearest-traced fallback).
    """
    if not stats:
        raise GlvolError("a deadline report needs at least one frame")
    target = float(stats[0]["target_ms"] if target_ms is None else target_ms)
    times = np.array([st["frame_ms"] for st in stats], float)
    over = times > target
    return {"frames": len(stats), "target_ms": target, "median_ms": float(np.median(times)),
            "max_ms": float(times.max()), "over": int(over.sum()), "over_percent": 100.0 * float(over.mean()),
            "worst_overrun_ms": float(max(0.0, (times - target).max())),
            "ray_percent": 100.0 * float(np.mean([st["ray_fraction"] for st in stats])),
            "unresolved_frames": int(sum(st.get("unresolved", 0) > 0 for st in stats))}

