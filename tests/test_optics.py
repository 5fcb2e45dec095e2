"""Optical paths through mirror and glass leaves (glsl/optics/paths.comp, glsl/lib/optics.glsl,
glvol/render/optics.py) against closed forms and the float64 interface functions
(glvol/reference/optics.py). Float32 on the GPU: positions to ~1e-5 mm, weights to ~1e-6.
"""
import numpy as np
import pytest

from glvol.errors import ValidationError
from glvol.gl import layout
from glvol.gl.context import shared_context
from glvol.reference.optics import (critical_cosine, fresnel_dielectric, fresnel_schlick, reflect, refract,
                                    slab_offset)
from glvol.render.optics import Dielectric, Mirror, trace_optical_paths
from glvol.scene import Leaf, Material, Mesh, Scene

ESCAPED, DEPTH_LIMIT = layout.CONSTANTS["PATH_ESCAPED"], layout.CONSTANTS["PATH_DEPTH_LIMIT"]
THICKNESS = 10.0


@pytest.fixture(scope="module")
def glctx():
    return shared_context()


def slab_scene():
    return Scene([Leaf(material=Material(), boundary=Mesh.box((-200, -200, 0), (200, 200, THICKNESS)), name="slab")])


def incoming(angles_deg, height=30.0):
    """Rays in the x-z plane coming down onto the slab's top face (z = THICKNESS) at the given angles."""
    theta = np.radians(np.asarray(angles_deg, float))
    d = np.stack([np.sin(theta), np.zeros_like(theta), -np.cos(theta)], axis=1)
    o = np.stack([-height * np.sin(theta), np.zeros_like(theta), THICKNESS + height * np.cos(theta)], axis=1)
    return o, d, np.cos(theta)


def straight_through(paths, i, d):
    """The escaped branch of ray i that went straight through (downwards, largest weight)."""
    down = [t for t in paths.terminals(i, ESCAPED) if t[1][2] < 0]
    return max(down, key=lambda t: t[2][0])


def distance_to_line(p, o, d):
    w = p - o
    return np.linalg.norm(w - np.dot(w, d) * d)


ANGLES = [0.0, 15.0, 40.0, 65.0, 80.0]


def test_a_ray_through_a_glass_slab_is_displaced_by_the_closed_form_offset(glctx):
    o, d, cos_i = incoming(ANGLES)
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, max_depth=12, min_weight=1e-7)
    for i in range(len(ANGLES)):
        origin, direction, _, _, _ = straight_through(paths, i, d[i])
        assert np.abs(direction - d[i]).max() < 1e-6  # leaves parallel to the incident ray
        assert distance_to_line(origin, o[i], d[i]) == pytest.approx(slab_offset(THICKNESS, cos_i[i], 1.5), abs=2e-5)


def test_the_straight_through_weight_is_the_product_of_the_exact_fresnel_transmittances(glctx):
    o, d, cos_i = incoming(ANGLES)
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, max_depth=12, min_weight=1e-7)
    expected = (1.0 - fresnel_dielectric(cos_i, 1.0 / 1.5)) ** 2  # the exit's R equals the entry's (reciprocity)
    got = [straight_through(paths, i, d[i])[2][0] for i in range(len(ANGLES))]
    assert np.allclose(got, expected, atol=2e-6)


def test_schlick_fresnel_is_an_option_and_differs_from_the_exact_one(glctx):
    o, d, cos_i = incoming([65.0])
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, fresnel="schlick", min_weight=1e-7)
    weight = straight_through(paths, 0, d[0])[2][0]
    assert weight == pytest.approx((1.0 - fresnel_schlick(cos_i[0], 1.0 / 1.5)) ** 2, abs=2e-6)
    assert abs(weight - (1.0 - fresnel_dielectric(cos_i[0], 1.0 / 1.5)) ** 2) > 1e-3


@pytest.mark.parametrize("fresnel", ["exact", "schlick"])
def test_energy_is_conserved_without_absorption(glctx, fresnel):
    rng = np.random.default_rng(0)
    scene = Scene([Leaf(material=Material(), boundary=Mesh.sphere(10.0, subdivisions=3), name="ball"),
                   Leaf(material=Material(), boundary=Mesh.box((-30, -30, -30), (30, 30, -15)), name="slab")])
    o = rng.uniform(-40, 40, (256, 3)) + np.array([0, 0, 60.0])
    d = rng.uniform(-10, 10, (256, 3)) - o
    paths = trace_optical_paths(glctx, scene, {"ball": Dielectric(1.5, smooth=True), "slab": Dielectric(1.33)}, o, d,
                                max_depth=6, min_weight=1e-3, fresnel=fresnel)
    total = paths.escaped + paths.depth_limited + paths.dropped + paths.absorbed
    assert np.abs(total - 1.0).max() < 1e-5
    assert np.all(paths.absorbed < 1e-6) and paths.branches.max() > 3


def test_beer_lambert_absorption_inside_the_glass(glctx):
    o, d, cos_i = incoming([0.0])
    sigma = np.array([0.1, 0.02, 0.0])
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5, absorption=sigma)}, o, d, min_weight=1e-7)
    weight = straight_through(paths, 0, d[0])[2]
    R = fresnel_dielectric(1.0, 1.0 / 1.5)
    assert np.allclose(weight, (1 - R) ** 2 * np.exp(-sigma * THICKNESS), rtol=1e-5)
    total = paths.escaped + paths.depth_limited + paths.dropped + paths.absorbed
    assert np.abs(total - 1.0).max() < 1e-5


def test_total_internal_reflection_past_the_critical_angle(glctx):
    """Rays starting inside the glass (a camera inside) meet its top face; past the critical angle all
    weight is reflected (max_depth 0 ends the first child at the depth limit, where it is read)."""
    critical = np.degrees(np.arccos(critical_cosine(1.5)))  # 41.8 degrees
    angles = np.array([critical - 1.0, critical + 1.0])
    theta = np.radians(angles)
    d = np.stack([np.sin(theta), np.zeros(2), np.cos(theta)], axis=1)  # upwards, inside the slab
    o = np.tile([0.0, 0.0, 5.0], (2, 1))
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, max_depth=0, min_weight=0.0)
    below, beyond = paths.terminals(0), paths.terminals(1)
    assert len(below) == 2 and len(beyond) == 1  # reflected + refracted; reflected only
    assert beyond[0][4] == DEPTH_LIMIT and beyond[0][2][0] == pytest.approx(1.0, abs=1e-7)
    assert np.allclose(beyond[0][1], reflect(d[1], [0.0, 0.0, -1.0]), atol=1e-6)
    refracted = [t for t in below if t[1][2] > 0][0]
    expected, ok = refract(d[0], [0.0, 0.0, -1.0], 1.5)
    assert ok and np.allclose(refracted[1], expected, atol=1e-5)


def test_a_mirror_reflects_with_its_reflectance(glctx):
    scene = Scene([Leaf(material=Material(), boundary=Mesh.box((-50, -50, -5), (50, 50, 0)), name="mirror")])
    d = np.array([[0.6, 0.0, -0.8]])
    o = np.array([[-6.0, 0.0, 8.0]])  # meets the mirror at (0, 0, 0)
    paths = trace_optical_paths(glctx, scene, {"mirror": Mirror(0.8)}, o, d)
    (origin, direction, weight, depth, kind), = paths.terminals(0)
    assert kind == ESCAPED and depth == 1 and weight[0] == pytest.approx(0.8)
    assert np.allclose(origin, [0, 0, 0], atol=1e-5) and np.allclose(direction, [0.6, 0.0, 0.8], atol=1e-6)
    assert paths.absorbed[0, 0] == pytest.approx(0.2)


def test_a_closed_mirror_box_is_ended_by_the_depth_limit(glctx):
    scene = Scene([Leaf(material=Material(), boundary=Mesh.box((-10, -10, -10), (10, 10, 10)), name="box")])
    d = np.array([[0.3, 0.5, 0.81]])
    paths = trace_optical_paths(glctx, scene, {"box": Mirror(1.0)}, np.zeros((1, 3)), d, max_depth=7)
    assert paths.branches[0] == 8 and paths.depth_limited[0, 0] == pytest.approx(1.0)
    assert paths.escaped[0, 0] == 0.0
    (_, _, weight, depth, kind), = paths.terminals(0)
    assert kind == DEPTH_LIMIT and depth == 8


def test_nested_glass_of_equal_index_does_not_bend_rays(glctx):
    """A glass sphere inside a glass slab of the same index (listed after it: the inner medium) is
    invisible to the rays: eta = 1 at its boundary."""
    outer = Leaf(material=Material(), boundary=Mesh.box((-200, -200, 0), (200, 200, THICKNESS)), name="slab")
    inner = Leaf(material=Material(), boundary=Mesh.sphere(3.0, center=(0, 0, 5), subdivisions=2), name="ball")
    o, d, cos_i = incoming([30.0], height=30.0)
    paths = trace_optical_paths(glctx, Scene([outer, inner]), {"slab": Dielectric(1.5), "ball": Dielectric(1.5)}, o, d,
                                max_depth=12, min_weight=1e-7)
    alone = trace_optical_paths(glctx, Scene([outer]), {"slab": Dielectric(1.5)}, o, d, max_depth=12, min_weight=1e-7)
    a, b = straight_through(paths, 0, d[0]), straight_through(alone, 0, d[0])
    assert paths.branches[0] > alone.branches[0]  # the ray did cross the inner sphere (each crossing: a branch)
    assert np.allclose(a[0], b[0], atol=1e-4) and np.allclose(a[2], b[2], atol=1e-6)


def test_grazing_incidence_reflects_almost_everything_and_stays_finite(glctx):
    o, d, cos_i = incoming([89.9])
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, min_weight=0.0)
    reflected = [t for t in paths.terminals(0) if t[1][2] > 0 and t[3] == 1]
    assert reflected and reflected[0][2][0] == pytest.approx(fresnel_dielectric(cos_i[0], 1 / 1.5), abs=1e-5)
    assert reflected[0][2][0] > 0.98
    assert all(np.all(np.isfinite(t[0])) and np.all(np.isfinite(t[2])) for t in paths.terminals(0))


def test_branches_below_the_weight_threshold_are_dropped_and_summed(glctx):
    o, d, cos_i = incoming([40.0])
    paths = trace_optical_paths(glctx, slab_scene(), {"slab": Dielectric(1.5)}, o, d, min_weight=0.5)
    R = fresnel_dielectric(cos_i[0], 1.0 / 1.5)
    assert paths.branches[0] == 3  # the ray, inside the slab, below it; every reflection is below 0.5
    assert paths.escaped[0, 0] == pytest.approx((1 - R) ** 2, abs=1e-6)
    assert paths.dropped[0, 0] == pytest.approx(1 - (1 - R) ** 2, abs=1e-6)


def test_a_ball_lens_focuses_paraxial_rays_at_the_lens_formula_focus(glctx):
    """Ball lens of radius r, index n: back focal distance from the centre f = n r / (2 (n - 1))."""
    r, n = 10.0, 1.5
    scene = Scene([Leaf(material=Material(), boundary=Mesh.sphere(r, subdivisions=6), name="ball")])
    h = np.array([0.5, 0.8, -0.6])
    o = np.stack([h, np.zeros(3), np.full(3, 40.0)], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    paths = trace_optical_paths(glctx, scene, {"ball": Dielectric(n, smooth=True)}, o, d, max_depth=2, min_weight=0.5)
    focus = []
    for i in range(3):
        origin, direction, _, _, _ = straight_through(paths, i, d[i])
        focus.append(origin[2] + direction[2] * (-origin[0] / direction[0]))  # where x = 0 along the exit ray
    assert np.allclose(focus, -n * r / (2 * (n - 1)), rtol=0.01)


def test_optics_values_are_checked():
    with pytest.raises(ValidationError):
        Dielectric(ior=0.0)
    with pytest.raises(ValidationError):
        Mirror(reflectance=1.5)
    with pytest.raises(ValidationError):
        trace_optical_paths(None, slab_scene(), {}, np.zeros((1, 3)), np.ones((1, 3)), max_depth=99)


def test_the_float64_fresnel_equations_conserve_energy_and_agree_at_normal_incidence():
    cos_i = np.linspace(0.0, 1.0, 101)
    for eta in (1 / 1.5, 1.5):
        R = fresnel_dielectric(cos_i, eta)
        assert np.all((R >= 0) & (R <= 1))
        assert fresnel_schlick(1.0, eta) == pytest.approx(fresnel_dielectric(1.0, eta), abs=1e-12)
    assert np.all(fresnel_dielectric(cos_i[cos_i < critical_cosine(1.5)], 1.5) == 1.0)


def mixed_scene():
    return Scene([Leaf(material=Material(), boundary=Mesh.sphere(10.0, subdivisions=3), name="ball"),
                  Leaf(material=Material(), boundary=Mesh.box((-30, -30, -30), (30, 30, -15)), name="slab"),
                  Leaf(material=Material(), boundary=Mesh.box((-60, -60, -45), (60, 60, -40)), name="mirror")])


def random_incoming(n, seed):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-40, 40, (n, 3)) + np.array([0, 0, 60.0])
    return o, rng.uniform(-10, 10, (n, 3)) - o


@pytest.mark.parametrize("smooth, weight_tol, position_tol", [(False, 1e-5, 2e-3), (True, 3e-3, 0.2)],
                         ids=["flat-faces", "smooth-normals"])
def test_optical_paths_match_the_float64_reference(glctx, smooth, weight_tol, position_tol):
    """Glass ball (absorbing), water slab and a mirror floor: every ray's weight sums, branch count and
    terminal branches. Flat faces bend about the exact float32 face normal; smooth normals about the
    interpolated 16-bit octahedral vertex normals (~3e-5 rad), amplified along long paths."""
    from glvol.reference.optics import optical_paths_reference

    optics = {"ball": Dielectric(1.5, absorption=(0.02, 0.0, 0.05), smooth=smooth), "slab": Dielectric(1.33),
              "mirror": Mirror(0.9)}
    o, d = random_incoming(32, 1)
    gpu = trace_optical_paths(glctx, mixed_scene(), optics, o, d, max_depth=6, min_weight=1e-3)
    reference = optical_paths_reference(mixed_scene(), optics, o, d, max_depth=6, min_weight=1e-3)
    kinds = {"escaped": ESCAPED, "depth_limit": DEPTH_LIMIT}
    for i, r in enumerate(reference):
        assert gpu.branches[i] == r["branches"]
        for name in ("escaped", "depth_limited", "dropped", "absorbed"):
            assert np.abs(getattr(gpu, name)[i] - r[name]).max() <= weight_tol, (i, name)
        terminals = gpu.terminals(i)
        assert len(terminals) == len(r["terminals"])
        for (p, u, w, depth, kind), (pr, ur, wr, depth_r, kind_r) in zip(terminals, r["terminals"]):
            assert depth == depth_r and kind == kinds[kind_r]
            assert np.abs(p - pr).max() <= position_tol and np.abs(w - wr).max() <= weight_tol
