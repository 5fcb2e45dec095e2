"""Empty-space skipping (thesis 3.2.4): brick ranges, the generated boundary, and images
that equal those without skipping (and the float64 reference) within tolerance."""
import numpy as np
import pytest
import trimesh

import glvol
from glvol.reference import render_reference
from glvol.render.empty_space import EmptySpacePass, brick_ranges, nonzero_prefix
from glvol.scene import Difference, Leaf, Light, Mesh, Phong, Scene, TransferFunction, Volume, transform
from glvol.scene.transfer import TABLE_SIZE

from imagecompare import Tolerance, compare
from scenes import blob_volume, look_at, multi_volume_csg_scene, ramp_volume, warm_tf
from test_engine import REFERENCE_TOLERANCE

SKIP = glvol.RenderOptions(empty_space_skipping=True)
#: Skipping moves the midpoint samples (segments split at brick faces): same-scene images
#: differ by the sampling error of one step, not more.
SAME_IMAGE = Tolerance(max_abs=0.03, rms=0.003, bad_fraction=0.02, bad_threshold=0.01)


def boundary_mesh(buffers) -> trimesh.Trimesh:
    v = np.frombuffer(buffers.vbo.read(), np.float32).reshape(-1, 6)[: buffers.triangle_count * 2, :3]
    faces = np.frombuffer(buffers.ibo.read(), np.uint32).reshape(-1, 3)[: buffers.triangle_count]
    return trimesh.Trimesh(v.astype(np.float64), faces, process=True)


def test_brick_ranges_cover_the_brick_and_its_one_voxel_apron():
    rng = np.random.default_rng(0)
    w = rng.random((13, 9, 17)).astype(np.float32)
    ranges = brick_ranges(w, 4)  # [k, j, i]: (5, 3, 4) bricks
    assert ranges.shape == (5, 3, 4, 2)
    for i in range(4):
        for j in range(3):
            for k in range(5):
                block = w[max(4 * i - 1, 0):4 * i + 5, max(4 * j - 1, 0):4 * j + 5, max(4 * k - 1, 0):4 * k + 5]
                assert ranges[k, j, i, 0] == block.min() and ranges[k, j, i, 1] == block.max()


def test_nonzero_prefix_counts_entries_with_extinction():
    row = np.zeros((8, 4))
    row[[2, 3, 6], 3] = 0.5
    assert nonzero_prefix(row).tolist() == [0, 0, 0, 1, 2, 2, 2, 3, 3]


def test_one_full_brick_gives_a_closed_box_of_its_size(glctx):
    data = np.zeros((16, 16, 16), np.float32)
    data[9:11, 9:11, 9:11] = 1.0  # inside brick (1, 1, 1) of 8^3, its apron stays inside too
    volume = Volume(data, spacing=(1.0, 2.0, 0.5))
    tf = TransferFunction([[0, 1, 1, 1, 0], [0.5, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]])
    buffers = EmptySpacePass(glctx, 8).run(volume, brick_ranges(volume.normalized(), 8), (1.0, 0.0), tf.table(TABLE_SIZE))
    try:
        assert buffers.full_bricks == 1 and buffers.bricks == 8 and buffers.triangle_count == 12
        mesh = boundary_mesh(buffers)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(8 * 1.0 * 8 * 2.0 * 8 * 0.5)  # positive: outward-facing
        assert np.allclose(mesh.bounds, [[7.5, 15.0, 3.75], [15.5, 31.0, 7.75]])
    finally:
        buffers.vbo.release()
        buffers.ibo.release()


def test_partial_last_bricks_are_clipped_to_the_volume_box(glctx):
    volume = Volume(np.ones((10, 3, 5), np.float32), spacing=1.0)
    tf = TransferFunction([[0, 1, 1, 1, 0.1], [1, 1, 1, 1, 0.1]])
    buffers = EmptySpacePass(glctx, 4).run(volume, brick_ranges(volume.normalized(), 4), (1.0, 0.0), tf.table(TABLE_SIZE))
    try:
        mesh = boundary_mesh(buffers)
        assert buffers.full_bricks == buffers.bricks == 3 * 1 * 2
        assert mesh.is_watertight and mesh.volume == pytest.approx(10 * 3 * 5)
        assert np.allclose(mesh.bounds, [[-0.5, -0.5, -0.5], [9.5, 2.5, 4.5]])
    finally:
        buffers.vbo.release()
        buffers.ibo.release()


def test_skipping_matches_no_skipping_and_the_reference(glctx):
    scene, camera = multi_volume_csg_scene(), look_at((12, 12, 10), size=48)
    plain = glvol.render(scene, camera)
    skipped = glvol.render(scene, camera, empty_space_skipping=True)
    compare(skipped, plain, SAME_IMAGE, "skip-vs-plain")
    compare(skipped, render_reference(scene, camera), REFERENCE_TOLERANCE, "skip-vs-reference")


def sparse_scene(affine=None) -> Scene:
    """A blob in a big box, most of it transparent under the TF."""
    data = np.zeros((48, 40, 36), np.float32)
    data[8:24, 10:22, 6:20] = blob_volume(16).data[:, :12, :14]
    volume = Volume(data, object_from_voxel=affine) if affine is not None else Volume(data, spacing=1.0)
    tf = TransferFunction([[0, 1, 0.5, 0.2, 0.0], [40, 1, 0.5, 0.2, 0.0], [200, 1, 0.9, 0.6, 0.3]])
    return Scene([Leaf(volume=volume, transfer_function=tf, shading=Phong(), name="sparse")], lights=[Light("headlight")])


@pytest.mark.parametrize("mirrored", [False, True], ids=["plain", "mirrored-affine"])
def test_sparse_volume_takes_fewer_samples_for_the_same_image(glctx, mirrored):
    affine = np.diag([-1.0, 1.2, 0.9, 1.0]) if mirrored else None  # a LAS-like flip of x
    scene = sparse_scene(affine)
    camera = scene.default_camera(48, 48, direction=(0.3, -1.0, 0.4))
    plain = glvol.FragmentListRenderer(scene).render(camera)
    renderer = glvol.FragmentListRenderer(scene, SKIP)
    skipped = renderer.render(camera)
    renderer.release()
    assert skipped.stats["ess_full_bricks"] < skipped.stats["ess_bricks"] / 2
    assert skipped.stats["samples"] < 0.6 * plain.stats["samples"]
    compare(skipped.image, plain.image, SAME_IMAGE, "sparse-skip")
    compare(skipped.image, render_reference(scene, camera), REFERENCE_TOLERANCE, "sparse-skip-vs-reference")


def test_camera_inside_a_volume_with_skipping(glctx):
    """The camera sits inside the full bricks. The sampling positions differ from the
    reference's (the segment ends at the brick face, not at the box), so the difference is
    sampling error: it must fall as the step shrinks and be small at a fine step."""
    scene = sparse_scene()
    camera = glvol.Camera(eye=(16, 15, 13), target=(30, 30, 30), up=(0, 0, 1), fov_y=60, width=32, height=32)
    errors = []
    for factor in (1.0, 0.5, 0.25):
        image = glvol.render(scene, camera, empty_space_skipping=True, step_factor=factor)
        errors.append(compare(image, render_reference(scene, camera, step_factor=factor),
                              Tolerance(max_abs=1.0, rms=1.0, bad_fraction=1.0), f"skip-inside-{factor}").rms)
    assert errors[0] > errors[1] > errors[2]
    compare(image, render_reference(scene, camera, step_factor=0.25), SAME_IMAGE, "skip-inside")


def test_fully_transparent_tf_generates_no_boundary_and_renders_nothing(glctx):
    scene = Scene([Leaf(volume=ramp_volume(), transfer_function=TransferFunction([[0, 1, 1, 1, 0], [500, 1, 1, 1, 0]]))])
    renderer = glvol.FragmentListRenderer(scene, SKIP)
    result = renderer.render(look_at((12, 14, 10), size=24))
    renderer.release()
    assert result.stats["ess_full_bricks"] == 0 and result.stats["triangles"] == 0
    assert result.stats["fragments"] == 0 and np.all(result.image == 0)


def test_leaves_with_their_own_boundary_and_mip_are_not_skipped(glctx):
    ramp = ramp_volume()
    scene = Scene([Difference(Leaf(volume=ramp, transfer_function=warm_tf(), boundary=Mesh.sphere(10, (12, 14, 10))),
                              Leaf(volume=ramp, transfer_function=warm_tf(), name="box"))])
    result = glvol.FragmentListRenderer(scene, SKIP).render(look_at((12, 14, 10), size=24))
    assert any("has a boundary mesh of its own; not skipped" in line for line in result.log)
    mip = Scene([Leaf(volume=ramp, transfer_function=TransferFunction.preset("mip_ramp"))])
    result = glvol.FragmentListRenderer(mip, SKIP.with_(mode="mip")).render(look_at((12, 14, 10), size=24))
    assert any("off in MIP mode" in line for line in result.log)
    assert "ess_bricks" not in result.stats


def test_ranges_reduced_on_raw_data_equal_ranges_of_the_normalized_values():
    from glvol.render.empty_space import volume_brick_ranges

    rng = np.random.default_rng(1)
    volume = Volume(rng.integers(-1024, 3000, size=(21, 18, 11)).astype(np.int16), spacing=0.7)
    np.testing.assert_array_equal(volume_brick_ranges(volume, 8), brick_ranges(volume.normalized(), 8))
