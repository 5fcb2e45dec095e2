"""Shadow rays through the boundary meshes and CSG (shadow_geometry = "meshes"; glsl/lib/traced_shadow.glsl).

The GPU against the float64 reference that walks each shadow ray like a camera ray
(glvol.reference.lighting.traced_shadow_transmittance, render_l1_traced_reference), with the
tolerance of tests/test_lighting.py (L1_TOLERANCE: the same discretization on both sides;
float32, 16-bit voxels and the TF table remain). Measured on the cut-open blob: max 3.2e-4.
"""
from pathlib import Path

import numpy as np
import pytest

from glvol.errors import TruncatedImageWarning
from glvol.reference.lighting import (render_l1_reference, render_l1_traced_reference, render_l2_traced_reference,
                                      traced_shadow_transmittance)
from glvol.render.depthpeel import DepthPeelingRenderer
from glvol.render.fraglist import FragmentListRenderer
from glvol.render.options import RenderOptions
from glvol.render.records import specialization
from glvol.scene import Camera, Difference, Leaf, Light, Material, Mesh, Phong, Scene, Surface
from glvol.scene.io import load_scene_text

from glslpp import active_source
from imagecompare import Tolerance, compare
from scenes import blob_volume, cool_tf, look_at

L1_TOLERANCE = Tolerance(max_abs=0.01, rms=0.003, bad_fraction=0.005, bad_threshold=0.01)
CENTER = (17.25, 17.25, 17.25)  # centre of blob_volume() (24 voxels of 1.5 mm)
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
POINT_LIGHT = Light("point", position=(60.0, 20.0, 70.0), intensity=1.5)


def blob_leaf(**kw):
    return Leaf(volume=blob_volume(), transfer_function=cool_tf(alpha=0.6), name="blob", **kw)


def cut_open_scene(light=POINT_LIGHT) -> Scene:
    """The blob with the octant towards the light cut away (a cut-open CT): the cutter is a pure region."""
    cutter = Leaf(material=Material(), boundary=Mesh.box((17.25, -10.0, 17.25), (50.0, 50.0, 50.0)), name="cutter")
    return Scene([Difference(blob_leaf(), cutter)], lights=[light])


def camera(size=40):
    return look_at(CENTER, distance=100, size=size)


def render(scene, cam, renderer=FragmentListRenderer, **options):
    r = renderer(scene, RenderOptions(lighting="l1", **options))
    try:
        return r.render(cam)
    finally:
        r.release()


def test_traced_shadows_of_a_cut_open_volume_under_a_point_light_match_the_reference():
    scene, cam = cut_open_scene(), camera()
    image = render(scene, cam, shadow_geometry="meshes").image
    compare(image, render_l1_traced_reference(scene, cam), L1_TOLERANCE, "traced-shadows-cut-open-point")


def test_the_box_method_shadows_the_cut_away_part_and_misses_the_reference():
    """The documented limit of shadow_geometry = "boxes" that "meshes" lifts."""
    scene, cam = cut_open_scene(), camera()
    image = render(scene, cam, shadow_geometry="boxes").image
    assert np.abs(image - render_l1_traced_reference(scene, cam)).max() > 0.3


@pytest.mark.parametrize("light", [Light("directional", direction=(1.0, 0.3, -0.5)), Light("headlight")],
                         ids=["directional", "headlight"])
def test_traced_shadows_match_the_reference_under_other_lights(light):
    scene, cam = cut_open_scene(light), camera(32)
    compare(render(scene, cam, shadow_geometry="meshes").image, render_l1_traced_reference(scene, cam), L1_TOLERANCE,
            f"traced-shadows-cut-open-{light.kind}")


def test_traced_shadows_of_a_box_bounded_volume_are_the_box_methods():
    scene, cam = Scene([blob_leaf()], lights=[POINT_LIGHT]), camera(32)
    box_reference = render_l1_reference(scene, cam)
    assert np.abs(render_l1_traced_reference(scene, cam) - box_reference).max() < 1e-12
    compare(render(scene, cam, shadow_geometry="meshes").image, box_reference, L1_TOLERANCE, "traced-shadows-box")


def test_the_depth_peeling_renderer_casts_the_same_traced_shadows():
    scene, cam = cut_open_scene(), camera(24)
    peeled = render(scene, cam, renderer=DepthPeelingRenderer, shadow_geometry="meshes").image
    compare(peeled, render_l1_traced_reference(scene, cam), L1_TOLERANCE, "traced-shadows-depth-peeling")


def test_a_material_inside_a_cut_region_casts_no_traced_shadow():
    """An absorbing slab between the light and a point, cut through by a CSG hole: only the
    slab's remaining part shadows, by exp(-sigma_t x chord)."""
    slab = Leaf(material=Material(extinction=0.1), boundary=Mesh.box((-20, -20, 10), (20, 20, 15)), name="slab")
    hole = Leaf(material=Material(), boundary=Mesh.cylinder(5.0, 40.0), name="hole")
    scene = Scene([Difference(slab, hole)])
    points = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])  # below the hole, below the slab
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    T = traced_shadow_transmittance(scene, points, up, np.full(2, np.inf))
    assert T[0] == pytest.approx(1.0) and T[1] == pytest.approx(np.exp(-0.1 * 5.0))


def test_surfaces_receive_traced_shadows_through_the_csg_cut():
    """An opaque floor lit from above through an absorbing slab with a hole: the floor is lit fully
    under the hole and by exp(-sigma_t d) elsewhere; the box method shadows it everywhere."""
    diffuse_only = Phong(ambient=0.0, diffuse=1.0, specular=0.0)
    floor = Leaf(material=Material(surface=Surface((1.0, 1.0, 1.0), 1.0, diffuse_only)),
                 boundary=Mesh.box((-30, -30, -2), (30, 30, 0)), name="floor")
    slab = Leaf(material=Material(extinction=0.2, color=(0.0, 0.0, 0.0)), boundary=Mesh.box((-30, -30, 20), (30, 30, 25)),
                name="slab")
    hole = Leaf(material=Material(), boundary=Mesh.cylinder(8.0, 80.0), name="hole")
    scene = Scene([floor, Difference(slab, hole)], lights=[Light("directional", direction=(0.0, 0.0, -1.0))])
    cam = Camera(eye=(0.0, 0.0, 120.0), target=(0.0, 0.0, 0.0), up=(0, 1, 0), fov_y=20.0, width=25, height=25)
    traced = render(scene, cam, shadow_geometry="meshes").image
    boxes = render(scene, cam, shadow_geometry="boxes").image
    through_slab = np.exp(-0.2 * 5.0)  # light and camera ray cross the slab: colour scales by T twice
    centre, edge = traced[12, 12, 0], traced[12, 22, 0]  # under the hole; x = 17 mm, under the slab
    assert edge / centre == pytest.approx(through_slab * through_slab, rel=0.02)
    assert boxes[12, 12, 0] == pytest.approx(centre * through_slab, rel=0.02)


def test_scenes_without_mesh_shadows_compile_without_the_bvh():
    scene, cam = cut_open_scene(), camera(8)
    for options in (RenderOptions(lighting="l1"), RenderOptions(lighting="phong", shadow_geometry="meshes")):
        r = FragmentListRenderer(scene, options)
        try:
            assert "TRACED_SHADOWS" not in specialization(scene, r.gpu.order, r.gpu.csg, cam, options)
            assert r.gpu.bvh is None and "collectRayHits" not in active_source(r.shader_source(cam))
        finally:
            r.release()
    r = FragmentListRenderer(scene, RenderOptions(lighting="l1", shadow_geometry="meshes"))
    try:
        assert r.gpu.bvh is not None and "collectRayHits" in active_source(r.shader_source(cam))
    finally:
        r.release()


def test_a_shadow_ray_with_more_hits_than_kept_is_reported():
    shells = [Leaf(material=Material(), boundary=Mesh.sphere(30.0 + 2.0 * i, center=CENTER, subdivisions=1), name=f"shell{i}")
              for i in range(70)]  # a shadow ray from inside the blob leaves each shell once: 70 hits
    scene = Scene([blob_leaf(), *shells], lights=[POINT_LIGHT])
    with pytest.warns(TruncatedImageWarning, match="shadow ray with more than 64 boundary hits"):
        result = render(scene, camera(8), shadow_geometry="meshes", max_fragments=256)
    assert result.truncated_pixels > 0


def test_shadow_geometry_is_a_scene_file_key():
    text = open(EXAMPLES / "csg_cut.toml").read().replace("[render]\n", '[render]\nshadow_geometry = "meshes"\n', 1)
    assert load_scene_text(text, base_dir=EXAMPLES).render_setup().options.shadow_geometry == "meshes"


def test_a_pixel_list_render_with_traced_shadows_equals_the_full_frame_there():
    """The adaptive sampler and glvol orbit trace pixel lists: traced shadows work there as in a frame."""
    from glvol.render.fraglist import pixels_from_image_coordinates

    scene, cam = cut_open_scene(), camera(24)
    r = FragmentListRenderer(scene, RenderOptions(lighting="l1", shadow_geometry="meshes"))
    try:
        full = r.render(cam).image
        rows, cols = np.nonzero(np.add.outer(np.arange(24), np.arange(24)) % 3 == 0)
        sparse = r.render(cam, pixels_from_image_coordinates(rows, cols, cam.height)).image
    finally:
        r.release()
    assert np.array_equal(sparse[rows, cols], full[rows, cols])
    assert full[rows, cols, 3].max() > 0.1  # the traced pixels do show the volume


def test_traced_shadows_through_coincident_faces_match_the_reference():
    """A cutter sharing three faces with the volume's box (A - B with coincident faces): the shadow
    rays cross both faces as one group, as the camera rays do."""
    lo, hi = -0.75, 35.25  # the blob's box of whole voxels
    cutter = Leaf(material=Material(), boundary=Mesh.box((17.25, lo, 17.25), (hi, hi, hi)), name="cutter")
    scene = Scene([Difference(blob_leaf(), cutter)], lights=[POINT_LIGHT])
    cam = camera(32)
    compare(render(scene, cam, shadow_geometry="meshes").image, render_l1_traced_reference(scene, cam), L1_TOLERANCE,
            "traced-shadows-coincident-faces")


def test_l2_scattering_uses_the_traced_shadows_too():
    scene, cam = cut_open_scene(), camera(32)
    r = FragmentListRenderer(scene, RenderOptions(lighting="l2", shadow_geometry="meshes"))
    try:
        image = r.render(cam).image
    finally:
        r.release()
    compare(image, render_l2_traced_reference(scene, cam), L1_TOLERANCE, "traced-shadows-l2")
