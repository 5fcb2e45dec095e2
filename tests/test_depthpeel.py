"""The depth-peeling baseline against the fragment-list renderer (a differential test, style point 10).

Both renderers rasterize the same triangles with the same vertex shader, compute t with the same
expression, group coincident fragments with the same tolerance and run the same segment and
group-crossing GLSL, so their images agree to float rounding: PEEL_TOLERANCE allows 1e-4 per
channel and 1e-5 RMS for drivers that compile the two kernels' arithmetic differently (fused
multiply-adds); on Mesa llvmpipe the images are bit-identical (max-abs 0, RMS 0 on every scene
here). A pixel that differs by more than 0.02 fails (bad_fraction 0).
"""
import re

import numpy as np
import pytest

import glvol
from glvol.errors import TruncatedImageError, TruncatedImageWarning
from glvol.imageio import read_exr
from glvol.gl.shader import GLSL_ROOT, assemble
from glvol.render.depthpeel import DepthPeelingRenderer, peel_ray_bytes
from glvol.scene import (Camera, Difference, Intersection, Leaf, Light, Material, Mesh, Scene, Surface,
                         TransferFunction, Union, transform)

from imagecompare import Tolerance, compare
from scenes import (blob_volume, box_copies, cool_tf, look_at, material_box_scene, multi_volume_csg_scene, ramp_volume,
                    shaded_scene, staggered_faces_scene, warm_tf)

PEEL_TOLERANCE = Tolerance(max_abs=1e-4, rms=1e-5, bad_fraction=0.0, bad_threshold=0.02)


def both(scene, camera, **options):
    """(fragment-list result, depth-peeling result) for the same scene, camera and options."""
    opts = glvol.RenderOptions(**options)
    fraglist = glvol.FragmentListRenderer(scene, opts)
    peel = DepthPeelingRenderer(scene, opts)
    try:
        return fraglist.render(camera), peel.render(camera)
    finally:
        fraglist.release()
        peel.release()


def assert_same_image(scene, camera, name, **options):
    fl, dp = both(scene, camera, **options)
    c = compare(dp.image, fl.image, PEEL_TOLERANCE, f"depthpeel-{name}")
    print(f"{name}: max_abs {c.max_abs:.3g} rms {c.rms:.3g} layers {dp.stats['layers']} "
          f"(fragment-list max depth {fl.stats['max_depth']})")
    assert dp.stats["fragments"] == fl.stats["fragments"]
    # Every fragment is crossed once, except behind rays that reached the early-termination opacity.
    if options.get("early_termination") == 1.0:
        assert dp.stats["fragments_crossed"] == dp.stats["fragments"]
    assert dp.stats["fragments_crossed"] <= dp.stats["fragments"]
    assert dp.stats["samples"] == fl.stats["samples"]
    assert not dp.stats["layer_cap_reached"] and dp.log == []
    return fl, dp


# --- the scenes of tests/scenes.py ----------------------------------------------------------


def test_multi_volume_csg_scene(glctx):
    """Three overlapping transformed volumes, CSG difference and intersection, a translucent torus."""
    fl, dp = assert_same_image(multi_volume_csg_scene(), look_at((12, 12, 10), size=48), "multi-volume-csg")
    assert dp.image[..., 3].max() > 0.5
    assert dp.stats["layers"] >= 8 and dp.stats["peel_passes"] == dp.stats["layers"]


def test_orthographic_camera(glctx):
    cam = look_at((12, 12, 10), size=40, projection="orthographic", ortho_height=60.0)
    assert_same_image(multi_volume_csg_scene(), cam, "orthographic")


def test_gradient_shading(glctx):
    assert_same_image(shaded_scene(), look_at((0, 0, 0), distance=110, size=40), "shaded")


def test_material_box_with_surface_has_two_layers(glctx):
    scene = material_box_scene(0.05, surface=Surface((1, 1, 1), 0.3))
    _, dp = assert_same_image(scene, look_at((10, 10, 10), distance=70, size=32), "box")
    assert dp.stats["layers"] == 2  # enter, leave


def test_mip(glctx):
    scene = Scene([Leaf(volume=blob_volume(), transfer_function=TransferFunction.preset("mip_ramp")),
                   Leaf(volume=ramp_volume(), transfer_function=TransferFunction.preset("mip_ramp"),
                        world_from_object=transform.translation((-10, -10, -10)))])
    assert_same_image(scene, look_at((0, 0, 0), distance=120, size=32), "mip", mode="mip")


# --- the cases of the brief ---------------------------------------------------------------------


def test_overlapping_volumes_with_transforms(glctx):
    a = Leaf(volume=ramp_volume(16, spacing=(0.8, 1.2, 1.0)), transfer_function=warm_tf(100, 0.1),
             world_from_object=transform.euler_xyz((20, 35, -15)), name="rotated")
    b = Leaf(volume=blob_volume(20), transfer_function=cool_tf(200, 0.2),
             world_from_object=transform.translation((-4, 2, 3)) @ transform.scaling(0.7), name="scaled")
    c = Leaf(volume=ramp_volume(12), transfer_function=cool_tf(80, 0.08),
             world_from_object=transform.translation((6, -3, 0)) @ transform.rotation((1, 1, 0), 70), name="tilted")
    assert_same_image(Scene([a, b, c]), look_at((4, 4, 4), distance=80, size=40), "overlapping-volumes")


@pytest.mark.parametrize("op", [Difference, Intersection], ids=["difference", "intersection"])
def test_csg_of_a_volume_and_meshes(glctx, op):
    vol = Leaf(volume=blob_volume(24), transfer_function=cool_tf(200, 0.3), name="blob")
    ball = Leaf(material=Material((1, 0.3, 0.2), 0.02, Surface((1, 0.8, 0.6), 0.4)), boundary=Mesh.sphere(12, (8, 8, 8)), name="ball")
    box = Leaf(material=Material(surface=Surface((0.6, 0.8, 1), 0.3)), boundary=Mesh.box((10, 10, 10), (40, 40, 40)), name="box")
    scene = Scene([op(vol, ball, box)], lights=[Light("headlight")])
    assert_same_image(scene, look_at((18, 18, 18), distance=90, size=40), f"csg-{op.__name__}")


def test_translucent_torus(glctx):
    """A concave mesh: central rays cross it four times (two entries, two exits)."""
    torus = Leaf(material=Material((0.2, 1.0, 0.4), 0.05, Surface((0.8, 1, 0.8), 0.3)), boundary=Mesh.torus(14, 5, 40), name="torus")
    scene = Scene([torus], lights=[Light("headlight"), Light("point", position=(40, -40, 40), intensity=0.5)])
    _, dp = assert_same_image(scene, look_at((0, 0, 0), distance=80, direction=(1, 0.2, -0.1), size=40), "torus")
    assert dp.stats["layers"] == 4


def test_camera_inside_a_volume(glctx):
    scene = Scene([Leaf(volume=ramp_volume(24), transfer_function=warm_tf(150, 0.05))])
    cam = Camera(eye=(11.5, 12, 10), target=(11.5, 30, 12), up=(0, 0, 1), fov_y=70, width=24, height=24)
    _, dp = assert_same_image(scene, cam, "inside-volume")
    assert dp.image[..., 3].min() > 0.05  # every ray starts inside: counted by the count pass


def test_camera_inside_a_material_box(glctx):
    scene = material_box_scene(0.05)
    cam = Camera(eye=(10, 10, 10), target=(10, 30, 10), up=(0, 0, 1), fov_y=60, width=16, height=16)
    _, dp = assert_same_image(scene, cam, "inside-box")
    assert dp.image[8, 8, 3] == pytest.approx(1 - np.exp(-0.5), abs=0.02)
    assert dp.stats["layers"] == 1  # only the exit


def test_camera_inside_a_concave_mesh_with_csg(glctx):
    inner = Leaf(material=Material((0.2, 0.6, 1), 0.03, Surface((1, 1, 1), 0.3)), boundary=Mesh.torus(20, 6, 48), name="torus")
    cut = Leaf(material=Material(), boundary=Mesh.box((-30, -30, -2), (30, 30, 30)), name="cut")
    cam = Camera(eye=(20, 0, -1), target=(0, 20, -1), up=(0, 0, 1), fov_y=80, width=24, height=24)
    assert_same_image(Scene([Difference(inner, cut)]), cam, "inside-torus")


def _two_copies(op):
    box = Mesh.box((0, 0, 0), (10, 10, 10))
    a = Leaf(material=Material((1, 0.5, 0), 0.1, Surface((1, 1, 1), 0.5)), boundary=box, name="A")
    b = Leaf(material=Material((1, 0.5, 0), 0.0, Surface((1, 1, 1), 0.5)), boundary=box, name="A'")
    single = Scene([Leaf(material=Material((1, 0.5, 0), 0.1, Surface((1, 1, 1), 0.5)), boundary=box)])
    return Scene([op(a, b)]), single


COINCIDENT_CAM = look_at((5, 5, 5), distance=50, size=32)


def test_a_minus_a_is_empty(glctx):
    scene, _ = _two_copies(Difference)
    _, dp = assert_same_image(scene, COINCIDENT_CAM, "a-minus-a")
    assert np.abs(dp.image).max() == 0.0
    assert dp.stats["layers"] == 2  # both coincident faces consumed in one layer, twice


def test_a_union_a_equals_a(glctx):
    scene, single = _two_copies(Union)
    _, dp = assert_same_image(scene, COINCIDENT_CAM, "a-union-a")
    alone = DepthPeelingRenderer(single).render(COINCIDENT_CAM)
    compare(dp.image, alone.image, Tolerance(1e-6, 1e-7), "depthpeel-a-union-a-vs-a")
    assert dp.image[..., 3].max() > 0.5


def test_more_coincident_faces_than_a_group_record_holds_grow_it_and_repeat_the_frame(glctx):
    """Nine copies of one box: nine coincident fragments per face outgrow the first frame's group
    records (8); the frame is repeated with records of 16, and no group is split."""
    # One copy with the interior, eight pure regions (contents of overlapping leaves add): A u ... u A = A.
    single = Scene(box_copies(1, 0.01))
    fl, dp = both(Scene([Union(*box_copies(1, 0.01), *box_copies(8))]), COINCIDENT_CAM)
    s = dp.stats
    assert s["group_regrows"] == 1 and s["group_capacity"] == 16 and s["largest_group"] == 9
    assert s["group_overflow_pixels"] == 0 and any("group records grown to 16, frame repeated" in line for line in dp.log)
    compare(dp.image, fl.image, PEEL_TOLERANCE, "depthpeel-nine-copies")
    compare(dp.image, DepthPeelingRenderer(single).render(COINCIDENT_CAM).image, Tolerance(1e-6, 1e-7), "nine-copies-vs-one")


def test_a_minus_eight_copies_of_a_is_empty(glctx):
    a, *copies = box_copies(9, 0.1)
    fl, dp = both(Scene([Difference(a, *copies)]), COINCIDENT_CAM)
    assert np.abs(dp.image).max() == 0.0 and np.abs(fl.image).max() == 0.0
    assert dp.stats["largest_group"] == 9


def test_coincident_faces_group_from_the_first_fragment(glctx):
    """Two groups in both renderers (tests/test_engine.py has the scene against the reference)."""
    scene, cam = staggered_faces_scene()
    _, dp = assert_same_image(scene, cam, "grouped-from-the-first-fragment")
    np.testing.assert_allclose(dp.image[..., 3], 0.75, atol=1e-6)


def test_eye_on_a_face_starts_behind_it(glctx):
    scene = material_box_scene(0.05, surface=Surface((1, 1, 1), 0.5))
    for offset in (0.0, 1e-5):
        for target, up in (((10, 20, 10), (0, 0, 1)), ((10, -offset, 30), (0, 1, 0))):
            cam = Camera(eye=(10, -offset, 10), target=target, up=up, fov_y=50, width=16, height=16)
            assert_same_image(scene, cam, f"eye-on-face-{offset:g}")


# --- layer cap, early termination, empty views ------------------------------------------------


def slabs_scene(count=20, sigma=0.02):
    """Translucent slabs in a row: every central ray crosses 2 * count fragments."""
    return Scene([Leaf(material=Material((0.2 + 0.8 * (i % 3 == 0), 0.5, 1.0 - 0.8 * (i % 2)), sigma, Surface((1, 1, 1), 0.05)),
                       boundary=Mesh.box((-10, 3 * i, -10), (10, 3 * i + 2, 10)), name=f"slab{i}") for i in range(count)])


SLAB_CAM = Camera(eye=(0, -30, 0), target=(0, 0, 0), up=(0, 0, 1), fov_y=30, width=24, height=24)


def test_depth_within_the_cap_matches_and_counts_layers(glctx):
    _, dp = assert_same_image(slabs_scene(20), SLAB_CAM, "slabs", early_termination=1.0)
    assert dp.stats["layers"] == 40 and dp.stats["peel_passes"] == 40


def test_depth_beyond_the_layer_cap_warns_and_counts_the_pixels(glctx):
    """40 layers against a cap of 16: a TruncatedImageWarning and the count of capped pixels (or,
    with truncation="error", a TruncatedImageError); the image is the front part of the ray, off
    by at most the transmittance left behind layer 16."""
    fl, _ = both(slabs_scene(20), SLAB_CAM, early_termination=1.0)
    with pytest.warns(TruncatedImageWarning, match=r"layer cap reached: \d+ of 576 pixels .*max_layers"):
        capped = DepthPeelingRenderer(slabs_scene(20), glvol.RenderOptions(early_termination=1.0, max_layers=16)).render(SLAB_CAM)
    s = capped.stats
    assert s["layer_cap_reached"] and s["capped_pixels"] > 0 and s["peel_passes"] == 16 and s["layers"] == 16
    assert capped.truncated_pixels == s["capped_pixels"] and "max_layers" in capped.truncation and capped.log == []
    with pytest.raises(TruncatedImageError, match=r"layer cap reached.*truncation='error'"):
        DepthPeelingRenderer(slabs_scene(20), glvol.RenderOptions(max_layers=16, truncation="error")).render(SLAB_CAM)
    err = np.abs(capped.image - fl.image).max(axis=-1)
    bound = 1.0 - capped.image[..., 3]
    assert err.max() > 0.01 and np.all(err <= bound + 1e-4), (err.max(), bound.min())


def test_early_termination_ends_rays_and_layers(glctx):
    scene = slabs_scene(20, sigma=0.5)
    fl, dp = assert_same_image(scene, SLAB_CAM, "slabs-opaque")
    assert dp.image[12, 12, 3] >= 0.99
    assert dp.stats["layers"] < 40  # terminated rays are not peeled further


def test_nothing_in_view(glctx):
    scene = material_box_scene(0.05)
    cam = Camera(eye=(10, 10, -50), target=(10, 10, -100), up=(0, 1, 0), fov_y=30, width=16, height=16)
    dp = DepthPeelingRenderer(scene).render(cam)
    assert np.abs(dp.image).max() == 0.0
    assert dp.stats["fragments"] == 0 and dp.stats["layers"] == 0 and dp.stats["peel_passes"] == 0


def test_frames_are_repeatable(glctx):
    """The per-pixel state is reset between frames and between viewport sizes."""
    scene = multi_volume_csg_scene()
    r = DepthPeelingRenderer(scene)
    try:
        first = r.render(look_at((12, 12, 10), size=24)).image
        r.render(look_at((12, 12, 10), size=16))
        again = r.render(look_at((12, 12, 10), size=24)).image
    finally:
        r.release()
    assert np.array_equal(first, again)


# --- shaders and records ----------------------------------------------------------------------


def test_peel_state_header_has_a_guard_and_compiles_on_its_own(glctx, tmp_path):
    code = [line for line in (GLSL_ROOT / "depthpeel/peel_state.glsl").read_text().splitlines()
            if line.strip() and not line.startswith("//")]
    assert code[0] == "#ifndef GLVOL_PEEL_STATE_GLSL" and code[1] == "#define GLVOL_PEEL_STATE_GLSL" and code[-1] == "#endif"
    root = tmp_path / "glsl"
    root.mkdir()
    (root / "entry.comp").write_text('#version 430\nlayout(local_size_x = 1) in;\n#include "depthpeel/peel_state.glsl"\nvoid main() {}\n')
    (root / "depthpeel").symlink_to(GLSL_ROOT / "depthpeel")
    glctx.ctx.compute_shader(assemble("entry.comp", {"NUM_LEAVES": 3, "PEEL_GROUP_CAPACITY": 8}, root=root).text).release()


def test_peel_ray_stride_follows_std430():
    assert [peel_ray_bytes(n) for n in (1, 4, 5, 8)] == [48, 48, 64, 64]


def test_layer_kernel_shares_the_walk_with_the_fragment_list_kernel(glctx):
    r = DepthPeelingRenderer(multi_volume_csg_scene())
    try:
        src = r.shader_source(look_at((0, 0, 0), size=8))
    finally:
        r.release()
    assert "void crossFragment(" in src and "void groupSurface(" in src and "void integrateSegment(" in src
    assert "MAX_FRAGMENTS" not in src  # no K cap in peeling
    assert "#define HAS_CSG 1" in src
    for entry in ("fraglist/raycast.comp", "depthpeel/layer.comp"):
        assert '#include "lib/segment_walk.glsl"' in (GLSL_ROOT / entry).read_text()


def test_cli_renders_with_the_depth_peeling_renderer(glctx, tmp_path, capsys):
    from pathlib import Path

    from cli.main import main

    scene_file = str(Path(__file__).resolve().parents[1] / "examples" / "csg_cut.toml")
    out = {name: tmp_path / f"{name}.exr" for name in ("fraglist", "depthpeel")}
    for name, path in out.items():
        assert main(["render", scene_file, "-o", str(path), "--width", "24", "--height", "16", "--renderer", name,
                     "--max-layers", "32"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"\d+ layers, \d+ samples", err) and "max depth" in err
    compare(read_exr(out["depthpeel"]), read_exr(out["fraglist"]), PEEL_TOLERANCE, "depthpeel-cli")


def test_a_viewport_beyond_the_storage_limit_raises(glctx, monkeypatch):
    monkeypatch.setattr(type(glctx), "max_ssbo_size", property(lambda self: 1 << 16))
    r = DepthPeelingRenderer(material_box_scene())
    with pytest.raises(glvol.DeviceLimitError, match=r"64x64 needs .* MiB for PeelRays.*lower the resolution"):
        r.render(look_at((10, 10, 10), size=64))
