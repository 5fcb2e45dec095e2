"""The volume atlas (thesis 3.2.5): shelf packing, duplicated borders, downsampling when the
device's 3D texture is too small (with a warning in the render log), refusal when exact."""
import numpy as np
import pytest

import glvol
from glvol.errors import DeviceLimitError
from glvol.gl.context import GLContext
from glvol.reference import render_reference
from glvol.render.atlas import BORDER, VolumeAtlas, downsample_volume, pack_shelves
from glvol.scene import Leaf, Light, Material, Mesh, Phong, Scene, TransferFunction, Volume, transform

from imagecompare import Tolerance, compare
from scenes import blob_volume, look_at, ramp_volume, warm_tf
from test_engine import REFERENCE_TOLERANCE


def boxes_overlap(o1, s1, o2, s2) -> bool:
    return bool(np.all(o1 < o2 + s2) and np.all(o2 < o1 + s1))


def test_shelf_packing_places_every_slot_inside_the_limit_without_overlap():
    rng = np.random.default_rng(3)
    sizes = rng.integers(3, 40, size=(30, 3))
    origins, extent = pack_shelves(sizes, 96)
    assert np.all(origins >= 0) and np.all(origins + sizes <= extent) and np.all(extent <= 96)
    for i in range(len(sizes)):
        for j in range(i):
            assert not boxes_overlap(origins[i], sizes[i], origins[j], sizes[j]), (i, j)


def test_packing_that_cannot_fit_names_the_limit():
    with pytest.raises(DeviceLimitError, match="do not fit one 32\\^3 atlas"):
        pack_shelves([(30, 30, 30)] * 2, 32)
    with pytest.raises(DeviceLimitError, match="exceeds the device 3D texture size 16"):
        pack_shelves([(17, 4, 4)], 16)


def test_downsampling_averages_blocks_and_keeps_the_box_in_place():
    v = ramp_volume(16)  # shape (16, 20, 12)
    d = downsample_volume(v, 2)
    assert d.shape == (8, 10, 6)
    assert d.data[1, 2, 3] == pytest.approx(v.data[2:4, 4:6, 6:8].mean())
    # The box of whole voxels (voxel centres +- 0.5) covers the same world region.
    corner = lambda vol, p: (vol.object_from_voxel @ np.array([*p, 1.0]))[:3]
    assert np.allclose(corner(d, (-0.5, -0.5, -0.5)), corner(v, (-0.5, -0.5, -0.5)))
    assert np.allclose(corner(d, np.array(d.shape) - 0.5), corner(v, np.array(v.shape) - 0.5))


def test_slots_hold_the_data_with_a_duplicated_border(glctx):
    a, b = ramp_volume(8), blob_volume(10)
    atlas = VolumeAtlas.build(glctx.ctx, [a, b, a], max_size=64)  # a twice: one slot (instancing)
    try:
        assert len(atlas.slots) == 2
        texels = np.frombuffer(atlas.texture.read(), np.uint16).reshape(atlas.size[::-1]).transpose(2, 1, 0)
        for vol in (a, b):
            o = np.asarray(atlas.slots[id(vol)].origin)
            n = np.asarray(vol.shape)
            slot = texels[o[0]:o[0] + n[0] + 2 * BORDER, o[1]:o[1] + n[1] + 2 * BORDER, o[2]:o[2] + n[2] + 2 * BORDER]
            expected = np.round(np.pad(vol.normalized(), BORDER, mode="edge") * 65535.0)
            assert np.array_equal(slot, expected)
    finally:
        atlas.release()


def test_a_volume_larger_than_the_device_is_downsampled_with_a_warning(glctx, monkeypatch):
    monkeypatch.setattr(GLContext, "max_3d_texture_size", property(lambda self: 24))
    volume = Volume(blob_volume(40).data, spacing=1.0, name="big blob")
    # Opacity per mm of the original voxel edge: the device's downsampling must not change it.
    tf = TransferFunction(warm_tf(200, 0.1).points, unit_distance=1.0)
    scene = Scene([Leaf(volume=volume, transfer_function=tf)])
    camera = look_at((20, 20, 20), distance=100, size=32)
    with pytest.warns(UserWarning, match="downsampled by 2"):
        renderer = glvol.FragmentListRenderer(scene)
    result = renderer.render(camera)
    renderer.release()
    assert any("'big blob' (40, 40, 40) exceeds the device 3D texture size 24" in line for line in result.log)
    # What was rendered is exactly the downsampled volume.
    stored = Scene([Leaf(volume=downsample_volume(volume, 2), transfer_function=tf)])
    compare(result.image, render_reference(stored, camera), REFERENCE_TOLERANCE, "downsampled")


def test_exact_volumes_refuses_to_downsample(glctx, monkeypatch):
    monkeypatch.setattr(GLContext, "max_3d_texture_size", property(lambda self: 24))
    scene = Scene([Leaf(volume=blob_volume(40), transfer_function=warm_tf())])
    with pytest.raises(DeviceLimitError, match="would need downsampling by 2 \\(exact rendering asked\\)"):
        glvol.FragmentListRenderer(scene, glvol.RenderOptions(exact_volumes=True))


# --- samples beyond the volume's box ------------------------------------------------------------


def _leaf_with_a_boundary_past_its_box(**kw):
    """A ramp whose boundary reaches 6 voxels past its box on every side: samples there must read
    the edge voxel (clamp to edge, docs/rendering-model.md), not the atlas texels next to the slot."""
    volume = ramp_volume(16)
    lo, hi = volume.box_corners_voxel()
    tf = TransferFunction([[0, 1, 1, 1, 0.05], [80, 1, 0.6, 0.3, 0.3]], name="dense")
    return Leaf(volume=volume, transfer_function=tf, boundary=Mesh.box(lo - 6, hi + 6), name="ramp", **kw)


FAR_TRANSPARENT = dict(volume=Volume(np.full((8, 8, 8), 255, np.uint8), spacing=1.0, name="far"),
                       transfer_function=TransferFunction([[0, 1, 1, 1, 0], [255, 1, 1, 1, 0]], name="clear"),
                       world_from_object=transform.translation((500, 0, 0)), name="far")


@pytest.mark.parametrize("mode, gradients", [("composite", "central"), ("composite", "precomputed"), ("mip", "central")])
def test_a_boundary_past_the_volume_box_reads_the_edge_voxel_whatever_shares_the_atlas(glctx, mode, gradients):
    """A transparent second volume far out of view gets the atlas slot next to the ramp's: the
    image must not change (a third of the pixels changed by up to 0.99 when samples beyond the
    box read past the slot's one-voxel border)."""
    shading = {"shading": Phong(0.2, 0.7, 0.4, 20)} if gradients == "precomputed" else {}
    leaf = _leaf_with_a_boundary_past_its_box(**shading)
    camera = look_at((8, 10, 6), distance=80, size=48)
    options = dict(mode=mode, gradients=gradients)
    alone = glvol.render(Scene([leaf]), camera, **options)
    shared = glvol.render(Scene([leaf, Leaf(**FAR_TRANSPARENT)]), camera, **options)
    compare(shared, alone, Tolerance(1e-5, 1e-6), f"edge-clamp-{mode}-{gradients}")
    if gradients == "central":
        compare(shared, render_reference(Scene([leaf]), camera, mode=mode), REFERENCE_TOLERANCE, f"edge-clamp-{mode}-reference")


# --- GPU memory: estimated before the upload, checked against the device ---------------------------


def test_a_scene_above_the_device_memory_is_refused_with_the_estimate_and_the_limit(glctx, monkeypatch):
    monkeypatch.setattr(GLContext, "memory_bytes", property(lambda self: 4 << 20))  # a 4 MiB device
    scene = Scene([Leaf(volume=Volume(np.zeros((126, 126, 126), np.uint8), name="ct"), transfer_function=warm_tf())])
    # 128^3 texels of 2 bytes = 4 MiB of atlas, the 16 MiB first fragment pool on top.
    with pytest.raises(DeviceLimitError, match=r"scene 'scene' does not fit: an estimated 2\d\.\d MiB of GPU memory "
                                               r"\(fragment pool \(first frame\) 16\.0 MiB, volume atlas 4\.0 MiB.*\) "
                                               r"against the 4\.0 MiB the device has"):
        glvol.FragmentListRenderer(scene)


def test_brick_tables_above_the_storage_block_limit_are_refused_before_the_upload(glctx, monkeypatch):
    monkeypatch.setattr(GLContext, "max_ssbo_size", property(lambda self: 1 << 20))
    scene = Scene([Leaf(volume=blob_volume(40), transfer_function=warm_tf(), name="blob")])
    # 20^3 bricks of 2^3 voxels: room for 3 quads of 96 bytes per cell of the 21^3 grid, 2.5 MiB.
    with pytest.raises(DeviceLimitError, match=r"boundary vertices of 'blob' needs 2\.5 MiB, above the device's "
                                               r"storage-block limit of 1\.0 MiB"):
        glvol.FragmentListRenderer(scene, glvol.RenderOptions(empty_space_skipping=True, brick_size=2))


def test_the_memory_estimate_is_what_the_scene_allocates(glctx):
    from glvol.render.gpu_scene import GpuScene

    scene = Scene([Leaf(volume=ramp_volume(20), transfer_function=warm_tf(), shading=Phong(), name="a"),
                   Leaf(volume=blob_volume(24), transfer_function=warm_tf(), name="b"),
                   Leaf(material=Material((1, 1, 1), 0.1), boundary=Mesh.sphere(4), name="c")], lights=[Light("headlight")])
    options = glvol.RenderOptions(gradients="precomputed")
    built = GpuScene.build(glctx, scene, options)
    try:
        estimate = GpuScene.estimate_memory(scene, options, glctx.max_3d_texture_size).parts
        allocated = built.memory_bytes()
        assert estimate["volume atlas"] == allocated["atlas"] and estimate["gradient atlas"] == allocated["gradient_atlas"]
        assert estimate["transfer-function table"] == allocated["transfer_table"] and estimate["meshes"] == allocated["meshes"]
    finally:
        built.release()


def test_an_allocation_the_driver_cannot_make_is_a_device_limit_error():
    """moderngl leaves GL_OUT_OF_MEMORY in glGetError and returns an empty object (the 1024^3 CT
    then drew black, or failed later with an unrelated traceback)."""
    from glvol.render.memory import allocate

    class Driver:  # what llvmpipe does for a 3D texture above its limit (measured: 1026^3 16-bit texels)
        def __init__(self):
            self.errors = ["GL_NO_ERROR", "GL_OUT_OF_MEMORY"]

        @property
        def error(self):
            return self.errors.pop(0)

    class Texture:
        released = False

        def release(self):
            self.released = True

    texture = Texture()
    with pytest.raises(DeviceLimitError, match=r"the volume atlas: the driver could not allocate 2\.0 GiB \(GL_OUT_OF_MEMORY\)"):
        allocate(Driver(), "the volume atlas", 1026**3 * 2, lambda: texture)
    assert texture.released


def test_an_allocation_failing_in_the_upload_names_the_scene_estimate_and_releases_what_was_made(glctx, monkeypatch):
    from glvol.render import atlas as atlas_module

    made = []
    real = atlas_module.allocate

    def fail_the_gradient_atlas(ctx, what, nbytes, make):
        if what.startswith("the gradient atlas"):
            raise DeviceLimitError(f"{what}: the driver could not allocate it (GL_OUT_OF_MEMORY)")
        made.append(real(ctx, what, nbytes, make))
        return made[-1]

    monkeypatch.setattr(atlas_module, "allocate", fail_the_gradient_atlas)
    scene = Scene([Leaf(volume=ramp_volume(12), transfer_function=warm_tf(), shading=Phong())], lights=[Light("headlight")])
    with pytest.raises(DeviceLimitError, match=r"^the gradient atlas \(.*GL_OUT_OF_MEMORY\) \(scene 'scene': an estimated "
                                               r".*gradient atlas .* against the .* the device has"):
        glvol.FragmentListRenderer(scene, glvol.RenderOptions(gradients="precomputed"))
    assert len(made) == 1 and type(made[0].mglo).__name__ == "InvalidObject"  # the value atlas was released again
