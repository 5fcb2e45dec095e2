"""The fragment-list renderer against the float64 numpy reference, and the hard cases.

Tolerance against the reference (REFERENCE_TOLERANCE): per-channel max 0.01 on all but
0.5 % of the pixels (silhouette pixels whose centre lies on an edge may be assigned to
different triangles by the GPU's fill rule and the reference's closed test), RMS 0.003.
What remains is 16-bit voxel quantization, the 4096-entry TF table (nearest entry), float32 arithmetic
and the texture unit's interpolation weights.
"""
import re
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol.errors import TruncatedImageWarning
from glvol.reference import render_reference
from glvol.scene import (Camera, Difference, Intersection, Leaf, Light, Material, Mesh, Phong, Scene, Surface,
                         TransferFunction, Union, Volume, transform)

from imagecompare import REFERENCE_TOLERANCE, Tolerance, compare
from scenes import (blob_volume, box_copies, cool_tf, look_at, material_box_scene, multi_volume_csg_scene, ramp_volume,
                    shaded_scene, staggered_faces_scene, warm_tf)


def gpu(scene, camera, **options):
    return glvol.render(scene, camera, **options)


def against_reference(scene, camera, name, tol=REFERENCE_TOLERANCE, **options):
    ref_opts = {k: v for k, v in options.items() if k in ("step_factor", "early_termination", "mode")}
    image = gpu(scene, camera, **options)
    ref = render_reference(scene, camera, **ref_opts)
    compare(image, ref, tol, name)
    return image, ref


def test_multi_volume_csg_scene_matches_reference(glctx):
    scene = multi_volume_csg_scene()
    image, _ = against_reference(scene, look_at((12, 12, 10), size=48), "multi-volume-csg")
    assert image[..., 3].max() > 0.5  # the scene is not empty


def test_orthographic_camera_matches_reference(glctx):
    scene = multi_volume_csg_scene()
    cam = look_at((12, 12, 10), size=40, projection="orthographic", ortho_height=60.0)
    against_reference(scene, cam, "orthographic")


def test_gradient_shading_matches_reference(glctx):
    against_reference(shaded_scene(), look_at((23, 23, 23), distance=110, size=48), "shaded")


def test_mip_matches_reference(glctx):
    scene = Scene([Leaf(volume=blob_volume(), transfer_function=TransferFunction.preset("mip_ramp")),
                   Leaf(volume=ramp_volume(), transfer_function=TransferFunction.preset("mip_ramp"),
                        world_from_object=transform.translation((-10, -10, -10)))])
    against_reference(scene, look_at((0, 0, 0), distance=120, size=40), "mip", mode="mip")


def test_eight_volumes_three_meshes_match_reference(glctx):
    """The issue's acceptance scene: 8 overlapping volumes, 3 meshes (one concave, translucent, intersecting)."""
    vols = [ramp_volume(12 + 2 * i, spacing=0.8 + 0.1 * i) for i in range(4)] + [blob_volume(16 + 4 * i) for i in range(4)]
    leaves = []
    for i, v in enumerate(vols):
        tf = (warm_tf if i % 2 else cool_tf)(100 + 20 * i, 0.05 + 0.02 * i)
        m = transform.translation((3 * i - 10, 2 * i - 8, -i)) @ transform.euler_xyz((7 * i, -5 * i, 11 * i))
        leaves.append(Leaf(volume=v, transfer_function=tf, world_from_object=m, name=f"v{i}"))
    torus = Leaf(material=Material((0.3, 1, 0.3), 0.04, Surface((1, 1, 1), 0.25)), boundary=Mesh.torus(12, 4, 32),
                 world_from_object=transform.translation((2, 0, 4)) @ transform.rotation((1, 1, 0), 50), name="torus")
    ball = Leaf(material=Material((1, 0.2, 0.2), 0.08), boundary=Mesh.sphere(5, (10, -5, 0)), name="ball")
    box = Leaf(material=Material((0.9, 0.9, 0.2), 0.0, Surface((1, 1, 0.3), 0.5)), boundary=Mesh.box((-20, 5, -10), (-12, 13, 0)), name="box")
    scene = Scene(leaves + [torus, ball, box], lights=[Light("headlight")])
    image, _ = against_reference(scene, look_at((0, 0, 0), distance=110, size=48), "eight-volumes")
    stats = glvol.FragmentListRenderer(scene).render(look_at((0, 0, 0), distance=110, size=48)).stats
    assert stats["max_depth"] >= 12


# --- coincident faces ------------------------------------------------------------------


def _two_copies(op):
    box = Mesh.box((0, 0, 0), (10, 10, 10))
    a = Leaf(material=Material((1, 0.5, 0), 0.1, Surface((1, 1, 1), 0.5)), boundary=box, name="A")
    b = Leaf(material=Material((1, 0.5, 0), 0.0, Surface((1, 1, 1), 0.5)), boundary=box, name="A'")
    return Scene([op(a, b)]), Scene([Leaf(material=Material((1, 0.5, 0), 0.1, Surface((1, 1, 1), 0.5)), boundary=box)])


CAM = look_at((5, 5, 5), distance=50, size=32)


def test_a_minus_a_is_empty(glctx):
    scene, _ = _two_copies(Difference)
    assert np.abs(gpu(scene, CAM)).max() == 0.0


@pytest.mark.parametrize("op", [Union, Intersection], ids=["union", "intersection"])
def test_a_op_a_equals_a(glctx, op):
    scene, single = _two_copies(op)
    compare(gpu(scene, CAM), gpu(single, CAM), Tolerance(1e-6, 1e-7), f"a-{op.__name__}-a")


@pytest.mark.parametrize("exact", [False, True], ids=["k-sorted", "exact"])
def test_a_minus_eight_copies_of_a_is_empty(glctx, exact):
    """Nine coincident fragments per face: more than the eight a group once held (then split in
    two, and the second half drew surfaces of a region that does not exist)."""
    for count in (8, 9, 15):
        a, *copies = box_copies(count + 1, 0.1)
        image = gpu(Scene([Difference(a, *copies)]), CAM, exact_fragments=exact)
        assert np.abs(image).max() == 0.0, f"A - ({count} copies of A)"


def test_a_union_many_copies_of_a_equals_a(glctx):
    # One copy with the interior, the others pure regions (contents of overlapping leaves add).
    copies = box_copies(1, 0.1) + box_copies(15)
    compare(gpu(Scene([Union(*copies)]), CAM), gpu(Scene(box_copies(1, 0.1)), CAM), Tolerance(1e-6, 1e-7), "a-union-16-copies")


def _disjoint_pair():
    a = Leaf(material=Material((1, 0.5, 0), 0.08, Surface((1, 1, 1), 0.4)), boundary=Mesh.box((0, 0, 0), (10, 10, 10)), name="A")
    b = Leaf(material=Material((0.2, 0.6, 1), 0.05, Surface((0.8, 1, 0.8), 0.3)), boundary=Mesh.sphere(5, (18, 5, 5)), name="B")
    return a, b


def test_a_union_b_equals_b_union_a(glctx):
    a, b = _disjoint_pair()
    overlapping = Leaf(material=Material((0.2, 0.6, 1), 0.05, Surface((0.8, 1, 0.8), 0.3)), boundary=Mesh.sphere(6, (8, 5, 5)))
    for other in (b, overlapping):
        ab, ba = gpu(Scene([Union(a, other)]), CAM), gpu(Scene([Union(other, a)]), CAM)
        assert ab[..., 3].max() > 0.3
        compare(ab, ba, Tolerance(1e-6, 1e-7), f"a-union-b-{other.name}")


def test_a_minus_disjoint_b_equals_a(glctx):
    a, b = _disjoint_pair()
    compare(gpu(Scene([Difference(a, b)]), CAM), gpu(Scene([a]), CAM), Tolerance(1e-6, 1e-7), "a-minus-disjoint-b")


def test_coincident_faces_group_from_the_first_fragment_in_both_renderers(glctx):
    scene, cam = staggered_faces_scene()  # front faces 0, 1e-4 and 2e-4 mm apart, tolerance 1.5e-4 mm
    image = gpu(scene, cam)
    np.testing.assert_allclose(image[..., 3], 1 - 0.5 * 0.5, atol=1e-6)  # A's surface, then the cut surface of B
    compare(image, render_reference(scene, cam), REFERENCE_TOLERANCE, "grouped-from-the-first-fragment")


# --- the eye on a surface -------------------------------------------------------------------


@pytest.mark.parametrize("offset", [0.0, 1e-6, 1e-5, 5e-5], ids=["on", "1e-6", "1e-5", "5e-5"])
def test_eye_within_the_group_tolerance_of_a_face_starts_behind_it(glctx, offset):
    """The eye on (or within 1e-4 mm of) the box's y = 0 face: that face is no fragment in
    either renderer (docs/rendering-model.md), so looking in, the ray starts inside and only the
    back face is drawn; looking along or away from the face, nothing of it is drawn either."""
    scene = material_box_scene(0.05, surface=Surface((1, 1, 1), 0.5))
    eye = (10, -offset, 10)
    looks = {"in": ((10, 20, 10), (0, 0, 1)), "along": ((10, -offset, 30), (0, 1, 0)), "oblique": ((13, 20, 17), (0, 0, 1))}
    for name, (target, up) in looks.items():
        cam = Camera(eye=eye, target=target, up=up, fov_y=50, width=16, height=16)
        image, _ = against_reference(scene, cam, f"eye-on-face-{name}-{offset:g}")
        if name == "in":  # 20 mm of sigma 0.05, then the back face's 0.5
            assert image[8, 8, 3] == pytest.approx(1 - np.exp(-1.0) * 0.5, abs=1e-3)


def test_eye_beyond_the_group_tolerance_of_a_face_draws_it(glctx):
    scene = material_box_scene(0.05, surface=Surface((1, 1, 1), 0.5))
    cam = Camera(eye=(10, -1e-3, 10), target=(10, 20, 10), up=(0, 0, 1), fov_y=50, width=16, height=16)
    image, _ = against_reference(scene, cam, "eye-near-face")
    assert image[8, 8, 3] == pytest.approx(1 - 0.5 * np.exp(-1.0) * 0.5, abs=1e-3)


def test_orthographic_eye_plane_on_a_face_starts_behind_it(glctx):
    scene = material_box_scene(0.05, surface=Surface((1, 1, 1), 0.5))
    cam = Camera(eye=(10, 0, 10), target=(10, 20, 10), up=(0, 0, 1), projection="orthographic", ortho_height=10.0,
                 width=16, height=16)
    image, _ = against_reference(scene, cam, "ortho-eye-plane-on-face")
    assert image[8, 8, 3] == pytest.approx(1 - np.exp(-1.0) * 0.5, abs=1e-3)


# --- the camera inside or on objects ----------------------------------------------------


def test_camera_inside_material_box(glctx):
    scene = material_box_scene(0.05)
    cam = Camera(eye=(10, 10, 10), target=(10, 30, 10), up=(0, 0, 1), fov_y=60, width=16, height=16)
    image, _ = against_reference(scene, cam, "inside-box")
    # The centre ray travels 10 mm to the wall: alpha = 1 - exp(-0.05 * 10).
    assert image[8, 8, 3] == pytest.approx(1 - np.exp(-0.5), abs=0.02)


def test_camera_inside_volume(glctx):
    v = ramp_volume(24)
    scene = Scene([Leaf(volume=v, transfer_function=warm_tf(150, 0.05))])
    cam = Camera(eye=(11.5, 12, 10), target=(11.5, 30, 12), up=(0, 0, 1), fov_y=70, width=24, height=24)
    image, _ = against_reference(scene, cam, "inside-volume")
    assert image[..., 3].min() > 0.05


def test_camera_on_boundary_face(glctx):
    """The eye lies exactly on the box's y = 0 face, looking into the box."""
    scene = material_box_scene(0.05)
    cam = Camera(eye=(10, 0, 10), target=(10, 20, 10), up=(0, 0, 1), fov_y=50, width=16, height=16)
    image, _ = against_reference(scene, cam, "on-boundary")
    assert image[8, 8, 3] == pytest.approx(1 - np.exp(-1.0), abs=0.02)


def test_camera_inside_concave_mesh_with_csg(glctx):
    torus = Mesh.torus(20, 6, 48)
    inner = Leaf(material=Material((0.2, 0.6, 1), 0.03, Surface((1, 1, 1), 0.3)), boundary=torus, name="torus")
    cut = Leaf(material=Material(), boundary=Mesh.box((-30, -30, -2), (30, 30, 30)), name="cut")
    scene = Scene([Difference(inner, cut)])
    cam = Camera(eye=(20, 0, -1), target=(0, 20, -1), up=(0, 0, 1), fov_y=80, width=24, height=24)
    against_reference(scene, cam, "inside-torus")


# --- grazing rays -------------------------------------------------------------------------


def test_rays_grazing_faces_and_edges(glctx):
    """Orthographic rays that run exactly in the box's side-face planes and through its edges.

    A grazing ray may legitimately be counted inside or outside; what must hold is that the
    result is finite, parity is kept, and each pixel equals one of its two limits: the
    reference rendered with the rays moved 1e-3 mm to either side.
    """
    scene = material_box_scene(0.1, lo=(-4, -4, -4), hi=(4, 4, 4), surface=Surface((1, 1, 1), 0.3))
    # Pixel centres at 0.5 + (-7.5 .. 7.5): the planes x, y = +-4 run through pixel centres.
    def cam(dx, dy):
        return Camera(eye=(0.5 + dx, 0.5 + dy, 50), target=(0.5 + dx, 0.5 + dy, 0), up=(0, 1, 0),
                      projection="orthographic", ortho_height=16.0, width=16, height=16)

    image = gpu(scene, cam(0, 0))
    assert np.all(np.isfinite(image))
    _assert_even(_counts(scene, cam(0, 0)), "grazing")
    limits = [render_reference(scene, cam(dx, dy)) for dx in (-1e-3, 1e-3) for dy in (-1e-3, 1e-3)]
    closest = np.min([np.abs(image - lim).max(axis=-1) for lim in limits], axis=0)
    assert closest.max() < 0.01, f"{np.count_nonzero(closest >= 0.01)} pixels match neither limit"
    # The centre ray crosses two surfaces (opacity 0.3) and 8 mm of sigma 0.1.
    assert image[8, 8, 3] == pytest.approx(1 - (1 - 0.3) ** 2 * np.exp(-0.8), abs=1e-3)


# --- volumes: thin, anisotropic, different scales -----------------------------------------


def test_one_voxel_thick_volume(glctx):
    data = np.full((20, 20, 1), 100.0, np.float32)
    scene = Scene([Leaf(volume=Volume(data, spacing=(1, 1, 2)), transfer_function=warm_tf(150, 0.3))])
    image, _ = against_reference(scene, look_at((9.5, 9.5, 0), distance=60, direction=(0.2, 0.3, -1), size=24), "thin")
    assert image[12, 12, 3] > 0.05


def test_non_uniform_spacing(glctx):
    scene = Scene([Leaf(volume=ramp_volume(20, spacing=(0.5, 1.0, 3.0)), transfer_function=warm_tf(120, 0.1))])
    against_reference(scene, look_at((5, 12, 24), distance=110, size=32), "anisotropic")


def test_volumes_differing_by_1e3_in_scale(glctx):
    big = Leaf(volume=blob_volume(16), transfer_function=cool_tf(200, 0.002),
               world_from_object=transform.scaling(100.0) @ transform.translation((-12, -12, -12)), name="big")
    tiny = Leaf(volume=ramp_volume(16, spacing=0.1), transfer_function=warm_tf(100, 0.5),
                world_from_object=transform.translation((-0.8, -1.0, -0.6)), name="tiny")
    scene = Scene([big, tiny])
    cam = Camera(eye=(0, -30, 3), target=(0, 0, 0), up=(0, 0, 1), fov_y=6, width=24, height=24)
    image, _ = against_reference(scene, cam, "scale-1e3")
    assert image[..., 3].max() > 0.3


# --- steps and transfer functions ---------------------------------------------------------


def test_error_falls_as_the_step_shrinks(glctx):
    scene = Scene([Leaf(volume=ramp_volume(20), transfer_function=warm_tf(110, 0.3))])
    cam = look_at((10, 12, 8), size=24)
    exact = render_reference(scene, cam, step_factor=0.05, early_termination=1.0)
    errors = [np.abs(gpu(scene, cam, step_factor=f, early_termination=1.0) - exact).mean() for f in (4.0, 2.0, 1.0)]
    assert errors[0] > errors[1] > errors[2], errors


def test_opaque_tf_at_tiny_step_stays_finite(glctx):
    tf = TransferFunction([[0, 1, 1, 1, 1.0], [1000, 1, 1, 1, 1.0]])
    scene = Scene([Leaf(volume=ramp_volume(12), transfer_function=tf)])
    cam = look_at((6, 8, 4), distance=60, size=16)
    image, _ = against_reference(scene, cam, "opaque-tiny-step", step_factor=0.01, early_termination=1.0)
    assert np.all(np.isfinite(image))
    assert image[8, 8, 3] > 0.999


def test_transparent_tf_renders_nothing(glctx):
    tf = TransferFunction([[0, 1, 1, 1, 0.0], [1000, 1, 1, 1, 0.0]])
    scene = Scene([Leaf(volume=ramp_volume(12), transfer_function=tf)])
    assert np.abs(gpu(scene, look_at((6, 8, 4), size=16))).max() == 0.0


# --- depth complexity, K and the fragment pool ---------------------------------------------


def slabs_scene(count=20, sigma=0.02):
    """Translucent slabs in a row: every central ray crosses 2 * count fragments."""
    mats = [Leaf(material=Material((0.2 + 0.8 * (i % 3 == 0), 0.5, 1.0 - 0.8 * (i % 2)), sigma, Surface((1, 1, 1), 0.05)),
                 boundary=Mesh.box((-10, 3 * i, -10), (10, 3 * i + 2, 10)), name=f"slab{i}") for i in range(count)]
    return Scene(mats)


SLAB_CAM = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30, width=24, height=24)


def test_depth_complexity_above_k_warns_counts_the_pixels_and_stays_bounded(glctx):
    scene = slabs_scene(20)
    cam = SLAB_CAM
    exact = glvol.FragmentListRenderer(scene, glvol.RenderOptions(exact_fragments=True, early_termination=1.0)).render(cam)
    with pytest.warns(TruncatedImageWarning, match=r"^\d+ of 576 pixels had more than K=16 fragments") as caught:
        capped = glvol.FragmentListRenderer(scene, glvol.RenderOptions(max_fragments=16, early_termination=1.0)).render(cam)
    assert len(caught) == 1 and caught[0].filename == __file__  # points at the caller's render() line
    assert exact.stats["max_depth"] == 40 and exact.stats["overflow_pixels"] == 0
    assert exact.truncated_pixels == 0 and exact.truncation is None
    assert capped.truncated_pixels == capped.stats["overflow_pixels"] > 0
    assert "max_fragments" in capped.truncation and not any("K=16" in line for line in capped.log)  # said once
    # Dropping the farthest fragments changes a pixel by at most the light they could add
    # behind the kept ones: |exact - capped| <= T after the kept layers = 1 - alpha(capped).
    err = np.abs(capped.image - exact.image).max(axis=-1)
    bound = 1.0 - capped.image[..., 3]
    assert err.max() > 0 and np.all(err <= bound + 1e-4), (err.max(), bound.min())
    full = gpu(scene, cam, max_fragments=64, early_termination=1.0)
    compare(full, exact.image, Tolerance(1e-5, 1e-6), "k64-vs-exact")


def test_truncation_error_refuses_a_frame_that_drops_fragments(glctx):
    options = glvol.RenderOptions(max_fragments=16, truncation="error")
    with pytest.raises(glvol.errors.TruncatedImageError, match=r"more than K=16 fragments .*truncation='error'"):
        glvol.FragmentListRenderer(slabs_scene(20), options).render(SLAB_CAM)
    with pytest.raises(glvol.errors.TruncatedImageError, match="more than K=16"):
        glvol.render(slabs_scene(20), SLAB_CAM, max_fragments=16, truncation="error")
    assert glvol.FragmentListRenderer(slabs_scene(20), options.with_(max_fragments=64)).render(SLAB_CAM).truncated_pixels == 0


def test_glvol_render_cli_says_once_that_a_frame_was_truncated_and_can_refuse_it(glctx, tmp_path, capsys):
    from cli.main import main

    scene_file = str(Path(__file__).resolve().parents[1] / "examples" / "csg_cut.toml")
    out = str(tmp_path / "cut.png")
    assert main(["render", scene_file, "-o", out, "--width", "32", "--height", "24", "--max-layers", "2"]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if line.startswith("glvol: warning:")]
    assert len(warned) == 1 and re.match(r"glvol: warning: \d+ of 768 pixels had more than K=2 fragments", warned[0])
    assert main(["render", scene_file, "-o", out, "--width", "32", "--height", "24", "--max-layers", "2",
                 "--truncation", "error"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("glvol: error: ") and "more than K=2" in err[0]


def test_fragment_pool_grows_and_redoes_the_frame(glctx):
    scene = slabs_scene(6)
    cam = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30, width=32, height=32)
    small = glvol.FragmentListRenderer(scene, glvol.RenderOptions(initial_fragment_capacity=64)).render(cam)
    normal = glvol.FragmentListRenderer(scene).render(cam)
    assert any("overflow" in line for line in small.log)
    assert small.stats["fragment_capacity"] >= small.stats["fragments"]
    compare(small.image, normal.image, Tolerance(0.0, 0.0), "pool-growth")


def test_fragment_pool_cap_raises(glctx):
    scene = slabs_scene(6)
    cam = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30, width=32, height=32)
    with pytest.raises(glvol.FragmentOverflowError, match="cap"):
        glvol.FragmentListRenderer(scene, glvol.RenderOptions(initial_fragment_capacity=16, fragment_memory_cap=1024)).render(cam)


# --- fragment parity ----------------------------------------------------------------------


def _counts(scene, cam):
    return glvol.FragmentListRenderer(scene).build_fragments(cam).counts()


def _assert_even(counts, what):
    odd = np.count_nonzero(counts % 2)
    assert odd == 0, f"{what}: {odd} pixels with an odd number of fragments"
    assert counts.max() >= 2, f"{what}: nothing was rasterized"


@pytest.mark.parametrize("mesh", [Mesh.sphere(10, subdivisions=4), Mesh.torus(10, 3, 64), Mesh.cylinder(2, 30, 400)],
                         ids=["sphere", "torus", "slivers"])
def test_fragment_parity_closed_meshes(glctx, mesh):
    scene = Scene([Leaf(material=Material(), boundary=mesh)])
    for direction in [(0.3, -1, 0.5), (0, 0.001, -1), (1, 0.001, 0)]:
        _assert_even(_counts(scene, look_at((0, 0, 0), distance=60, direction=direction, size=64)), f"{mesh.name} {direction}")


def test_fragment_parity_vertices_on_pixel_centres(glctx):
    """A grid-aligned mesh whose vertices sit exactly on pixel centres of an orthographic view."""
    # Pixel centres of a 32 x 32 view of height 32 mm centred at 0 are at -15.5 .. 15.5.
    box = Mesh.box((-8.5, -6.5, -5), (7.5, 9.5, 5))
    import trimesh

    tm = trimesh.Trimesh(box.vertices, box.faces).subdivide().subdivide()
    scene = Scene([Leaf(material=Material(), boundary=Mesh.from_trimesh(tm))])
    cam = Camera(eye=(0, 0, 50), target=(0, 0, 0), up=(0, 1, 0), projection="orthographic", ortho_height=32.0, width=32, height=32)
    counts = _counts(scene, cam)
    _assert_even(counts, "vertices on pixel centres")
    assert counts.max() == 2


def test_fragment_parity_fan_of_tiny_triangles(glctx):
    """A cone whose apex joins 2000 thin triangles, seen apex-on (all within a few pixels)."""
    import trimesh

    cone = trimesh.creation.cone(radius=3.0, height=10.0, sections=2000)
    scene = Scene([Leaf(material=Material(), boundary=Mesh.from_trimesh(cone))])
    cam = Camera(eye=(0, 0, 80), target=(0, 0, 0), up=(0, 1, 0), fov_y=10, width=48, height=48)
    _assert_even(_counts(scene, cam), "fan")


# --- errors --------------------------------------------------------------------------------


def test_mip_without_volumes_is_rejected(glctx):
    with pytest.raises(glvol.ValidationError, match="MIP"):
        glvol.render(material_box_scene(), look_at((10, 10, 10), size=8), mode="mip")


def test_empty_scene_is_rejected(glctx):
    with pytest.raises(glvol.ValidationError):
        glvol.render(Scene([]), look_at((0, 0, 0), size=8))


def test_pixel_list_renders_only_those_pixels(glctx):
    from glvol.render import pixels_from_image_coordinates

    scene = multi_volume_csg_scene()
    cam = look_at((12, 12, 10), size=32)
    r = glvol.FragmentListRenderer(scene)
    full = r.render(cam).image
    rows, cols = np.nonzero(np.indices((32, 32)).sum(axis=0) % 3 == 0)
    part = r.render(cam, pixels=pixels_from_image_coordinates(rows, cols, 32)).image
    mask = np.zeros((32, 32), bool)
    mask[rows, cols] = True
    assert np.array_equal(part[mask], full[mask])
    assert np.abs(part[~mask]).max() == 0.0


def test_pixel_lists_are_packed_tile_by_tile():
    from glvol.render import pixels_from_image_coordinates

    rows, cols = np.nonzero(np.ones((20, 12), bool))                   # row-major, image rows
    packed = pixels_from_image_coordinates(rows[::-1], cols[::-1], 20)  # any input order
    x, y = packed & 0xFFFF, packed >> 16
    assert sorted(zip(y.tolist(), x.tolist())) == sorted(zip((19 - rows).tolist(), cols.tolist()))
    tiles = (19 - y) // 8 * 2 + x // 8                               # image row = 19 - GL row
    assert np.all(np.diff(tiles) >= 0)                               # one tile after another
    assert len(pixels_from_image_coordinates([], [], 4)) == 0


def test_first_frame_equals_later_frames(glctx):
    """Every triangle reaches the lists from the first frame on (a driver's opaque-tile
    optimization once dropped whole 64x64 tiles of the first frame at 512 x 512)."""
    scene = Scene([Leaf(volume=ramp_volume(16), transfer_function=warm_tf())])
    cam = scene.default_camera(512, 512)
    counts = [glvol.FragmentListRenderer(scene).build_fragments(cam).fragments for _ in range(2)]
    r = glvol.FragmentListRenderer(scene)
    counts += [r.build_fragments(cam).fragments, r.build_fragments(cam).fragments]
    assert len(set(counts)) == 1, counts


def test_gradient_taps_at_the_volume_edge_replicate_the_edge_voxel(glctx):
    """Shaded, opaque data touching the box face: gradient taps within the outer half voxel
    must clamp to the edge voxel (docs/rendering-model.md), not read the next atlas slot."""
    ramp = ramp_volume(16)
    tf = TransferFunction([[0, 1, 1, 1, 0.5], [80, 1, 0.6, 0.3, 0.9]], name="dense")
    neighbour = Volume(np.full((8, 8, 8), 255, np.uint8), spacing=1.0, name="bright neighbour slot")
    scene = Scene([Leaf(volume=ramp, transfer_function=tf, shading=Phong(0.2, 0.7, 0.4, 20), name="ramp"),
                   Leaf(volume=neighbour, transfer_function=warm_tf(), world_from_object=transform.translation((200, 0, 0)))],
                  lights=[Light("headlight")])
    against_reference(scene, look_at((8, 10, 6), distance=70, direction=(0.2, 0.4, -1.0), size=40), "gradient-edge")


def test_more_lights_than_the_light_uniform_block_holds_is_a_clear_error(glctx):
    from glvol.render.records import MAX_LIGHTS

    scene = material_box_scene()
    scene.lights = [Light("headlight", intensity=0.001)] * (MAX_LIGHTS + 1)
    with pytest.raises(glvol.ValidationError, match=f"at most {MAX_LIGHTS} fit the light uniform block"):
        glvol.render(scene, look_at((10, 10, 10), size=8))


# --- extreme values: rendered in float64, or refused with the value and the fix -----------------


def _huge_volume(lo=-3e38, hi=3e38):
    """The ramp's values spread over [lo, hi] in float32 (their difference overflows float32)."""
    data = ramp_volume(16).data.astype(np.float64)
    return Volume((lo + (hi - lo) * data / data.max()).astype(np.float32), name="huge")


def test_float32_values_near_their_limit_render_as_the_reference(glctx):
    tf = TransferFunction([[-3e38, 1, 1, 1, 0.0], [3e38, 1, 0.5, 0.2, 0.6]])
    scene = Scene([Leaf(volume=_huge_volume(), transfer_function=tf)])
    image, _ = against_reference(scene, look_at((8, 10, 6), distance=80, size=24), "float32-extremes")
    assert image[..., 3].max() > 0.5


def test_a_constant_volume_at_3e38_renders_its_one_value(glctx):
    """value_range gives min + 1 to a constant volume, which rounds back to min at 3e38."""
    tf = TransferFunction([[0, 1, 1, 1, 0.0], [3.4e38, 1, 0.5, 0.2, 0.5]])
    scene = Scene([Leaf(volume=Volume(np.full((8, 8, 8), 3e38, np.float32)), transfer_function=tf)])
    image, _ = against_reference(scene, look_at((3.5, 3.5, 3.5), distance=60, size=16), "constant-3e38")
    assert image[8, 8, 3] > 0.5


@pytest.mark.parametrize("points, message", [
    ([[-1e308, 1, 1, 1, 0], [0, 1, 1, 1, 0], [50, 1, 1, 1, 0.5], [1e308, 1, 1, 1, 1]],
     r"spans \[-1e\+308, 1e\+308\], wider than float64 can subtract .*drop the extreme points"),
    ([[-1e300, 1, 1, 1, 0], [0, 1, 1, 1, 0], [50, 1, 1, 1, 0.5], [1e300, 1, 1, 1, 1]],
     r"changes by 0\.5 within the volume's values \[0, 86\], but its 4096-entry table over \[-1e\+300, 1e\+300\] "
     r"has entries 4\.88e\+296 apart.*narrow the TF's values"),
], ids=["1e308", "1e300"])
def test_a_transfer_function_no_renderer_can_resolve_is_refused_by_both(glctx, points, message):
    scene = Scene([Leaf(volume=ramp_volume(16), transfer_function=TransferFunction(points), name="ct")])
    cam = look_at((8, 10, 6), distance=80, size=8)
    with pytest.raises(glvol.ValidationError, match=r"^leaf 'ct': transfer function 'tf' " + message):
        gpu(scene, cam)
    with pytest.raises(glvol.ValidationError, match=message):
        render_reference(scene, cam)


def test_a_closed_mesh_that_encloses_no_volume_is_refused_by_both(glctx):
    box = Mesh.box((0, 0, 0), (10, 10, 10))
    flat = Mesh(box.vertices * [1, 1, 0], box.faces, name="flat")  # closed and 2-manifold, zero thickness
    scene = Scene([Leaf(material=Material((1, 1, 1), 0.1, Surface((1, 1, 1), 0.5)), boundary=flat, name="sheet")])
    cam = look_at((5, 5, 0), distance=60, size=8)
    message = r"leaf 'sheet': boundary mesh 'flat' encloses no volume .*give the flat part a thickness"
    with pytest.raises(glvol.MeshError, match=message):
        gpu(scene, cam)
    with pytest.raises(glvol.MeshError, match=message):
        render_reference(scene, cam)


@pytest.mark.parametrize("leaf, message", [
    (lambda: Leaf(volume=ramp_volume(12), transfer_function=TransferFunction([[0, 1, 1, 1, 0], [80, 1, 1, 1, 0.5]],
                                                                              unit_distance=1e-300), name="ct"),
     r"leaf 'ct': transfer function 'tf' unit_distance 1e-300 mm makes extinctions up to 1\.38e\+301 /mm, above the "
     r"1e\+30 /mm the GPU composites in float32; use a unit_distance of 1e-30 mm or more"),
    (lambda: Leaf(material=Material((1, 1, 1), 1e300), boundary=Mesh.box((0, 0, 0), (10, 10, 10)), name="lead"),
     r"leaf 'lead': material extinction 1e\+300 /mm is above the 1e\+30 /mm the GPU composites in float32"),
], ids=["unit-distance", "extinction"])
def test_extinctions_beyond_float32_are_refused_by_the_gpu_and_opaque_in_the_reference(glctx, leaf, message):
    scene = Scene([leaf()])
    cam = look_at((5, 5, 5), distance=60, size=8)
    with pytest.raises(glvol.ValidationError, match=message):
        gpu(scene, cam)
    assert render_reference(scene, cam)[4, 4, 3] == pytest.approx(1.0)  # float64 renders it: opaque
