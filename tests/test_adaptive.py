"""Feature-guided adaptive sampling (thesis 4.3-4.4): pattern, priorities, jump flooding,
feature buffer, diamond-square reconstruction, and adaptive renders against full renders."""
import numpy as np
import pytest

from glvol.adaptive import (AdaptiveSampler, FeatureMesh, JumpFloodPass, RayPriority, ReconstructPass, image_errors,
                            pattern_levels, pattern_priority, render_adaptive, render_regular, select_sorted,
                            select_threshold)
from glvol.adaptive.features import FeatureBuffer, check_priorities, default_iso_level
from glvol.adaptive.passes import STATE_BACKGROUND, STATE_TRACED, STATE_UNTRACED, jump_steps, upscale_bilinear
from glvol.bench.adaptive import mesh_scene, volume_scene, zoomed_orbit
from glvol.errors import GlvolError
from glvol.render.fraglist import FragmentListRenderer
from glvol.scene import Camera, Leaf, Light, Material, Mesh, Scene, Surface


def affine_image(height, width):
    y, x = np.mgrid[0:height, 0:width]
    return np.stack([0.3 + 0.011 * x - 0.017 * y, 0.5 + 0 * x, 0.002 * x + 0.004 * y, 1 - 0.01 * x], -1).astype(np.float32)


# ---- pattern and priorities (thesis 4.3.2-4.3.3) -------------------------------------------


def test_pattern_levels_refine_square_diamond_square_down_to_every_pixel():
    levels = pattern_levels(64, 64)
    # Per 8 x 8 block: the 8 x 8 square lattice, its centres, then twice as many per level.
    assert [int((levels == l).sum()) // 64 for l in range(7)] == [1, 1, 2, 4, 8, 16, 32]
    assert levels.min() == 0 and levels.max() == 6
    block = levels[:9, :9]
    assert block[0, 0] == block[0, 8] == block[8, 8] == 0       # square corners
    assert block[4, 4] == 1                                      # square centre -> diamonds
    assert block[0, 4] == block[4, 0] == block[4, 8] == 2        # diamond centres -> squares of 4
    assert block[2, 2] == block[6, 2] == 3 and block[2, 0] == 4 and block[1, 1] == 5 and block[0, 1] == 6
    # Lattice k (levels <= k) is a square lattice for even k.
    for k, spacing in ((0, 8), (2, 4), (4, 2), (6, 1)):
        y, x = np.nonzero(levels <= k)
        assert np.all(y % spacing == 0) and np.all(x % spacing == 0) and len(y) == (64 // spacing) ** 2
    p = pattern_priority(levels)
    assert p[0, 0] == 1.0 and p[0, 1] == 0.0 and np.isclose(p[4, 4], 5 / 6)   # linear per level (Fig. 4.3)
    assert pattern_levels(3, 5, coarse_spacing=2).tolist() == [[0, 2, 0, 2, 0], [2, 1, 2, 1, 2], [0, 2, 0, 2, 0]]
    with pytest.raises(GlvolError, match="power of two"):
        pattern_levels(8, 8, coarse_spacing=6)


def test_ray_priority_is_eq_4_2_and_modes_select_as_documented():
    alpha = RayPriority()
    assert alpha(0.0, 0.0) == 0.5 and alpha(1.0, 1.0) == 2.0 and np.isclose(alpha(0.5, 0.2), 0.5 + 0.25 + 0.1 + 0.05)
    quad = RayPriority(0, 0, 0, 0, a20=1.0, a02=2.0)
    assert np.isclose(quad(0.5, 0.5), 0.25 + 0.5)
    p_feat = np.array([[1.0, 0.0, 0.3, 0.0]])
    p_patt = np.array([[0.0, 1.0, 0.0, 0.0]])
    eligible = np.array([[True, True, True, False]])
    p_ray = alpha.with_threshold(1.2)(p_feat, p_patt)   # a00 = -1.2
    # A primary feature (black) is traced whatever its priority; the rest above the threshold.
    assert select_threshold(p_ray, p_feat, eligible).tolist() == [[True, False, False, False]]
    assert select_threshold(alpha.with_threshold(0.1)(p_feat, p_patt), p_feat, eligible).tolist() == \
        [[True, True, True, False]]
    p = np.arange(20, dtype=np.float32).reshape(4, 5)
    chosen = select_sorted(p, np.ones_like(p, bool), 6, buckets=20)
    assert chosen.sum() == 6 and set(p[chosen]) == set(range(14, 20))
    assert select_sorted(p, p % 2 == 0, 100).sum() == 10    # budget above the eligible count: all of them
    with pytest.raises(GlvolError, match="unknown feature kind"):
        check_priorities({"creases": 0.5})


def test_sorted_mode_completes_the_coarsest_level_before_features_outrank_it():
    # Features (p_feat 0.5) everywhere but on the 8 x 8 lattice put the 48 rays of levels 1-2
    # per 32 x 32 above it (p_ray 1.375 and 1.25 against 1.0): a budget of one lattice's worth
    # goes to them in plain priority order, and to the lattice with the coarsest level first.
    levels = pattern_levels(32, 32)
    p_feat = np.full((32, 32), 0.5, np.float32)
    p_feat[levels == 0] = 0.0
    p_ray = RayPriority()(p_feat, pattern_priority(levels))
    eligible = np.ones_like(levels, bool)
    budget = int((levels == 0).sum())
    plain = select_sorted(p_ray, eligible, budget)
    first = select_sorted(p_ray, eligible, budget, levels=levels)
    assert not plain[levels == 0].any()
    assert first.sum() == budget and first[levels == 0].all()
    more = select_sorted(p_ray, eligible, budget + 10, levels=levels)      # the rest in priority order
    assert more[levels == 0].all() and more.sum() == budget + 10


# ---- GPU passes ------------------------------------------------------------------------------


@pytest.mark.parametrize("shape, density", [((23, 31), 0.02), ((64, 40), 0.004)])
def test_jump_flooding_equals_a_brute_force_distance_transform(glctx, shape, density):
    from scipy import ndimage

    seeds = np.random.default_rng(7).random(shape) < density
    seeds[3, 5] = True
    nearest = JumpFloodPass(glctx).nearest(seeds.astype(np.float32), 0.5)
    y, x = np.mgrid[0:shape[0], 0:shape[1]]
    d2 = (nearest[..., 0] - x) ** 2 + (nearest[..., 1] - y) ** 2
    reference = ndimage.distance_transform_edt(~seeds) ** 2
    np.testing.assert_array_equal(d2, np.round(reference).astype(int))
    assert np.all(seeds[nearest[..., 1], nearest[..., 0]])          # every answer is a seed
    assert jump_steps(23, 31) == [16, 8, 4, 2, 1, 2, 1]


def falloff_reference(p_line, radius):
    """p_feat by brute force: every object pixel against every feature pixel (numpy, float64)."""
    ys, xs = np.nonzero(p_line > 0)
    out = np.where(p_line < 0, -1.0, p_line).astype(np.float64)
    for y, x in zip(*np.nonzero(p_line >= 0)):
        d2 = (ys - y) ** 2 + (xs - x) ** 2
        if not len(d2):
            continue
        nearest = d2 == d2.min()
        p = p_line[ys[nearest], xs[nearest]].max()                  # as near: the higher priority
        out[y, x] = max(out[y, x], p * max(0.0, 1.0 - np.sqrt(d2.min()) / radius))
    return out


@pytest.mark.parametrize("shape, radius", [((31, 45), 6.0), ((20, 17), 2.5)])
def test_feature_falloff_equals_a_brute_force_reference(glctx, shape, radius):
    from glvol.adaptive.passes import FeatureFalloffPass

    rng = np.random.default_rng(11)
    color = np.full(shape + (3,), 255, np.uint8)                    # white: featureless object
    color[:, :4] = (255, 0, 0)                                       # red: background
    grey = rng.integers(0, 230, size=shape).astype(np.uint8)         # features of random priority
    lines = rng.random(shape) < 0.03
    lines[:, :4] = False
    color[lines] = grey[lines, None]
    color[:12, 4:23] = 255
    color[5, 10] = color[5, 16] = 0                                  # two primaries 6 apart, nothing else near
    p_line, p_feat = FeatureFalloffPass(glctx).apply(color, radius)
    expected_line = 1.0 - color.mean(axis=2) / 255.0
    expected_line[:, :4] = -1.0
    np.testing.assert_allclose(p_line, expected_line, atol=1e-6)
    np.testing.assert_allclose(p_feat, falloff_reference(p_line, radius), atol=2e-6)
    assert p_feat[5, 13] == pytest.approx(max(0.0, 1.0 - 3.0 / radius))   # halfway between them
    with pytest.raises(GlvolError, match="radius"):
        FeatureFalloffPass(glctx).apply(color, -1.0)


def test_reconstruction_is_exact_for_affine_images_at_every_pattern_prefix(glctx):
    h, w = 33, 41   # 8k + 1: every cell of the pattern lies inside the image
    image = affine_image(h, w)
    levels = pattern_levels(h, w)
    recon = ReconstructPass(glctx)
    for k in range(7):
        state = np.where(levels <= k, STATE_TRACED, STATE_UNTRACED)
        out = recon.run(np.where(state[..., None] > 0, image, 99.0), state)   # untraced values are never read
        np.testing.assert_allclose(out, image, atol=2e-6, err_msg=f"levels 0..{k} traced")
    # Any traced set that contains level 0 (missing anchors come from the coarser level).
    rng = np.random.default_rng(3)
    state = np.where((levels == 0) | (rng.random((h, w)) < 0.15), STATE_TRACED, STATE_UNTRACED)
    np.testing.assert_allclose(recon.run(image, state), image, atol=2e-6)


def test_reconstruction_of_the_full_pattern_is_the_identity_and_background_stays_zero(glctx):
    rng = np.random.default_rng(0)
    image = rng.random((20, 27, 4)).astype(np.float32)
    state = np.full((20, 27), STATE_TRACED)
    state[:, :5] = STATE_BACKGROUND
    out = ReconstructPass(glctx).run(image, state)
    np.testing.assert_array_equal(out[:, 5:], image[:, 5:])
    assert not out[:, :5].any()


def test_reconstruction_hard_cases_odd_sizes_coarsest_level_only_and_nothing_traced(glctx):
    recon = ReconstructPass(glctx)
    h, w = 37, 29   # odd, not 8k + 1: cells stick out at the right and bottom
    levels = pattern_levels(h, w)
    coarse = np.where(levels == 0, STATE_TRACED, STATE_UNTRACED)
    constant = np.full((h, w, 4), 0.25, np.float32)
    np.testing.assert_allclose(recon.run(constant, coarse), constant, atol=1e-6)
    image = affine_image(h, w)
    out = recon.run(image, coarse)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out[:33, :25], image[:33, :25], atol=2e-6)   # inside the last full cells: exact
    assert np.abs(out - image).max() < 0.1                                  # beyond them: bounded extrapolation
    # A single traced pixel: everything else takes its value (nearest traced pixel).
    one = np.full((h, w), STATE_UNTRACED)
    one[10, 12] = STATE_TRACED
    np.testing.assert_allclose(recon.run(image, one), np.broadcast_to(image[10, 12], image.shape))
    assert not recon.run(image, np.full((h, w), STATE_UNTRACED)).any()     # nothing traced: 0


def reconstruct_reference(colors, state, spacing=8):
    """Diamond-square reconstruction (thesis 4.3.4) pixel by pixel in Python: the definition of
    glsl/adaptive/reconstruct*.comp, written independently of its optimizations."""
    h, w = state.shape
    levels = pattern_levels(h, w, spacing)
    KNOWN, ABSENT, MISSING = 0, 1, 2
    inside = lambda x, y: 0 <= x < w and 0 <= y < h

    def traced(x, y, allow):
        if not inside(x, y):
            return (ABSENT if allow else MISSING), None
        if state[y, x] == STATE_BACKGROUND:
            return ABSENT, None
        return (KNOWN, colors[y, x]) if state[y, x] == STATE_TRACED else (MISSING, None)

    def anchor(x, y, allow):
        s, v = traced(x, y, allow)
        if s != MISSING or not inside(x, y) or levels[y, x] == 0:
            return s, v
        m = int(levels[y, x])
        d = spacing >> ((m - 1) // 2 + 1)
        offsets = [(-d, -d), (d, -d), (-d, d), (d, d)] if m % 2 else [(-d, 0), (d, 0), (0, -d), (0, d)]
        parents = [traced(x + ox, y + oy, allow) for ox, oy in offsets]
        known = [v for s, v in parents if s == KNOWN]
        if any(s == MISSING for s, _ in parents) or not known:
            return MISSING, None
        return KNOWN, np.mean(known, axis=0)

    def cell(x, y, k):
        if k % 2 == 0:
            sp = spacing >> (k // 2)
            x0, y0 = (x // sp) * sp, (y // sp) * sp
            fx, fy = (x - x0) / sp, (y - y0) / sp
            corners = [(x0, y0), (x0 + sp, y0), (x0, y0 + sp), (x0 + sp, y0 + sp)]
        else:
            d = spacing >> ((k - 1) // 2 + 1)
            a, b = x + y, x - y
            u0, v0 = a // (2 * d), b // (2 * d)
            fx, fy = (a - 2 * d * u0) / (2 * d), (b - 2 * d * v0) / (2 * d)
            corners = [(d * (u0 + v0), d * (u0 - v0)), (d * (u0 + 1 + v0), d * (u0 + 1 - v0)),
                       (d * (u0 + v0 + 1), d * (u0 - v0 - 1)), (d * (u0 + v0 + 2), d * (u0 - v0))]
        return corners, [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]

    ty, tx = np.nonzero(state == STATE_TRACED)
    out = np.zeros_like(colors)
    for y, x in zip(*np.nonzero(state == STATE_UNTRACED)):
        value = None
        for allow in (False, True):
            for k in range(int(levels[y, x]), -1, -1):
                total, acc, complete = 0.0, 0.0, True
                for (cx, cy), wgt in zip(*cell(x, y, k)):
                    if wgt <= 0:
                        continue
                    s, v = anchor(cx, cy, allow)
                    if s == MISSING:
                        complete = False
                        break
                    if s == KNOWN:
                        acc, total = acc + wgt * v, total + wgt
                if complete and total > 0:
                    value = acc / total
                    break
            if value is not None:
                break
        if value is None and len(ty):      # the nearest traced pixel, ties to the smaller (y, x)
            d2 = (ty - y) ** 2 + (tx - x) ** 2
            best = np.lexsort((tx, ty, d2))[0]
            value = colors[ty[best], tx[best]]
        out[y, x] = 0 if value is None else value
    out[state == STATE_TRACED] = colors[state == STATE_TRACED]
    return out


def test_reconstruction_equals_a_pixel_by_pixel_reference(glctx):
    # Non-affine colours, so that a cell of the wrong lattice shows; traced sets like a hard-mode
    # frame's (coarse level + clusters of finer rays), random ones, background and odd sizes.
    rng = np.random.default_rng(8)
    recon = ReconstructPass(glctx)
    for h, w in ((35, 42), (24, 24)):
        colors = rng.random((h, w, 4)).astype(np.float32)
        levels = pattern_levels(h, w)
        y, x = np.mgrid[0:h, 0:w]
        background = (x - 0.6 * w) ** 2 + (y - 0.4 * h) ** 2 < (0.25 * min(h, w)) ** 2
        cluster = (np.abs(x - 9) < 5) & (np.abs(y - 10) < 6) & (rng.random((h, w)) < 0.6)
        for traced in (levels == 0, (levels == 0) | cluster, (levels == 0) | (rng.random((h, w)) < 0.2),
                       rng.random((h, w)) < 0.1, (levels <= 2) & (x < w // 2)):
            for with_background in (False, True):
                state = np.where(traced, STATE_TRACED, STATE_UNTRACED)
                if with_background:
                    state = np.where(background, STATE_BACKGROUND, state)
                state = state.astype(np.float32)
                np.testing.assert_allclose(recon.run(colors, state), reconstruct_reference(colors, state),
                                           atol=2e-6, err_msg=f"{h}x{w}, background {with_background}")


def test_reconstruction_without_a_cell_takes_the_nearest_traced_pixel_near_or_far(glctx):
    # Pixels that no complete cell covers take their nearest traced pixel: with the coarsest level
    # traced, by a local search within COARSE_SPACING pixels, else (and beyond that) by jump
    # flooding over the whole image, for the pixels counted in last_unresolved.
    from scipy import ndimage

    recon = ReconstructPass(glctx)
    h, w = 40, 64
    image = np.random.default_rng(5).random((h, w, 4)).astype(np.float32)
    nearest = lambda state: image[tuple(ndimage.distance_transform_edt(state != STATE_TRACED, return_indices=True)[1])]
    sparse = np.full((h, w), STATE_UNTRACED)
    sparse[5, 9] = sparse[30, 50] = STATE_TRACED             # no cell anywhere is complete
    np.testing.assert_array_equal(recon.run(image, sparse), nearest(sparse))
    assert recon.last_unresolved == h * w - 2
    # A thin object next to the background, the coarsest level traced: resolved locally.
    levels = pattern_levels(h, w)
    thin = np.full((h, w), STATE_BACKGROUND)
    thin[:, 20:23] = STATE_UNTRACED                         # a 3-pixel column; coarse lattice at x = 16, 24
    thin[:, 24] = np.where(levels[:, 24] == 0, STATE_TRACED, STATE_UNTRACED)
    out = recon.run(image, thin)
    assert recon.last_unresolved == 0
    traced = image[:, 24][thin[:, 24] == STATE_TRACED]     # cells or nearest: values of the traced pixels
    inside = out[:, 20:23].reshape(-1, 4)
    assert np.all((inside >= traced.min(0) - 1e-6) & (inside <= traced.max(0) + 1e-6))
    assert not out[thin == STATE_BACKGROUND].any()
    # An island farther than 8 pixels from every traced pixel: jump flooding for its pixels only.
    island = thin.copy()
    island[18:21, 42:45] = STATE_UNTRACED                   # between coarse points, all background
    out = recon.run(image, island)
    assert recon.last_unresolved == 9
    np.testing.assert_array_equal(out[18:21, 42:45], nearest(island)[18:21, 42:45])


def test_bilinear_upscaling_baseline_keeps_affine_images_in_the_interior():
    low = affine_image(8, 10)
    up = upscale_bilinear(low, 16, 20)
    # Output pixel (i, j) samples the input at ((i + 0.5) / 2 - 0.5, (j + 0.5) / 2 - 0.5).
    y, x = np.mgrid[1:15, 1:19]
    sy, sx = (y + 0.5) / 2 - 0.5, (x + 0.5) / 2 - 0.5
    expected = 0.3 + 0.011 * sx - 0.017 * sy
    np.testing.assert_allclose(up[1:-1, 1:-1, 0], expected, atol=1e-6)


# ---- feature buffer (thesis 4.3.1) -----------------------------------------------------------


def sphere_setup(glctx, size=64, distance=30.0, radius=5.0, **priorities):
    sphere = Mesh.sphere(radius, subdivisions=4)
    camera = Camera(eye=(0, -distance, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30.0, width=size, height=size)
    buffer = FeatureBuffer(glctx, [FeatureMesh(sphere.vertices, sphere.faces.astype(np.int64))],
                           priorities={**{k: 0.0 for k in ("exterior_silhouette", "ridges", "valleys",
                                                          "suggestive_contours", "suggestive_highlights")},
                                       **priorities}, falloff_radius=4.0)
    return buffer, camera


def test_feature_buffer_of_a_sphere_has_its_contour_on_the_projected_circle(glctx):
    size, distance, radius = 64, 30.0, 5.0
    buffer, camera = sphere_setup(glctx, size, distance, radius)
    frame = buffer.render(camera)
    # Silhouette of a sphere seen from distance D: the cone of half-angle asin(R / D).
    r_px = np.tan(np.arcsin(radius / distance)) / np.tan(np.radians(15.0)) * size / 2
    y, x = np.mgrid[0:size, 0:size]
    r = np.hypot(x + 0.5 - size / 2, y + 0.5 - size / 2)
    black = np.all(frame.color == 0, axis=-1)
    red = np.all(frame.color == [255, 0, 0], axis=-1)
    white = np.all(frame.color == 255, axis=-1)
    assert black.sum() > 2 * np.pi * r_px * 0.8                       # a closed contour, about one pixel wide
    assert np.all(np.abs(r[black] - r_px) < 1.5)
    assert np.all(red[r > r_px + 1.5]) and not red[r < r_px - 1.5].any()
    assert np.all(white[r < r_px - 1.5])                              # hidden lines removed, no other features
    np.testing.assert_array_equal(frame.p_line[black], 1.0)
    # Falloff: 1 - d / 4 inside the disc, background -1.
    inner = (r < r_px - 6)
    np.testing.assert_array_equal(frame.p_feat[inner], 0.0)
    ring = (r < r_px - 1.5) & (r > r_px - 3.0)
    assert np.all((frame.p_feat[ring] > 0.1) & (frame.p_feat[ring] < 1.0))
    assert np.all(frame.p_feat[red] == -1.0)


def test_feature_buffer_greys_are_one_minus_the_priority_table(glctx):
    buffer, camera = sphere_setup(glctx, contours=0.6)
    frame = buffer.render(camera)
    grey = frame.color[..., 0][frame.p_line > 0]
    assert len(grey) > 50 and np.all(np.abs(grey.astype(int) - round(0.4 * 255)) <= 1)
    np.testing.assert_allclose(frame.p_line[frame.p_line > 0], 0.6, atol=1 / 255)


# ---- adaptive renders ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def mesh_setup(glctx):
    scene = mesh_scene()
    renderer = FragmentListRenderer(scene, glctx=glctx)
    camera = zoomed_orbit(scene, 96, 3, 1.7)[1]
    full = renderer.render(camera).image
    yield renderer, camera, full
    renderer.release()


def test_adaptive_render_with_all_rays_equals_the_full_render(mesh_setup):
    renderer, camera, full = mesh_setup
    result = render_adaptive(renderer, camera, budget_rays=camera.width * camera.height)
    np.testing.assert_array_equal(result.image, full)
    assert result.stats["rays"] == result.stats["object_pixels"] < camera.width * camera.height
    assert not full[~result.mask].any()                      # untraced pixels are background: nothing there


def test_feature_guided_beats_regular_subsampling_at_a_quarter_of_the_rays(mesh_setup):
    renderer, camera, full = mesh_setup
    rays = camera.width * camera.height // 4
    guided = render_adaptive(renderer, camera, budget_rays=rays)
    regular, regular_stats, _ = render_regular(renderer, camera, rays)
    assert guided.stats["rays"] == rays == regular_stats["rays"]
    g, r = image_errors(guided.image, full), image_errors(regular, full)
    # Measured (96 x 96, llvmpipe, 56 % of the pixels on the objects): guided AAPD 0.0011, SSIM 0.997;
    # regular AAPD 0.0147, SSIM 0.919.
    assert g["aapd"] < 0.25 * r["aapd"] and g["ssim"] > r["ssim"] + 0.05, (g, r)
    # Rays follow the features: the share of traced pixels is higher on contours than elsewhere.
    on_primary = guided.p_feat >= 1.0
    assert guided.mask[on_primary].mean() > 0.9 > guided.mask[(guided.p_feat == 0)].mean()


def test_threshold_mode_traces_primary_features_and_fewer_rays_for_higher_thresholds(mesh_setup):
    renderer, camera, full = mesh_setup
    low = render_adaptive(renderer, camera, threshold=0.8)
    high = render_adaptive(renderer, camera, threshold=1.6)
    assert high.stats["rays"] < low.stats["rays"]
    assert np.all(high.mask[high.p_feat >= 1.0])
    assert high.stats["mode"] == "threshold 1.6"
    with pytest.raises(GlvolError, match="exactly one"):
        render_adaptive(renderer, camera, budget_rays=10, threshold=0.5)


def test_budget_below_the_coarsest_level_and_an_odd_viewport(mesh_setup):
    renderer, camera, full = mesh_setup
    odd = camera.with_viewport(37, 29)
    reference = renderer.render(odd).image
    tiny = render_adaptive(renderer, odd, budget_rays=5)
    assert tiny.stats["rays"] == 5 and np.all(np.isfinite(tiny.image))
    assert np.allclose(tiny.image[tiny.mask], reference[tiny.mask])
    assert image_errors(render_adaptive(renderer, odd, budget_rays=37 * 29 // 2).image, reference)["aapd"] < \
        image_errors(tiny.image, reference)["aapd"]


def test_empty_feature_buffer_renders_nothing(glctx):
    scene = Scene([Leaf(material=Material((1, 1, 1), 0.0, Surface((1, 1, 1), 1.0)), boundary=Mesh.sphere(3.0),
                        name="ball")], lights=[Light("headlight")])
    renderer = FragmentListRenderer(scene, glctx=glctx)
    away = Camera(eye=(0, -30, 0), target=(0, -60, 0), up=(0, 0, 1), width=24, height=16)
    result = AdaptiveSampler(renderer).render(away, budget_rays=100)
    assert result.stats["rays"] == 0 and result.stats["object_pixels"] == 0 and not result.image.any()
    renderer.release()


def test_volume_scene_uses_an_iso_surface_and_matches_the_full_render_with_all_rays(glctx):
    scene = volume_scene(32)
    leaf = scene.leaves()[0]
    level = default_iso_level(leaf.volume, leaf.transfer_function)
    assert 60 <= level <= 200                                # between where the TF starts and the tissue peak
    renderer = FragmentListRenderer(scene, glctx=glctx)
    camera = zoomed_orbit(scene, 48, 2, 1.5)[0]
    full = renderer.render(camera).image
    sampler = AdaptiveSampler(renderer, simplify_faces=3000)
    assert sampler.feature_buffer.feature_meshes[0].faces.shape[0] <= 3100
    np.testing.assert_array_equal(sampler.render(camera, budget_rays=48 * 48).image, full)
    half = sampler.render(camera, budget_rays=48 * 48 // 4)
    assert image_errors(half.image, full)["aapd"] < image_errors(render_regular(renderer, camera, 48 * 48 // 4)[0],
                                                                  full)["aapd"]
    sampler.release()
    renderer.release()


def test_exterior_silhouette_under_stronger_contours_is_skipped_without_changing_the_buffer(glctx, monkeypatch):
    """The exterior silhouette is a subset of the contours: when contours are drawn at a
    priority at least as high, drawing it changes no pixel, so its costly extraction is skipped."""
    from glvol.adaptive.features import FeatureBuffer as Buffer

    torus = Mesh.torus(6.0, 2.0, 48)
    camera = Camera(eye=(0, -40, 18), target=(0, 0, 0), up=(0, 0, 1), fov_y=35.0, width=64, height=64)
    mesh = FeatureMesh(torus.vertices, torus.faces.astype(np.int64))
    buffer = Buffer(glctx, [mesh], priorities={"contours": 1.0, "exterior_silhouette": 0.7})
    skipped = buffer.render(camera)
    assert "exterior_silhouette" not in skipped.segments
    monkeypatch.setattr(Buffer, "_hidden", lambda self, kind: False)
    drawn = buffer.render(camera)
    assert drawn.segments["exterior_silhouette"] > 0  # segments drawn
    np.testing.assert_array_equal(skipped.color, drawn.color)
    np.testing.assert_array_equal(skipped.p_feat, drawn.p_feat)
    buffer.release()


def test_surface_opacity_weights_the_lines_of_translucent_iso_surfaces(glctx):
    from glvol.adaptive.features import EDGE_DEPTH_VOXELS, surface_opacity
    from glvol.scene import TransferFunction, Volume

    data = np.zeros((16, 16, 16), np.float32)
    data[4:12, 4:12, 4:12] = 100.0                       # a cube of value 100 in air
    volume = Volume(data, spacing=(2.0, 2.0, 2.0))
    tf = lambda alpha, unit=None: TransferFunction([[0, 1, 1, 1, 0.0], [50, 1, 1, 1, alpha]], unit_distance=unit)
    # 1 - (1 - a)^(depth voxels x voxel / unit): the opacity of 4 voxels of the enclosed material.
    assert np.isclose(surface_opacity(volume, tf(0.01), 50.0), 1 - 0.99 ** EDGE_DEPTH_VOXELS)
    assert np.isclose(surface_opacity(volume, tf(0.01, unit=1.0), 50.0), 1 - 0.99 ** (2 * EDGE_DEPTH_VOXELS))
    assert surface_opacity(volume, tf(1.0), 50.0) == 1.0
    assert surface_opacity(volume, tf(0.5), 200.0) == 0.0        # nothing above the level
    with pytest.raises(GlvolError, match="depth_voxels"):
        surface_opacity(volume, tf(0.5), 50.0, depth_voxels=0)
    with pytest.raises(GlvolError, match="weight must lie in"):
        FeatureMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), weight=1.5)


def test_a_feature_mesh_weight_scales_its_line_priorities(glctx):
    # The sphere's contour, drawn at priority 1 x weight: grey 1 - 0.4 at weight 0.4, none at 0.
    sphere = Mesh.sphere(5.0, subdivisions=4)
    camera = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30.0, width=64, height=64)
    only_contours = {k: 0.0 for k in ("exterior_silhouette", "ridges", "valleys", "suggestive_contours",
                                       "suggestive_highlights")}
    p_line = {}
    for weight in (1.0, 0.4, 0.0):
        mesh = FeatureMesh(sphere.vertices, sphere.faces.astype(np.int64), weight=weight)
        buffer = FeatureBuffer(glctx, [mesh], priorities=only_contours)
        p_line[weight] = buffer.render(camera).p_line
        buffer.release()
    line = p_line[1.0] == 1.0
    assert line.sum() > 50
    np.testing.assert_allclose(p_line[0.4][line], 0.4, atol=1 / 255)
    np.testing.assert_array_equal(p_line[0.4] > 0, line)
    assert p_line[0.0].max() == 0.0 and (p_line[0.0] == 0.0).sum() > 0.5 * (p_line[1.0] >= 0).sum()
