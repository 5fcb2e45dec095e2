"""Separable AND / OR groups in the ray kernel (thesis 8.1, Fig. 8.3; glvol/scene/separable.py,
glsl/lib/separable_tf.glsl): the GPU against the float64 reference renderer, which combines a
group's samples with glvol.tf.separable.combine (SeparableTF.evaluate's rule); the reference
against SeparableTF.evaluate itself; kernels without AND groups unchanged; bad groups refused.

Two small registered volumes on one grid (20^3, 1 mm): two offset Gaussian blobs (uint8). A's TF
is orange over [50, 200]; B's is orange up to 140 and turns blue by 180, so AND passes where both
blobs are orange and alike and fails in B's blue core.
"""
import numpy as np
import pytest

import glvol
from glvol.errors import SceneError
from glvol.reference import render_reference
from glvol.render import RenderOptions
from glvol.render.fraglist import FragmentListRenderer
from glvol.render.records import specialization
from glvol.scene import Leaf, Material, Scene, SeparableGroup, TransferFunction, Volume, transform
from glvol.scene.io import load_scene_text
from glvol.tf import SeparableTF

from glslpp import active_source
from imagecompare import REFERENCE_TOLERANCE, compare
from scenes import look_at

N = 20


def blob(shift, name):
    x = np.linspace(-1, 1, N)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    data = np.exp(-2.5 * ((X - shift[0]) ** 2 + (Y - shift[1]) ** 2 + (Z - shift[2]) ** 2)) * 200
    return Volume(data.astype(np.uint8), spacing=1.0, name=name)


VOLUME_A, VOLUME_B = blob((0.2, 0.0, 0.0), "a"), blob((-0.2, 0.1, 0.0), "b")
ORANGE = (0.9, 0.6, 0.0)
TF_A = TransferFunction([[0, *ORANGE, 0], [50, *ORANGE, 0], [200, *ORANGE, 0.5]], name="tf_a")
TF_B = TransferFunction([[0, *ORANGE, 0], [40, *ORANGE, 0], [140, *ORANGE, 0.4], [180, 0.3, 0.6, 1.0, 0.5],
                         [200, 0.3, 0.6, 1.0, 0.5]], name="tf_b")
CAMERA = look_at((9.5, 9.5, 9.5), distance=70, size=40)


def two_volume_scene(op=None, similarity=0.25, **leaf_options):
    a = Leaf(VOLUME_A, TF_A, name="a", **leaf_options)
    b = Leaf(VOLUME_B, TF_B, name="b", **leaf_options)
    groups = [SeparableGroup([a, b], op, similarity, name="ab")] if op else []
    return Scene([a, b], separable=groups)


def kernel_text(scene, options=None):
    r = FragmentListRenderer(scene, options or RenderOptions())
    try:
        return active_source(r.shader_source(CAMERA))
    finally:
        r.release()


# -- the kernel against the reference


def test_and_group_matches_the_reference(glctx):
    scene = two_volume_scene("and")
    image, ref = glvol.render(scene, CAMERA), render_reference(scene, CAMERA)
    compare(image, ref, REFERENCE_TOLERANCE, "separable-and")
    assert ref[..., 3].max() > 0.5  # AND shows something opaque ...
    assert ref[..., 3].sum() < 0.5 * render_reference(two_volume_scene(), CAMERA)[..., 3].sum()  # ... and hides much


def test_or_group_matches_the_reference_and_is_the_plain_blend(glctx):
    scene = two_volume_scene("or")
    image = glvol.render(scene, CAMERA)
    compare(image, render_reference(scene, CAMERA), REFERENCE_TOLERANCE, "separable-or")
    assert np.array_equal(image, glvol.render(two_volume_scene(), CAMERA))


def test_the_kernel_uses_the_groups_similarity(glctx):
    strict, loose = two_volume_scene("and", 0.25), two_volume_scene("and", 1.0)
    loose_ref = render_reference(loose, CAMERA)
    compare(glvol.render(loose, CAMERA), loose_ref, REFERENCE_TOLERANCE, "separable-and-loose")
    assert loose_ref[..., 3].sum() > 1.5 * render_reference(strict, CAMERA)[..., 3].sum()  # B's blue core shows


def test_two_groups_and_an_ungrouped_material_match_the_reference(glctx):
    leaves = [Leaf(VOLUME_A, TF_A, name="a"), Leaf(VOLUME_B, TF_B, name="b"),
              Leaf(VOLUME_B, TF_A, name="c", world_from_object=transform.translation((6, 0, 0))),
              Leaf(VOLUME_A, TF_A, name="d", world_from_object=transform.translation((6, 0, 0)))]
    glass = Leaf(material=Material((0.2, 0.4, 0.9), extinction=0.02), boundary=leaves[0].boundary, name="glass",
                 world_from_object=transform.translation((0, 0, -6)))
    scene = Scene([*leaves, glass], separable=[SeparableGroup(["a", "b"], name="g1"),
                                               SeparableGroup(["c", "d"], similarity=0.5, name="g2")])
    camera = look_at((12, 9.5, 6), distance=80, size=40)
    compare(glvol.render(scene, camera), render_reference(scene, camera), REFERENCE_TOLERANCE, "separable-two-groups")


def test_depth_peeling_draws_and_groups_as_the_fragment_lists_do(glctx):
    scene = two_volume_scene("and")
    compare(glvol.render(scene, CAMERA, renderer="depthpeel"), glvol.render(scene, CAMERA), REFERENCE_TOLERANCE,
            "separable-and-depthpeel")


def test_the_reference_and_is_separable_tf_evaluate_along_a_ray():
    # One orthographic ray along x through the blobs' centres (y = 9.5 + 0.5 * ..., z = 9.5): the
    # reference's composited samples against SeparableTF.evaluate of the trilinear values there.
    from scipy.ndimage import map_coordinates

    from glvol.scene import Camera

    scene = two_volume_scene("and")
    camera = Camera(eye=(-30.0, 9.5, 9.5), target=(9.5, 9.5, 9.5), up=(0, 0, 1), projection="orthographic",
                    ortho_height=1.0, width=1, height=1)
    got = render_reference(scene, camera, early_termination=1.0)[0, 0]
    t = np.arange(N) + 0.5 - 0.5  # the box [-0.5, 19.5] in samples of 1 mm at their midpoints: x = 0 .. 19
    points = np.stack([t, np.full(N, 9.5), np.full(N, 9.5)])
    values = np.stack([map_coordinates(v.data.astype(float), points, order=1) for v in (VOLUME_A, VOLUME_B)], -1)
    rgba = SeparableTF((TF_A, TF_B), "and").evaluate(values)
    color, transmittance = np.zeros(3), 1.0
    for c, a in zip(rgba[:, :3], rgba[:, 3]):  # unit distance = step = 1 mm: alpha per sample as is
        color += transmittance * a * c
        transmittance *= 1.0 - a
    assert got[3] > 0.1
    np.testing.assert_allclose(got, [*color, 1.0 - transmittance], atol=1e-9)


# -- specialization


def test_scenes_without_and_groups_compile_to_the_same_kernel(glctx):
    plain = kernel_text(two_volume_scene())
    assert "separable" not in plain.lower()
    assert kernel_text(two_volume_scene("or")) == plain
    options = RenderOptions()
    scene = two_volume_scene("or")
    r = FragmentListRenderer(scene, options)
    try:
        assert "HAS_SEPARABLE" not in specialization(scene, r.gpu.order, r.gpu.csg, CAMERA, options)
    finally:
        r.release()


def test_an_and_group_compiles_the_separable_code(glctx):
    assert "separableResolve" in kernel_text(two_volume_scene("and"))


# -- scene files


def test_a_scene_file_separable_table_makes_a_group():
    text = """
    [volumes.a]
    phantom = "blobs"
    [transfer_functions.t]
    preset = "ct_bone"
    [objects.x]
    volume = "a"
    transfer_function = "t"
    [objects.y]
    volume = "a"
    transfer_function = "t"
    [separable.xy]
    leaves = ["x", "y"]
    similarity = 0.3
    """
    (group,) = load_scene_text(text).scene.separable
    assert (group.name, group.op, group.similarity, [l.name for l in group.leaves]) == ("xy", "and", 0.3, ["x", "y"])


@pytest.mark.parametrize("table, message", [
    ('leaves = ["x", "z"]', "separable.g.leaves[1]: no object named 'z'"),
    ('leaves = ["x"]', "needs two or more volume leaves, got 1"),
    ('leaves = ["x", "y"]\nop = "xor"', "separable.g.op: expected one of"),
    ('leaves = ["x", "y"]\nsimilarity = 2', "separable.g.similarity: expected a number in [0, 1]"),
    ('leafs = ["x", "y"]', "did you mean 'leaves'"),
])
def test_bad_scene_file_groups_are_refused(table, message):
    text = ('[volumes.a]\nphantom = "blobs"\n[transfer_functions.t]\npreset = "ct_bone"\n'
            '[objects.x]\nvolume = "a"\ntransfer_function = "t"\n[objects.y]\nvolume = "a"\ntransfer_function = "t"\n'
            f'[separable.g]\n{table}\n')
    with pytest.raises(SceneError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_scene_text(text)


# -- bad groups


def leaves_ab():
    return Leaf(VOLUME_A, TF_A, name="a"), Leaf(VOLUME_B, TF_B, name="b")


def test_a_group_of_one_leaf_is_refused():
    a, _ = leaves_ab()
    with pytest.raises(SceneError, match="needs two or more volume leaves, got 1"):
        SeparableGroup([a])


def test_an_unknown_leaf_name_is_refused():
    a, b = leaves_ab()
    with pytest.raises(SceneError, match="no leaf named 'c'"):
        Scene([a, b], separable=[SeparableGroup(["a", "c"])])


def test_a_leaf_outside_the_scene_is_refused():
    a, b = leaves_ab()
    other = Leaf(VOLUME_A, TF_A, name="other")
    with pytest.raises(SceneError, match="leaf 'other' is not in scene"):
        Scene([a, b], separable=[SeparableGroup([a, other])])


def test_a_material_leaf_is_refused():
    a, _ = leaves_ab()
    m = Leaf(material=Material((1, 1, 1), 0.1), boundary=a.boundary, name="m")
    with pytest.raises(SceneError, match="leaf 'm' is a material leaf"):
        Scene([a, m], separable=[SeparableGroup([a, m])])


def test_a_leaf_in_two_groups_is_refused():
    a, b = leaves_ab()
    c = Leaf(VOLUME_B, TF_A, name="c")
    with pytest.raises(SceneError, match="leaf 'a' is already in separable group 'g1'"):
        Scene([a, b, c], separable=[SeparableGroup([a, b], name="g1"), SeparableGroup([a, c], name="g2")])


def test_shaded_and_group_matches_the_reference(glctx):
    # The test compares TF colours; the contribution mixes the Phong-shaded sample colours.
    from glvol.scene import Phong

    scene = two_volume_scene("and", shading=Phong())
    image, ref = glvol.render(scene, CAMERA), render_reference(scene, CAMERA)
    compare(image, ref, REFERENCE_TOLERANCE, "separable-and-shaded")
    assert np.abs(ref - render_reference(two_volume_scene("and"), CAMERA)).max() > 0.05  # shading shows


def test_leaves_with_different_unit_distances_are_refused():
    a = Leaf(VOLUME_A, TF_A, name="a")
    b = Leaf(Volume(VOLUME_B.data, spacing=2.0, name="b2"), TF_B, name="b")  # default unit: its 2 mm voxel edge
    with pytest.raises(SceneError, match="unit distances differ"):
        Scene([a, b], separable=[SeparableGroup([a, b])])


def test_leaves_on_different_grids_with_one_unit_are_accepted(glctx):
    # Not required: each leaf is sampled at the same world point (here B is moved by 1.5 mm).
    a = Leaf(VOLUME_A, TF_A, name="a")
    b = Leaf(VOLUME_B, TF_B, name="b", world_from_object=transform.translation((1.5, 0, 0)))
    scene = Scene([a, b], separable=[SeparableGroup([a, b])])
    compare(glvol.render(scene, CAMERA), render_reference(scene, CAMERA), REFERENCE_TOLERANCE, "separable-moved")


def test_mip_with_an_and_group_is_refused(glctx):
    with pytest.raises(SceneError, match="MIP mode"):
        glvol.render(two_volume_scene("and"), CAMERA, mode="mip")
    with pytest.raises(SceneError, match="MIP mode"):
        render_reference(two_volume_scene("and"), CAMERA, mode="mip")


def test_lit_and_group_leaves_under_light_transport_are_refused(glctx):
    with pytest.raises(SceneError, match="emission_only"):
        glvol.render(two_volume_scene("and"), CAMERA, lighting="l1")


# -- the gallery's AND entries


def test_a_gallery_combination_keeps_an_and_entrys_layers_as_one_group_in_its_scene_file(glctx):
    from glvol.gallery.model import Entry, Layer, View, build_scene, combined_layers, scene_text

    entries = {"pair": Entry("pair", "a AND b", "and", (Layer("a", TF_A, "pair"), Layer("b", TF_B, "pair"))),
               "single": Entry("single", "a", "initial", (Layer("a", TF_B),))}
    layers = combined_layers(entries, View(entries=("pair", "single"), opacity=0.5))
    assert [(l.volume, l.group) for l in layers] == [("a", None), ("a", "and_pair"), ("b", "and_pair")]
    scene = build_scene(layers, {"a": VOLUME_A, "b": VOLUME_B})
    (group,) = scene.separable
    assert [l.name for l in group.leaves] == ["layer_1", "layer_2"]
    text = scene_text(layers, {"a": {"phantom": "blobs"}, "b": {"phantom": "blobs"}}, CAMERA, 1.0)
    assert '[separable.and_0]\nleaves = ["layer_1", "layer_2"]\nop = "and"\nsimilarity = 0.25' in text
