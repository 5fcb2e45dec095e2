"""The volume atlas (thesis 3.2.5): shelf packing, duplicated borders, downsampling when the
device's 3D texture is too small (with a warning in the render log), refusal when exact."""
import numpy as np
import pytest

import glvol
from glvol.errors import DeviceLimitError
from glvol.gl.context import GLContext
from glvol.reference import render_reference
from glvol.render.atlas import BORDER, VolumeAtlas, downsample_volume, pack_shelves
from glvol.scene import Leaf, Scene, TransferFunction, Volume

from imagecompare import compare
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
