"""Guaranteed frame time (thesis 4.4), image-space saliency (4.8.1) and the temporal baselines
(frame blending, warping; 4.8). Scheduling is tested on a ModelClock, whose time advances only
by a cost model, so the tests do not depend on the speed of this machine; one loose wall-clock
test is marked slow."""
import numpy as np
import pytest

from glvol.adaptive import (AdaptiveSampler, FrameScheduler, ModelClock, TemporalBaseline, blend_frames,
                            first_hit_depth, image_errors, pattern_levels, priority_order, select_sorted,
                            spectral_residual, warp_frame)
from glvol.adaptive.saliency import SALIENCY_WEIGHT, lattice_mask, lattice_upscale
from glvol.adaptive.schedule import same_view
from glvol.bench.adaptive import mesh_scene, zoomed_orbit
from glvol.errors import GlvolError
from glvol.render.fraglist import FragmentListRenderer
from glvol.scene import Camera, Leaf, Light, Material, Mesh, Phong, Scene, Surface

SIZE = 64
#: Cost model: fixed steps (ms), 10 us per ray, 0.5 ms per batch (64 x 64: ~2600 rays meet the scene).
COSTS = {"features": 5.0, "fragments": 2.0, "priority": 1.0, "saliency": 1.0, "reconstruct": 4.0}
RAY_MS, BATCH_MS = 0.01, 0.5


def model_clock(**changes):
    return ModelClock(COSTS, RAY_MS, BATCH_MS, **changes)


@pytest.fixture(scope="module")
def setup(glctx):
    scene = mesh_scene()
    renderer = FragmentListRenderer(scene, glctx=glctx)
    cameras = zoomed_orbit(scene, SIZE, 90, 1.7)[:4]          # a rotating camera, 4 degrees a frame
    full = [renderer.render(c).image for c in cameras]
    sampler = AdaptiveSampler(renderer)
    yield renderer, sampler, cameras, full
    sampler.release()
    renderer.release()


def test_priority_order_is_the_queue_behind_select_sorted():
    rng = np.random.default_rng(1)
    p = rng.random((9, 11)).astype(np.float32)
    eligible = rng.random((9, 11)) < 0.7
    order = priority_order(p, eligible, buckets=8, seed=3)
    assert sorted(order) == sorted(np.flatnonzero(eligible))
    for budget in (0, 5, 40):
        mask = np.zeros(p.size, bool)
        mask[order[:budget]] = True
        np.testing.assert_array_equal(mask.reshape(p.shape), select_sorted(p, eligible, budget, 8, 3))
    bucket = np.minimum(((p.ravel()[order] - p[eligible].min()) / np.ptp(p[eligible]) * 8).astype(int), 7)
    assert np.all(np.diff(bucket) <= 0)                           # highest bucket first


# ---- hard mode (thesis 4.4) ------------------------------------------------------------------


def test_hard_mode_meets_the_budget_refines_a_still_view_and_restarts_on_a_view_change(setup):
    renderer, sampler, cameras, full = setup
    target = 30.0
    scheduler = FrameScheduler(renderer, target, "hard", sampler=sampler, clock=model_clock(), reserve_margin=1.25)
    fixed = COSTS["features"] + COSTS["fragments"] + COSTS["priority"] + scheduler.calibrate(cameras[0]).reserve_ms
    assert scheduler.calibration.reserve_ms == pytest.approx(1.25 * COSTS["reconstruct"])
    assert scheduler.calibration.ray_ms == pytest.approx(RAY_MS)
    ideal = (target - fixed) / RAY_MS                             # rays that fit with no batch overhead
    for camera, reference in zip(cameras, full):
        image, stats = scheduler.frame(camera)
        assert stats["restarted"] and stats["frame_ms"] <= target
        # Batches of half the remaining capacity (1241 rays of 1700 here): a 2x slower batch still fits,
        # the price is the last half-batch of time and the batch overheads.
        assert 0.65 * ideal < stats["rays"] <= ideal and stats["batches"] >= 2
        assert image_errors(image, reference)["ssim"] > 0.9
    # Still view: the same queue goes on, traced rays are kept, then the image is the full render.
    traced = [stats["traced"]]
    for _ in range(4):
        image, stats = scheduler.frame(cameras[-1])
        assert not stats["restarted"] and stats["frame_ms"] <= target
        traced.append(stats["traced"])
    assert traced[1] > traced[0] and stats["converged"] and stats["traced"] == stats["eligible"]
    np.testing.assert_array_equal(image, full[-1])
    # A view change starts a new queue.
    image, stats = scheduler.frame(cameras[0])
    assert stats["restarted"] and stats["traced"] == stats["rays"] < stats["eligible"]


class SlowdownClock(ModelClock):
    """Ray batches ``factor`` times slower from the ``after``-th on (an unexpected GPU load)."""

    def __init__(self, after, factor):
        super().__init__(COSTS, RAY_MS, BATCH_MS)
        self.after, self.factor, self.batches = after, factor, 0

    def charge(self, step, rays=0):
        self.load = 1.0
        if step == "raycast":
            self.batches += 1
            self.load = self.factor if self.batches >= self.after else 1.0
        super().charge(step, rays)


def test_hard_mode_absorbs_a_sudden_slowdown_inside_a_frame(setup):
    renderer, sampler, cameras, _ = setup
    # Calibration takes 3 batches; the slowdown hits the 2nd batch of the first frame.
    clock = SlowdownClock(after=5, factor=1.9)
    scheduler = FrameScheduler(renderer, 30.0, "hard", sampler=sampler, clock=clock)
    frames = [scheduler.frame(c)[1] for c in cameras]
    assert clock.batches > 5
    assert all(s["frame_ms"] <= 30.0 for s in frames), [s["frame_ms"] for s in frames]
    assert frames[-1]["rays"] < frames[0]["rays"] * 0.8             # the later frames plan with the new cost


def test_hard_mode_recovers_from_a_pessimistic_calibration(setup):
    # The calibration's ray batch runs 40x slower (a busy machine, or rays much costlier than
    # the frames' rays): frames first trace nothing, then lower the estimate, probe, and trace.
    renderer, sampler, cameras, _ = setup

    class BusyCalibration(ModelClock):
        def __init__(self):
            super().__init__(COSTS, RAY_MS, BATCH_MS)
            self.batches = 0

        def charge(self, step, rays=0):
            self.batches += step == "raycast"
            self.load = 40.0 if step == "raycast" and self.batches == 3 else 1.0   # 1, 2: empty batches
            super().charge(step, rays)

    scheduler = FrameScheduler(renderer, 30.0, "hard", sampler=sampler, clock=BusyCalibration())
    rays = [scheduler.frame(cameras[i % 2])[1]["rays"] for i in range(30)]
    assert rays[0] == 0 and rays[-1] > 1000, rays
    assert scheduler.calibration.ray_ms < 2 * RAY_MS


def test_hard_mode_with_a_budget_below_the_coarsest_level(setup):
    renderer, sampler, cameras, full = setup
    coarse = int((pattern_levels(SIZE, SIZE) == 0).sum())
    target = 13.9                      # 13 ms of fixed costs: time for about 40 rays, fewer than the coarsest level
    scheduler = FrameScheduler(renderer, target, "hard", sampler=sampler, clock=model_clock(), min_batch=8,
                               reserve_margin=1.25)
    image, stats = scheduler.frame(cameras[0])
    assert 0 < stats["rays"] < coarse and stats["frame_ms"] <= target and np.all(np.isfinite(image))
    first = image_errors(image, full[0])["aapd"]
    for _ in range(3):
        image, stats = scheduler.frame(cameras[0])
    assert image_errors(image, full[0])["aapd"] < first           # still frames refine it
    # A budget below the fixed costs (8 ms) is missed whatever the frame does: it says it is over
    # budget and traces the coarsest level, for a coarse image instead of none.
    image, late = FrameScheduler(renderer, 5.0, "hard", sampler=sampler, clock=model_clock()).frame(cameras[0])
    coarse_object_pixels = int(((pattern_levels(SIZE, SIZE) == 0) & scheduler._view.eligible).sum())
    assert late["over_budget"] and late["rays"] == coarse_object_pixels and late["batches"] == 1
    assert image_errors(image, full[0])["ssim"] > 0.4         # an empty image: 0.17
    # Without coarse_first it traces nothing.
    _, empty = FrameScheduler(renderer, 5.0, "hard", sampler=sampler, clock=model_clock(),
                              coarse_first=False).frame(cameras[0])
    assert empty["over_budget"] and empty["rays"] == 0


class CoarseAwareClock(ModelClock):
    """A reconstruction that costs ``sparse_ms`` when the coarsest level was not traced (the
    nearest-traced fallback floods the whole image), ``COSTS["reconstruct"]`` when it was."""

    def __init__(self, sparse_ms):
        super().__init__(COSTS, RAY_MS, BATCH_MS)
        self.sparse_ms, self.reconstruct_pass = sparse_ms, None

    def charge(self, step, rays=0):
        super().charge(step, rays)
        if step == "reconstruct" and not self.reconstruct_pass.last_coarse_complete:
            self.t_ms += self.sparse_ms - COSTS["reconstruct"]


def test_hard_mode_traces_the_coarsest_level_first_when_that_buys_the_smaller_reserve(setup):
    renderer, sampler, cameras, full = setup
    clock = CoarseAwareClock(sparse_ms=20.0)
    clock.reconstruct_pass = sampler.reconstruct_pass
    scheduler = FrameScheduler(renderer, 20.0, "hard", sampler=sampler, clock=clock, reserve_margin=1.25)
    cal = scheduler.calibrate(cameras[0])
    assert cal.reserve_ms == pytest.approx(1.25 * COSTS["reconstruct"]) and cal.sparse_reserve_ms == pytest.approx(25.0)
    # 8 ms of fixed steps + 5 ms reserve leave 7 ms: the coarse level (~40 rays) and more fit; with the
    # 25 ms reserve of a frame without it, nothing would.
    coarse = (pattern_levels(SIZE, SIZE) == 0)
    for camera in cameras[:2]:
        image, stats = scheduler.frame(camera)
        assert stats["frame_ms"] <= 20.0 and stats["rays"] > 0
        assert scheduler._coarse_left(scheduler._view) == 0 and stats["reserve_ms"] == pytest.approx(5.0)
        assert stats["rays"] > int((coarse & scheduler._view.eligible).sum())
    # The thesis's order (priority alone) cannot promise the coarse level, so it plans with the larger reserve.
    plain = FrameScheduler(renderer, 20.0, "hard", sampler=sampler, clock=clock, coarse_first=False, reserve_margin=1.25)
    assert plain.frame(cameras[0])[1]["rays"] == 0


def test_orbit_turns_the_eye_about_the_target_and_the_deadline_report_counts_overruns():
    from glvol.adaptive import deadline_report
    from glvol.scene import orbit

    camera = Camera(eye=(10, 0, 3), target=(1, 0, 3), up=(0, 0, 1), width=32, height=24)
    cams = orbit(camera, 201, 1.8)
    assert np.allclose(cams[0].eye, camera.eye) and np.allclose(cams[200].eye, camera.eye)   # a full turn
    step = [np.degrees(np.arccos(np.clip(np.dot(a.eye - a.target, b.eye - b.target) / 81.0, -1, 1)))
            for a, b in zip(cams, cams[1:])]
    assert np.allclose(step, 1.8) and all(c.width == 32 and np.allclose(c.up, (0, 0, 1)) for c in cams)
    with pytest.raises(GlvolError, match="at least one frame"):
        orbit(camera, 0)
    stats = [{"frame_ms": t, "target_ms": 10.0, "ray_fraction": 0.25, "unresolved": u}
             for t, u in ((8.0, 0), (12.5, 0), (9.9, 3), (10.0, 0))]
    report = deadline_report(stats)
    assert report["over"] == 1 and report["over_percent"] == 25.0 and report["worst_overrun_ms"] == 2.5
    assert report["max_ms"] == 12.5 and report["ray_percent"] == 25.0 and report["unresolved_frames"] == 1
    assert deadline_report(stats, 20.0)["worst_overrun_ms"] == 0.0
    with pytest.raises(GlvolError, match="at least one frame"):
        deadline_report([])


# ---- reactive mode (thesis 4.4) --------------------------------------------------------------


def test_reactive_mode_steers_alpha_00_to_the_target_and_refines_a_still_view(setup):
    renderer, sampler, cameras, _ = setup
    target = 25.0
    scheduler = FrameScheduler(renderer, target, "reactive", sampler=sampler, clock=model_clock(), threshold=1.6,
                               alpha_step=0.1)
    orbit = cameras * 6
    frames = [scheduler.frame(c)[1] for c in orbit]
    # The first frames are too fast (threshold 1.6: little more than the contours): the threshold falls.
    assert frames[0]["frame_ms"] < 0.9 * target and frames[1]["threshold"] < frames[0]["threshold"]
    late = [s["frame_ms"] for s in frames[-8:]]   # measured: 23.8-24.5 ms from the 13th frame on
    assert 0.75 * target < np.mean(late) < 1.1 * target, late      # holds the target within one step
    assert frames[-1]["threshold"] < 1.0
    # An overrun raises the threshold (alpha_00 falls by one step).
    scheduler.clock.load = 3.0
    before = scheduler.threshold
    _, stats = scheduler.frame(cameras[1])
    assert stats["frame_ms"] > target and scheduler.threshold == pytest.approx(before + 0.1)
    scheduler.clock.load = 1.0
    # Still view: only the newly admitted rays are traced; the image grows towards every pixel.
    still = [scheduler.frame(cameras[1])[1] for _ in range(6)]
    assert all(not s["restarted"] for s in still)
    assert all(b["traced"] == a["traced"] + b["rays"] for a, b in zip(still, still[1:]))
    assert still[-1]["traced"] > still[0]["traced"] and still[-1]["frame_ms"] < still[0]["frame_ms"] + 5


def test_scheduler_arguments_are_checked(setup):
    renderer, sampler, cameras, _ = setup
    with pytest.raises(GlvolError, match="mode must be one of"):
        FrameScheduler(renderer, 10.0, "soft", sampler=sampler)
    with pytest.raises(GlvolError, match="target frame time"):
        FrameScheduler(renderer, 0.0, sampler=sampler)
    with pytest.raises(GlvolError, match="saliency lattice spacing"):
        FrameScheduler(renderer, 10.0, sampler=sampler, saliency_spacing=3)
    with pytest.raises(GlvolError, match="unknown steps"):
        ModelClock({"shading": 1.0})
    c = cameras[0]
    assert same_view(c, c.with_viewport(c.width, c.height)) and not same_view(c, cameras[1])


# ---- saliency (thesis 4.8.1) -----------------------------------------------------------------


def test_spectral_residual_saliency_peaks_at_the_odd_patch_and_upscales_through_the_lattice():
    image = np.full((16, 16, 4), 0.5, np.float32)
    image[4:6, 10:12, :3] = 1.0
    saliency = spectral_residual(image)
    assert saliency.shape == (16, 16) and saliency.max() == 1.0
    y, x = np.unravel_index(saliency.argmax(), saliency.shape)
    assert abs(y - 4.5) <= 2.5 and abs(x - 10.5) <= 2.5
    assert saliency[12:, :4].mean() < 0.2 * saliency[3:7, 9:13].mean()
    assert not spectral_residual(np.full((8, 8, 3), 0.3)).any()    # nothing stands out
    low = np.arange(12, dtype=np.float32).reshape(3, 4)
    up = lattice_upscale(low, 9, 13, 4)
    np.testing.assert_allclose(up[::4, ::4], low)                  # exact on the lattice
    assert up[2, 2] == pytest.approx(low[:2, :2].mean())           # bilinear between
    assert lattice_mask(9, 13, 4).sum() == 12


def test_saliency_adds_lowest_priorities_from_reused_lattice_rays(glctx):
    # A textured look without object-space features inside: a flat slab seen head-on, lit by a
    # spot-like point light whose highlight no feature line marks.
    slab = Leaf(material=Material((0.8, 0.8, 0.8), 0.0, Surface((0.8, 0.8, 0.8), 1.0, Phong(0.1, 0.6, 0.9, 200))),
                boundary=Mesh.box((-20, -20, -1), (20, 20, 0)), name="slab")
    scene = Scene([slab], lights=[Light("point", position=(6, 6, 8), intensity=1.0)])
    renderer = FragmentListRenderer(scene, glctx=glctx)
    camera = Camera(eye=(0, 0, 40), target=(0, 0, 0), up=(0, 1, 0), fov_y=40, width=SIZE, height=SIZE)
    full = renderer.render(camera).image
    sampler = AdaptiveSampler(renderer, priorities={"ridges": 0.0, "valleys": 0.0})
    scheduler = FrameScheduler(renderer, 1000.0, "hard", sampler=sampler, clock=model_clock(), saliency_spacing=4)
    image, stats = scheduler.frame(camera)
    lattice = lattice_mask(SIZE, SIZE, 4)
    view = scheduler._view
    assert stats["saliency_rays"] == int((lattice & view.eligible).sum()) > 0
    np.testing.assert_array_equal(view.colors[lattice & view.eligible], full[lattice & view.eligible])  # reused
    inside = view.eligible & (view.p_feat < 0.3)
    assert 0 < view.p_feat[inside].max() <= SALIENCY_WEIGHT     # below every feature priority
    # The highlight is where the saliency is high.
    luminance = full[..., :3].mean(-1)
    bright = inside & (luminance > np.percentile(luminance[inside], 95))
    assert view.p_feat[bright].mean() > 2 * view.p_feat[inside].mean()
    assert stats["converged"]                                  # a generous budget traces everything
    sampler.release()
    renderer.release()


# ---- frame blending and warping (thesis 4.8) -------------------------------------------------


def test_first_hit_depth_of_a_sphere_and_an_identity_warp(glctx):
    scene = Scene([Leaf(material=Material((1, 1, 1), 0.0, Surface((1, 1, 1), 1.0)), boundary=Mesh.sphere(5.0, subdivisions=4),
                        name="ball")], lights=[Light("headlight")])
    renderer = FragmentListRenderer(scene, glctx=glctx)
    camera = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30.0, width=33, height=33)
    depth = first_hit_depth(renderer.build_fragments(camera))
    assert depth[16, 16] == pytest.approx(25.0, abs=0.05)          # D - R on the axis
    assert np.isinf(depth[0, 0]) and np.isfinite(depth).sum() > 100
    image = renderer.render(camera).image
    warped, covered = warp_frame(image, depth, camera, camera)
    np.testing.assert_array_equal(covered, np.isfinite(depth))
    np.testing.assert_array_equal(warped[covered], image[covered])
    renderer.release()


def test_warp_to_a_nearby_view_matches_its_render_where_covered(setup):
    renderer, _, cameras, full = setup
    depth = first_hit_depth(renderer.build_fragments(cameras[0]))
    warped, covered = warp_frame(full[0], depth, cameras[0], cameras[1])
    objects = first_hit_depth(renderer.build_fragments(cameras[1])) < np.inf
    assert (covered & objects).sum() > 0.8 * objects.sum()
    # Shading changes with the headlight and edges move by a pixel: most covered pixels still agree.
    error = np.abs(warped - full[1])[covered].max(-1)
    assert np.median(error) < 0.02 and np.mean(error < 0.1) > 0.9


def test_temporal_baselines_blend_and_warp(setup):
    renderer, _, cameras, full = setup
    a, b = np.zeros((2, 2, 4)), np.ones((2, 2, 4))
    np.testing.assert_allclose(blend_frames(a, b, 0.25), 0.25)
    blend = TemporalBaseline(renderer, SIZE * SIZE // 4, "blend", blend_weight=0.5)
    first, stats = blend.frame(cameras[0])
    second, _ = blend.frame(cameras[1])
    from glvol.adaptive import render_regular

    regular = render_regular(renderer, cameras[1], SIZE * SIZE // 4)[0]
    np.testing.assert_allclose(second, 0.5 * first + 0.5 * regular, atol=1e-6)
    assert stats["rays"] == (SIZE // 2) ** 2
    # Warping at a still view: every pixel is traced in turn, so the image becomes the full render.
    rays = SIZE * SIZE // 4
    warp = TemporalBaseline(renderer, rays, "warp")
    for camera in cameras:
        image, stats = warp.frame(camera)
        assert stats["rays"] == rays
    assert image_errors(image, full[-1])["ssim"] > 0.8
    for _ in range(4):
        image, stats = warp.frame(cameras[-1])
    assert stats["covered"] > 0.5
    np.testing.assert_allclose(image, full[-1], atol=1e-6)
    with pytest.raises(GlvolError, match="method must be one of"):
        TemporalBaseline(renderer, 10, "morph")


# ---- wall clock --------------------------------------------------------------------------


@pytest.mark.slow
def test_hard_mode_on_the_wall_clock_mostly_meets_a_loose_budget(setup):
    renderer, sampler, cameras, full = setup
    cameras = zoomed_orbit(renderer.scene, 128, 90, 1.7)[:12]
    probe = FrameScheduler(renderer, 1e4, "hard", sampler=sampler)
    probe.frame(cameras[0])
    probe.frame(cameras[1])
    _, stats = probe.frame(cameras[2])
    fixed = stats["timings_ms"]["features"] + stats["timings_ms"]["fragments"] + probe.calibration.reserve_ms
    target = 2.0 * fixed + 5.0
    scheduler = FrameScheduler(renderer, target, "hard", sampler=sampler)
    frames = [scheduler.frame(c)[1] for c in cameras]
    over = [s["frame_ms"] for s in frames if s["frame_ms"] > 1.3 * target]
    assert len(over) <= 2, (target, [s["frame_ms"] for s in frames])
    assert all(s["rays"] > 0 for s in frames)
