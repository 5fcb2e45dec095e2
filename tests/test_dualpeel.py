"""Dual depth peeling (Bavoil & Myers 2008) against the fragment lists and single peeling.

The dual renderer rasterizes the same triangles with the same vertex shader, keys depth by the
same float bits, groups coincident fragments by the same rule and runs the same segment and
group-crossing GLSL front to back (glvol/render/dualpeel.py), so its images agree with both
other renderers to float rounding: PEEL_TOLERANCE of tests/test_depthpeel.py (on Mesa llvmpipe
they are bit-identical); against the stored goldens it holds the golden tolerance.
"""
import numpy as np
import pytest

import glvol
from glvol.bench import scenes as bench_scenes
from glvol.errors import TruncatedImageError, TruncatedImageWarning
from glvol.gl.shader import GLSL_ROOT
from glvol.imageio import read_exr
from glvol.render.depthpeel import DepthPeelingRenderer
from glvol.render.dualpeel import DualDepthPeelingRenderer, dual_back_bytes, dual_passes
from glvol.scene import Camera, Difference, Leaf, Material, Mesh, Scene, Surface, TransferFunction, Union, transform

from imagecompare import Tolerance, check_golden, compare
from scenes import (blob_volume, box_copies, look_at, material_box_scene, multi_volume_csg_scene, ramp_volume,
                    shaded_scene, staggered_faces_scene, warm_tf)
from test_cli import ROOT
from test_depthpeel import COINCIDENT_CAM, PEEL_TOLERANCE, SLAB_CAM, _two_copies, slabs_scene
from test_golden import EIGHT_VOLUMES, GOLDEN_TOLERANCE


def three(scene, camera, **options):
    """(fragment-list, single-peeling, dual-peeling) results for one scene, camera and options."""
    opts = glvol.RenderOptions(**options)
    results = []
    for cls in (glvol.FragmentListRenderer, DepthPeelingRenderer, DualDepthPeelingRenderer):
        r = cls(scene, opts)
        try:
            results.append(r.render(camera))
        finally:
            r.release()
    return results


def assert_same_image(scene, camera, name, **options):
    """The dual image equals the fragment-list and single-peeling images; same fragments, samples, layers."""
    fl, dp, dual = three(scene, camera, **options)
    for other, label in ((fl, "fraglist"), (dp, "depthpeel")):
        c = compare(dual.image, other.image, PEEL_TOLERANCE, f"dualpeel-{name}-vs-{label}")
        print(f"{name} vs {label}: max_abs {c.max_abs:.3g} rms {c.rms:.3g}")
    assert dual.stats["fragments"] == fl.stats["fragments"]
    assert dual.stats["samples"] == fl.stats["samples"]
    assert dual.stats["fragments_crossed"] == dp.stats["fragments_crossed"]
    # Groups crossed at the deepest pixel; single peeling also counts a layer whose segment ended the ray.
    assert dual.stats["layers"] <= dp.stats["layers"]
    assert not dual.stats["layer_cap_reached"] and all(line.endswith("frame repeated") for line in dual.log)
    return fl, dp, dual


# --- the scenes of tests/test_depthpeel.py ---------------------------------------------------


def test_multi_volume_csg_scene_in_half_the_passes(glctx):
    _, dp, dual = assert_same_image(multi_volume_csg_scene(), look_at((12, 12, 10), size=48), "multi-volume-csg")
    assert dual.stats["layers"] == dp.stats["layers"] == dp.stats["peel_passes"] == 12
    assert dual.stats["peel_passes"] == 6


def test_gradient_shading(glctx):
    assert_same_image(shaded_scene(), look_at((0, 0, 0), distance=110, size=40), "shaded")


def test_mip(glctx):
    scene = Scene([Leaf(volume=blob_volume(), transfer_function=TransferFunction.preset("mip_ramp")),
                   Leaf(volume=ramp_volume(), transfer_function=TransferFunction.preset("mip_ramp"),
                        world_from_object=transform.translation((-10, -10, -10)))])
    assert_same_image(scene, look_at((0, 0, 0), distance=120, size=32), "mip", mode="mip")


def test_translucent_torus_walks_four_layers_in_two_passes(glctx):
    torus = Leaf(material=Material((0.2, 1.0, 0.4), 0.05, Surface((0.8, 1, 0.8), 0.3)), boundary=Mesh.torus(14, 5, 40))
    _, _, dual = assert_same_image(Scene([torus]), look_at((0, 0, 0), distance=80, direction=(1, 0.2, -0.1), size=40),
                                   "torus")
    assert dual.stats["layers"] == 4 and dual.stats["peel_passes"] == 2


def test_slabs_forty_layers_in_twenty_passes(glctx):
    _, dp, dual = assert_same_image(slabs_scene(20), SLAB_CAM, "slabs", early_termination=1.0)
    assert dp.stats["peel_passes"] == dual.stats["layers"] == 40 and dual.stats["peel_passes"] == 20
    assert dual.stats["fragments_crossed"] == dual.stats["fragments"]
    assert dual.stats["largest_back"] == 20 and dual.stats["back_capacity"] == 32  # one stack regrowth
    assert dual.stats["back_regrows"] == 1 and any("back stacks grown to 32, frame repeated" in line for line in dual.log)


def test_early_termination_ends_rays(glctx):
    _, _, dual = assert_same_image(slabs_scene(20, sigma=0.5), SLAB_CAM, "slabs-opaque")
    assert dual.image[12, 12, 3] >= 0.99


# --- coincident faces and CSG ----------------------------------------------------------------


def test_a_minus_a_is_empty(glctx):
    scene, _ = _two_copies(Difference)
    _, _, dual = assert_same_image(scene, COINCIDENT_CAM, "a-minus-a")
    assert np.abs(dual.image).max() == 0.0
    assert dual.stats["peel_passes"] == 1  # both coincident faces: the front group and the back chunk of one pass


def test_a_union_a_equals_a(glctx):
    scene, single = _two_copies(Union)
    _, _, dual = assert_same_image(scene, COINCIDENT_CAM, "a-union-a")
    alone = DualDepthPeelingRenderer(single).render(COINCIDENT_CAM)
    compare(dual.image, alone.image, Tolerance(1e-6, 1e-7), "dualpeel-a-union-a-vs-a")
    assert dual.image[..., 3].max() > 0.5


def test_nine_coincident_faces_grow_the_group_records_and_stay_one_group(glctx):
    fl, _, dual = three(Scene([Union(*box_copies(1, 0.01), *box_copies(8))]), COINCIDENT_CAM)
    assert dual.stats["largest_group"] == 9 and dual.stats["group_capacity"] == 16 and dual.stats["group_regrows"] == 1
    compare(dual.image, fl.image, PEEL_TOLERANCE, "dualpeel-nine-copies")


def test_groups_form_from_their_first_fragment_across_front_and_back(glctx):
    """Staggered coincident faces: a group that a back chunk cut in two is walked whole."""
    scene, cam = staggered_faces_scene()
    _, _, dual = assert_same_image(scene, cam, "grouped-from-the-first-fragment")
    np.testing.assert_allclose(dual.image[..., 3], 0.75, atol=1e-6)


def test_csg_difference_with_a_concave_mesh_seen_from_inside(glctx):
    inner = Leaf(material=Material((0.2, 0.6, 1), 0.03, Surface((1, 1, 1), 0.3)), boundary=Mesh.torus(20, 6, 48))
    cut = Leaf(material=Material(), boundary=Mesh.box((-30, -30, -2), (30, 30, 30)))
    cam = Camera(eye=(20, 0, -1), target=(0, 20, -1), up=(0, 0, 1), fov_y=80, width=24, height=24)
    assert_same_image(Scene([Difference(inner, cut)]), cam, "inside-torus")


# --- degenerate cases -------------------------------------------------------------------------


def test_camera_inside_a_volume(glctx):
    scene = Scene([Leaf(volume=ramp_volume(24), transfer_function=warm_tf(150, 0.05))])
    cam = Camera(eye=(11.5, 12, 10), target=(11.5, 30, 12), up=(0, 0, 1), fov_y=70, width=24, height=24)
    _, _, dual = assert_same_image(scene, cam, "inside-volume")
    assert dual.image[..., 3].min() > 0.05 and dual.stats["layers"] == 1


def test_empty_scene_view_draws_nothing_in_no_pass(glctx):
    cam = Camera(eye=(10, 10, -50), target=(10, 10, -100), up=(0, 1, 0), fov_y=30, width=16, height=16)
    dual = DualDepthPeelingRenderer(material_box_scene(0.05)).render(cam)
    assert np.abs(dual.image).max() == 0.0
    assert dual.stats["fragments"] == 0 and dual.stats["peel_passes"] == 0 and dual.truncated_pixels == 0


# --- the layer cap ----------------------------------------------------------------------------


def test_layer_cap_warns_counts_the_pixels_and_keeps_the_front_part(glctx):
    """40 layers against a cap of 16 (8 dual passes): the front part of each capped ray, off by at
    most the transmittance left; the warning names max_layers."""
    fl = glvol.FragmentListRenderer(slabs_scene(20), glvol.RenderOptions(early_termination=1.0)).render(SLAB_CAM)
    with pytest.warns(TruncatedImageWarning, match=r"layer cap reached: \d+ of 576 pixels .*max_layers"):
        capped = DualDepthPeelingRenderer(slabs_scene(20), glvol.RenderOptions(early_termination=1.0,
                                                                               max_layers=16)).render(SLAB_CAM)
    s = capped.stats
    assert s["layer_cap_reached"] and s["capped_pixels"] > 0 and s["peel_passes"] == dual_passes(16) == 8
    assert capped.truncated_pixels == s["capped_pixels"]
    err = np.abs(capped.image - fl.image).max(axis=-1)
    assert err.max() > 0.01 and np.all(err <= 1.0 - capped.image[..., 3] + 1e-4)


def test_layer_cap_with_truncation_error_raises(glctx):
    with pytest.raises(TruncatedImageError, match=r"layer cap reached.*truncation='error'"):
        DualDepthPeelingRenderer(slabs_scene(20), glvol.RenderOptions(max_layers=16, truncation="error")).render(SLAB_CAM)


# --- goldens, API, CLI, records ---------------------------------------------------------------


@pytest.mark.parametrize("name, scene, camera", [
    ("multi_volume_csg", multi_volume_csg_scene, lambda: look_at((12, 12, 10), size=48)),
    ("gradient_shading", shaded_scene, lambda: look_at((23, 23, 23), distance=110, size=48)),
], ids=["multi_volume_csg", "gradient_shading"])
def test_golden_images_through_the_render_function(glctx, name, scene, camera):
    image = glvol.render(scene(), camera(), renderer="dualpeel")
    check_golden(image, name, GOLDEN_TOLERANCE, False, checked_against="", driver=glctx.info["renderer"])  # never written here


@pytest.mark.slow
def test_golden_eight_volumes_through_the_cli(glctx, tmp_path):
    from cli.main import main

    out = tmp_path / "eight.exr"
    assert main(["render", str(EIGHT_VOLUMES), "-o", str(out), "--width", "64", "--height", "64", "--renderer", "dualpeel"]) == 0
    check_golden(read_exr(out), "eight_volumes", GOLDEN_TOLERANCE, False, checked_against="", driver=glctx.info["renderer"])


def test_render_refuses_an_unknown_renderer():
    with pytest.raises(glvol.ValidationError, match="renderer must be one of fraglist, depthpeel, dualpeel"):
        glvol.render(material_box_scene(), renderer="dual")


def test_cli_renders_with_the_dual_peeling_renderer(glctx, tmp_path, capsys):
    from cli.main import main

    scene_file = str(ROOT / "examples" / "csg_cut.toml")
    out = {name: tmp_path / f"{name}.exr" for name in ("fraglist", "dualpeel")}
    for name, path in out.items():
        assert main(["render", scene_file, "-o", str(path), "--width", "24", "--height", "16", "--renderer", name]) == 0
    assert "layers" in capsys.readouterr().err
    compare(read_exr(out["dualpeel"]), read_exr(out["fraglist"]), PEEL_TOLERANCE, "dualpeel-cli")


def test_back_stack_record_is_a_count_and_three_words_per_fragment():
    assert [dual_back_bytes(n) for n in (1, 16, 32)] == [16, 196, 388]


def test_dual_kernels_share_the_walk_and_peel_state(glctx):
    r = DualDepthPeelingRenderer(multi_volume_csg_scene())
    try:
        src = r.shader_source(look_at((0, 0, 0), size=8))
    finally:
        r.release()
    assert "void crossFragment(" in src and "void groupSurface(" in src and "void integrateSegment(" in src
    assert "struct PeelRay" in src and "struct DualBack" in src
    assert '#include "lib/segment_walk.glsl"' in (GLSL_ROOT / "depthpeel/dual_layer.comp").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("name", list(bench_scenes.CONTENT))
def test_dual_peeling_equals_fragment_lists_on_every_benchmark_scene(glctx, name):
    """The stronger baseline of ``glvol bench multivolume`` draws the same image (tiny sizes, two views)."""
    from glvol.bench import multivolume as mv

    scene = bench_scenes.build(name, 16).scene
    cameras = bench_scenes.orbit_cameras(scene, 32, 2)
    options = mv.complete_options(scene, cameras, glvol.RenderOptions(), glctx)
    for camera in cameras:
        fl = glvol.FragmentListRenderer(scene, options, glctx)
        dual = DualDepthPeelingRenderer(scene, options, glctx)
        try:
            a, b = fl.render(camera).image, dual.render(camera).image
        finally:
            fl.release()
            dual.release()
        assert a[..., 3].max() > 0.05, "the view shows the scene"
        compare(b, a, PEEL_TOLERANCE, f"dualpeel-bench-{name}")
