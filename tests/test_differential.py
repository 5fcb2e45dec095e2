"""The GPU renderer against the float64 reference on random scenes, and CSG identities on the GPU alone.

Issue 19, "Fuzzing": random volumes, meshes, placements and CSG trees (tests/random_scenes.py),
with coincident and touching faces, cameras inside objects and on faces. Two claims:

* the fragment-list image matches the reference within REFERENCE_LIMITS_TOLERANCE (per-channel
  max 0.01 on every pixel, RMS 0.003), by the rule of docs/rendering-model.md, "Comparing
  renderers" (tests/imagecompare.py ``reference_limits``): a pixel whose ray grazes an edge
  within the rasterizer's sub-pixel precision must match one of its limits (the reference at
  its ray moved by 1/64 pixel), a pixel whose ray runs in the plane of a face is not compared
  (counted);
* on the GPU alone, ``A - A`` draws nothing (bit for bit), and ``A n A = A``, ``A u B = B u A``
  (B drawn on its own and turned: they share no face) and ``A - B = A`` for a disjoint ``B`` hold
  to IDENTITY_TOLERANCE (1e-6), or MOVED_ATLAS_TOLERANCE (1e-3) where the two sides place their
  volumes in other atlas slots.

Profiles (tests/fuzzing.py): the short one in the default run draws the same scenes every run
(``fixed_short``: their kernels then come from Mesa's shader cache; the first run after a
change to the GLSL compiles them, minutes on llvmpipe); the long one, under ``-m slow``, draws
1,000 new scenes and 1,000 identity cases. A failure prints the scene's recipe (the Python that
builds it, names from tests/random_scenes.py) and hypothesis shrinks it.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, note, settings

import glvol
from glvol.reference import render_reference
from glvol.scene import Camera, Difference, Intersection, Leaf, Material, Mesh, Scene, Surface, Union

from fuzzing import PROFILES, count, fuzz_settings
from imagecompare import (REFERENCE_LIMITS_TOLERANCE, Tolerance, compare, edge_on_rays, nudge_pixels, nudged_camera,
                          origin_shift, reference_limits)
from random_scenes import random_scenes, random_trees, region_copy, replay, tree_pairs

#: Two GPU images of one region built two ways: the same fragments at the same t, composited by
#: kernels specialized differently (other leaf counts, CSG or not), so only float32 rounding of
#: sums in another order separates them.
IDENTITY_TOLERANCE = Tolerance(max_abs=1e-6, rms=1e-7)
#: The same, where the two sides place their volumes in other atlas slots (``A u B`` and
#: ``B u A`` put them in another order, ``A - B`` adds B's): the texture unit then interpolates
#: at other coordinates, and its filter weights (8 bits on llvmpipe) round differently, which
#: moves a sample by up to 1/512 of the step between its voxels. With the volumes made
#: constant the images are bit-identical again. A tenth of REFERENCE_LIMITS_TOLERANCE, which
#: budgets for these weights among four sources; a slot that read its neighbour's voxels (issue
#: 19: up to 0.99) is far outside it.
MOVED_ATLAS_TOLERANCE = Tolerance(max_abs=1e-3, rms=1e-4)


def atlas_order(scene) -> list:
    """The scene's volumes in the order the atlas packs them (glvol.render.gpu_scene)."""
    from glvol.render.records import gpu_leaf_order

    return list({id(leaf.volume): leaf.volume for leaf in gpu_leaf_order(scene) if leaf.is_volume})


def identity_tolerance(left: Scene, right: Scene) -> Tolerance:
    return IDENTITY_TOLERANCE if atlas_order(left) == atlas_order(right) else MOVED_ATLAS_TOLERANCE


def gpu(scene, camera, **options) -> np.ndarray:
    """The fragment-list image. A frame that drops fragments fails: the generators stay below K."""
    renderer = glvol.FragmentListRenderer(scene, glvol.RenderOptions(truncation="error", **options))
    try:
        return renderer.render(camera).image
    finally:
        renderer.release()


# ---- the GPU against the reference ------------------------------------------------------------


def assert_matches_reference(glctx, case, name="random-scene"):
    """Compare the GPU image of a :class:`RandomScene` with the reference and its limits."""
    image = gpu(case.scene, case.camera, **case.options)
    reference = render_reference(case.scene, case.camera, **case.options)
    limits = reference_limits(case.scene, case.camera, image, reference, nudge_pixels(glctx), **case.options)
    compare(image, limits.expected, REFERENCE_LIMITS_TOLERANCE, name)
    return image, limits


@pytest.mark.parametrize("profile", PROFILES)
def test_gpu_matches_the_reference_on_random_scenes(glctx, profile):
    @fuzz_settings(profile, short=20, long=1000, fixed_short=True)
    @given(random_scenes())
    def check(case):
        note(case.describe())
        image, limits = assert_matches_reference(glctx, case)
        count("differential scenes", "match")
        ill, edge_on = int((limits.ill_conditioned & ~limits.edge_on).sum()), int(limits.edge_on.sum())
        count("differential pixels", "matched the reference", image.shape[0] * image.shape[1] - ill - edge_on)
        count("differential pixels", "ill-conditioned, matched a limit", ill)
        count("differential pixels", "edge-on, not compared", edge_on)

    check()


# ---- identities on the GPU alone --------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES)
def test_a_minus_a_is_empty(glctx, profile):
    @fuzz_settings(profile, short=5, long=250, fixed_short=True)
    @given(random_trees())
    def check(case):
        note(case.describe())
        image = gpu(Scene([Difference(case.a, region_copy(case.a))], lights=case.lights), case.camera)
        assert np.abs(image).max() == 0.0
        count("identities", "A - A = 0")

    check()


@pytest.mark.parametrize("profile", PROFILES)
def test_a_intersection_a_equals_a(glctx, profile):
    @fuzz_settings(profile, short=5, long=250, fixed_short=True)
    @given(random_trees())
    def check(case):
        note(case.describe())
        both = gpu(Scene([Intersection(case.a, region_copy(case.a))], lights=case.lights), case.camera)
        compare(both, gpu(Scene([case.a], lights=case.lights), case.camera), IDENTITY_TOLERANCE, "a-n-a")
        count("identities", "A n A = A")

    check()


def shared_groups(a, b, camera) -> np.ndarray:
    """(H, W) bool: pixels whose ray meets a face of A and a face of B within twice the group
    tolerance of each other (where the faces cross), the reference's fragments. There the two are
    one group, whose surface is its first leaf's in leaf order (docs/rendering-model.md,
    "Surfaces"): A u B draws A's, B u A draws B's."""
    from glvol.reference import GROUP_EPSILON_ABS, GROUP_EPSILON_REL, ray_fragments

    leaves_of_a = len(Scene([a], lights=[]).leaves())
    origins, directions = camera.rays()
    fragments = ray_fragments(Scene([a, b], lights=[]), origins, directions)  # sorted by ray, then t
    of_b = fragments.leaf >= leaves_of_a
    gap = np.diff(fragments.t)
    near = gap <= 2 * (GROUP_EPSILON_ABS + GROUP_EPSILON_REL * fragments.t[:-1])
    # A pair of A's and B's fragments within a distance has a neighbouring such pair within it.
    shared = (np.diff(fragments.ray) == 0) & near & (of_b[1:] != of_b[:-1])
    mask = np.zeros(camera.height * camera.width, bool)
    mask[fragments.ray[1:][shared]] = True
    return mask.reshape(camera.height, camera.width)


@pytest.mark.parametrize("profile", PROFILES)
def test_a_union_b_equals_b_union_a(glctx, profile):
    """Except at the pixels where a face of A and a face of B fall in one fragment group (they
    cross there: which surface is drawn follows leaf order, and the swap changes it)."""
    @fuzz_settings(profile, short=5, long=250, fixed_short=True)
    @given(tree_pairs())
    def check(case):
        note(case.describe())
        ab, ba = Scene([Union(case.a, case.b)], lights=case.lights), Scene([Union(case.b, case.a)], lights=case.lights)
        tol = identity_tolerance(ab, ba)
        image_ab, image_ba = gpu(ab, case.camera), gpu(ba, case.camera)
        shared = shared_groups(case.a, case.b, case.camera)
        image_ba[shared] = image_ab[shared]
        compare(image_ab, image_ba, tol, "a-u-b")
        count("identities", "A u B = B u A" + ("" if tol is IDENTITY_TOLERANCE else ", volumes moved in the atlas"))
        count("identity pixels", "A u B = B u A, left out: A and B in one group", int(shared.sum()))
        count("identity pixels", "A u B = B u A, compared", shared.size - int(shared.sum()))

    check()


@pytest.mark.parametrize("profile", PROFILES)
def test_a_minus_a_disjoint_b_equals_a(glctx, profile):
    @fuzz_settings(profile, short=5, long=250, fixed_short=True)
    @given(tree_pairs(disjoint=True))
    def check(case):
        note(case.describe())
        cut, a = Scene([Difference(case.a, case.b)], lights=case.lights), Scene([case.a], lights=case.lights)
        tol = identity_tolerance(cut, a)
        compare(gpu(cut, case.camera), gpu(a, case.camera), tol, "a-minus-disjoint-b")
        count("identities", "A - B = A, B disjoint" + ("" if tol is IDENTITY_TOLERANCE else ", volumes moved in the atlas"))

    check()


def test_a_random_scene_recipe_rebuilds_the_scene():
    """What a failure prints is enough to replay it: the recipe's scene and camera render as the case's
    (at 8 x 8 pixels of the same view, which is enough to see a difference and quick)."""
    @settings(max_examples=5, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(random_scenes())
    def check(case):
        names = replay(case.describe().splitlines())
        assert names["options"] == case.options
        replayed = render_reference(names["scene"], names["camera"].with_viewport(8, 8), **case.options)
        np.testing.assert_array_equal(replayed, render_reference(case.scene, case.camera.with_viewport(8, 8), **case.options))

    check()


def test_where_faces_of_a_and_b_share_a_group_a_union_b_draws_a_and_b_union_a_draws_b(glctx):
    """The rule the identity test leaves pixels out by: two boxes, the second turned about z, so
    their top faces are coplanar where the squares overlap (one group: the first leaf's surface)."""
    from glvol.scene import transform

    box = Mesh.box((0, 0, 0), (10, 10, 10))
    a = Leaf(material=Material(surface=Surface((1, 0, 0), 0.5)), boundary=box, name="A")
    b = Leaf(material=Material(surface=Surface((0, 0, 1), 0.5)), boundary=box, name="B",
             world_from_object=transform.translation((5, 5, 0)) @ transform.rotation((0, 0, 1), 30) @ transform.translation((-5, -5, 0)))
    camera = Camera(eye=(5, 5, 40), target=(5, 5, 0), up=(0, 1, 0), projection="orthographic", ortho_height=18.0, width=24,
                    height=24)
    ab, ba = gpu(Scene([Union(a, b)], lights=[]), camera), gpu(Scene([Union(b, a)], lights=[]), camera)
    shared = shared_groups(a, b, camera)
    assert 0 < shared.sum() < shared.size and np.abs(ab - ba)[shared].max() > 0.2
    compare(ab * ~shared[..., None], ba * ~shared[..., None], IDENTITY_TOLERANCE, "shared-groups")


# ---- the rule for ill-conditioned pixels ------------------------------------------------------


def _grazed_box():
    """A box whose side faces x, y = +-4 run through pixel centres of an orthographic view."""
    box = Leaf(material=Material((1, 0.5, 0.25), 0.1, Surface((1, 1, 1), 0.3)), boundary=Mesh.box((-4, -4, -4), (4, 4, 4)))
    camera = Camera(eye=(0.5, 0.5, 50), target=(0.5, 0.5, 0), up=(0, 1, 0), projection="orthographic", ortho_height=16.0,
                    width=16, height=16)
    return Scene([box], lights=[]), camera


def test_a_ray_through_a_silhouette_edge_is_ill_conditioned_and_may_take_either_limit():
    """The centre ray touches the box's silhouette edge x = z = 4 from an oblique view (it lies in
    no face's plane): moved by 1/64 pixel it crosses the corner (two surfaces of opacity 0.3) or
    misses it, and the GPU's ray may fall on either side."""
    scene, _ = _grazed_box()
    d = np.array([0.3, 0.4, -1.0]) / np.linalg.norm([0.3, 0.4, -1.0])
    edge_point = np.array([4.0, 0.0, 4.0])
    camera = Camera(eye=edge_point - 50 * d, target=edge_point, up=(0, 1, 0), projection="orthographic",
                    ortho_height=15.0, width=15, height=15)  # pixel (7, 7) looks through the eye
    reference = render_reference(scene, camera)
    moved = [render_reference(scene, nudged_camera(camera, dx, dy))[7, 7]
             for dx, dy in ((-1 / 64, 0), (1 / 64, 0), (0, -1 / 64), (0, 1 / 64))]
    image = reference.copy()
    image[7, 7] = max(moved, key=lambda rgba: rgba[3])  # the GPU's ray crossed the corner
    assert image[7, 7, 3] > 0.4 and reference[7, 7, 3] < 0.01
    limits = reference_limits(scene, camera, image, reference, nudge=1 / 64)
    assert limits.ill_conditioned[7, 7] and not limits.edge_on[7, 7] and limits.checked == 1
    compare(image, limits.expected, REFERENCE_LIMITS_TOLERANCE, "ill-conditioned-silhouette")


def _eye_on_a_face():
    """The eye on the face y = 0 of a box, looking along it (+x); image rows look into the box
    (above the centre row) or out of it (below), at about 0.08 rad per row."""
    box = Leaf(material=Material((1, 0.5, 0.25), 0.05, Surface((1, 1, 1), 0.5)), boundary=Mesh.box((0, 0, 0), (10, 10, 10)))
    camera = Camera(eye=(5, 0, 5), target=(6, 0, 5), up=(0, 1, 0), fov_y=60, width=15, height=15)
    return Scene([box], lights=[]), camera


def test_a_ray_grazing_a_face_that_holds_the_eye_is_ill_conditioned():
    """Row 6 enters the box at 0.08 rad to the face the eye lies on: in float64 the face is at the
    ray origin (no fragment, the ray starts inside); with the eye a few float32 ulps outside, as
    the GPU may hold it, the ray meets the face at t = offset / 0.08, beyond the group tolerance,
    and draws it. Both are limits of that pixel; row 4, at 0.23 rad, has one value."""
    from glvol.reference import trace_rays

    scene, camera = _eye_on_a_face()
    reference = render_reference(scene, camera)
    origins, directions = camera.rays()
    image = reference.copy()
    for row in (6, 4):
        outside = origins[row, 7] - (0, origin_shift(scene, camera), 0)
        image[row, 7] = trace_rays(scene, outside, directions[row, 7])[0]
    assert image[6, 7, 3] > reference[6, 7, 3] + 0.1 and np.allclose(image[4, 7], reference[4, 7])
    image[4, 7] = image[6, 7]  # a wrong value there
    limits = reference_limits(scene, camera, image, reference, nudge=1 / 64)
    assert limits.ill_conditioned[6, 7] and not limits.edge_on[6, 7] and not limits.ill_conditioned[4, 7]
    assert np.array_equal(limits.expected[6, 7], image[6, 7]) and np.array_equal(limits.expected[4, 7], reference[4, 7])


def test_a_wrong_pixel_away_from_edges_is_not_excused():
    scene, camera = _grazed_box()
    reference = render_reference(scene, camera)
    image = reference.copy()
    image[8, 8] = 0.0  # the centre of the box: a wrong value
    limits = reference_limits(scene, camera, image, reference, nudge=1 / 64)
    assert not limits.ill_conditioned.any()
    with pytest.raises(AssertionError, match="bad pixels"):
        compare(image, limits.expected, REFERENCE_LIMITS_TOLERANCE, "not-ill-conditioned")


def test_rays_in_the_plane_of_a_face_are_edge_on():
    """An orthographic view along the box's bottom face z = -4 (and along its side faces x = -4,
    x = 4): the pixel row at z = -4 runs in the bottom face's plane across the box (the
    rasterizer sees its triangles as lines), and in the row above only the columns x = -4 and
    x = 4 run in a face's plane."""
    scene, _ = _grazed_box()
    camera = Camera(eye=(0.5, -20, -4), target=(0.5, 0, -4), up=(0, 0, 1), projection="orthographic", ortho_height=17.0,
                    width=16, height=17)
    origins, directions = camera.rays()  # row 8 at z = -4, row 7 at z = -3; column c at x = c - 7
    bottom_row = edge_on_rays(scene, camera, origins[8], directions[8], nudge=1 / 64)
    row_above = edge_on_rays(scene, camera, origins[7], directions[7], nudge=1 / 64)
    assert np.nonzero(bottom_row)[0].tolist() == list(range(3, 12))  # x = -4 .. 4
    assert np.nonzero(row_above)[0].tolist() == [3, 11]


def test_an_edge_on_pixel_is_not_compared_and_is_counted():
    scene, _ = _grazed_box()
    camera = Camera(eye=(0.5, -20, -4), target=(0.5, 0, -4), up=(0, 0, 1), projection="orthographic", ortho_height=17.0,
                    width=16, height=17)
    reference = render_reference(scene, camera)
    image = reference.copy()
    image[8, 6] = (0.3, 0.2, 0.1, 0.9)  # the GPU drew a fragment of the edge-on face at some depth
    limits = reference_limits(scene, camera, image, reference, nudge=1 / 64)
    assert limits.edge_on[8, 6] and limits.edge_on.sum() == 1
    compare(image, limits.expected, REFERENCE_LIMITS_TOLERANCE, "edge-on")


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_a_camera_nudged_by_one_pixel_sees_the_next_pixel(projection):
    camera = Camera(eye=(3, -40, 5), target=(1, 2, 0), up=(0, 0, 1), fov_y=30, projection=projection, width=32, height=24)
    origins, directions = camera.rays()
    right, up = nudged_camera(camera, 1.0, 0.0).rays(), nudged_camera(camera, 0.0, 1.0).rays()
    # Orthographic rays shift exactly; perspective rays turn (a pixel's angle at the centre).
    atol = 1e-9 if projection == "orthographic" else 1e-4
    for (o, d), (o_next, d_next) in ((right, (origins[12, 17], directions[12, 17])), (up, (origins[11, 16], directions[11, 16]))):
        np.testing.assert_allclose(o[12, 16], o_next, atol=1e-9)
        np.testing.assert_allclose(d[12, 16], d_next, atol=atol)


# ---- found by the fuzzer ----------------------------------------------------------------------

#: Red is first in the scene, blue second; both surfaces have opacity 0.5 and no lights shade
#: them. The pixel at the centre sees the coincident front faces (z = 10), then the back faces.
COINCIDENT_SURFACES = {
    # Two items: red then blue at the front (0.5 R + 0.25 B), again at the back (T = 0.25).
    "two items": (0.625, 0.0, 0.3125, 0.9375),
    # One union is one item: it draws one surface per group, its first leaf's (red).
    "one union": (0.75, 0.0, 0.0, 0.75),
    # Blue is a box inside red against red's z = 10 face: other triangles on the same plane, so
    # the two t differ by rounding. Red, blue at z = 10; blue's back at z = 5; red's at z = 0.
    "face within a face": (0.5625, 0.0, 0.375, 0.9375),
    # A volume leaf comes first in leaf order (volumes, then materials): blue, then red.
    "volume leaf second": (0.3125, 0.0, 0.625, 0.9375),
}


@pytest.mark.parametrize("case", list(COINCIDENT_SURFACES))
def test_coincident_surfaces_composite_in_leaf_order_in_every_renderer(glctx, case):
    """Where the front faces of two leaves coincided, the fragment lists drew them in the order the
    rasterizer delivered them (blue first), the reference and depth peeling in the order of their
    t (red first where the t were equal, either where they differed by rounding). Now all three
    composite a group's surfaces in leaf order (docs/rendering-model.md, "Surfaces")."""
    from glvol.render.depthpeel import DepthPeelingRenderer
    from glvol.scene import TransferFunction, Volume, transform

    tilt = transform.translation((3, -2, 7)) @ transform.rotation((1, 2, 3), 37)  # t of coplanar triangles round apart
    box = Mesh.box((0, 0, 0), (10, 10, 10))
    red = Leaf(material=Material(surface=Surface((1, 0, 0), 0.5)), boundary=box, world_from_object=tilt, name="red")
    blue_box = Mesh.box((2, 2, 5), (8, 8, 10)) if case == "face within a face" else box
    if case == "volume leaf second":
        clear = TransferFunction([[0, 1, 1, 1, 0], [1, 1, 1, 1, 0]])
        blue = Leaf(volume=Volume(np.zeros((2, 2, 2), np.float32)), transfer_function=clear,
                    material=Material(surface=Surface((0, 0, 1), 0.5)), boundary=box, world_from_object=tilt, name="blue")
    else:
        blue = Leaf(material=Material(surface=Surface((0, 0, 1), 0.5)), boundary=blue_box, world_from_object=tilt, name="blue")
    scene = Scene([Union(red, blue)] if case == "one union" else [red, blue], lights=[])
    eye, target = transform.transform_points(tilt, np.array([[5.0, 5, 40], [5, 5, 5]]))
    camera = Camera(eye, target, up=tilt[:3, :3] @ (0, 1, 0), fov_y=20, width=8, height=8)
    peel = DepthPeelingRenderer(scene)
    try:
        images = {"fragment lists": gpu(scene, camera), "depth peeling": peel.render(camera).image,
                  "reference": render_reference(scene, camera)}
    finally:
        peel.release()
    for name, image in images.items():
        np.testing.assert_allclose(image[4, 4], COINCIDENT_SURFACES[case], atol=1e-5, err_msg=name)


def test_surface_normals_of_a_non_uniformly_scaled_mesh_match_the_reference(glctx):
    """The build pass interpolated the world vertex normals before normalizing them; under a
    non-uniform scaling their lengths differ, so the vertices were weighted by those lengths and
    the Phong colour of a box's faces was off by up to 0.1 on 12 % of its pixels (the reference normalizes each
    world vertex normal first, docs/rendering-model.md, "Surfaces")."""
    from glvol.scene import Light, transform

    box = Leaf(material=Material(surface=Surface((0.5, 0.8, 0.4), 0.6)), boundary=Mesh.box((0, 0, 0), (10, 10, 10)),
               world_from_object=transform.scaling((0.4, 1.0, 2.5)), name="squashed")
    scene = Scene([box], lights=[Light("directional", direction=(0.4, 0.6, -0.7))])
    camera = Camera(eye=(-12, -20, 40), target=(2, 5, 12), up=(0, 0, 1), fov_y=40, width=32, height=32)
    image = gpu(scene, camera)
    limits = reference_limits(scene, camera, image, render_reference(scene, camera), nudge_pixels(glctx))
    compare(image, limits.expected, REFERENCE_LIMITS_TOLERANCE, "non-uniform-normals")


def test_a_mip_tie_between_volumes_goes_to_the_first_leaf(glctx):
    """Both volumes' values lie above their TFs' domains, so both reach u = 1. The GPU kept the
    first sample along the ray that reached the maximum (the near volume, second in the scene),
    the reference the first leaf: blue at alpha 0.9 on the GPU, red at 0.5 in the reference (the
    fuzzer's case: 0.16 against 0). A tie now goes to the first leaf in both
    (docs/rendering-model.md, "MIP mode")."""
    from glvol.scene import TransferFunction, Volume, transform

    bright = Volume(np.full((3, 3, 3), 200, np.uint8))
    far = Leaf(volume=bright, transfer_function=TransferFunction([[0, 1, 0, 0, 0.0], [100, 1, 0, 0, 0.5]]), name="far")
    near = Leaf(volume=bright, transfer_function=TransferFunction([[0, 0, 0, 1, 0.0], [100, 0, 0, 1, 0.9]]),
                world_from_object=transform.translation((0, 0, 10)), name="near")
    scene = Scene([far, near], lights=[])
    camera = Camera(eye=(1, 1, 40), target=(1, 1, 0), up=(0, 1, 0), fov_y=10, width=8, height=8)
    image = gpu(scene, camera, mode="mip")
    np.testing.assert_allclose(image[4, 4], (0.5, 0, 0, 0.5), atol=1e-4)  # far's TF at u = 1: red, alpha 0.5
    compare(image, render_reference(scene, camera, mode="mip"), REFERENCE_LIMITS_TOLERANCE, "mip-tie")
