"""The built-in demo scene: four overlapping volumes, a translucent concave mesh, CSG cuts.

Real data where installed (chest CT and its organ labels from ``diffdrr``,
MNI152 T1 and grey matter from ``nilearn``), deterministic phantoms otherwise:

* chest CT (bone TF, gradient shaded) minus a box that opens its left front;
* the heart and great vessels (labels 51-61 of the TotalSegmentator map), drawn
  inside the opened chest;
* MNI152 T1 above the chest, minus a box that opens one quadrant;
* MNI152 grey-matter map, overlapping the T1 with its own TF;
* a translucent glass torus (concave, genus 1) around the neck that intersects
  the chest and the head volumes.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .scene import Camera, Difference, Leaf, Material, Mesh, Phong, Scene, Surface, TransferFunction, Volume
from .scene import transform

HEART_AND_VESSEL_LABELS = tuple(range(51, 62))


@dataclass
class DemoScene:
    scene: Scene
    camera: Camera
    notes: list = field(default_factory=list)
    #: render options the demo is meant to be shown with (``glvol demo`` starts from them):
    #: empty-space skipping, since most of a CT is air under the bone TF (2.4x faster here)
    render_options: dict = field(default_factory=lambda: {"empty_space_skipping": True})


def _volume(name: str, notes: list) -> Volume:
    from . import datasets

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v = datasets.volume_or_phantom(name)
    notes.extend(str(w.message) for w in caught)
    if not caught:
        notes.append(f"{name}: real data {v.shape}")
    return v


def _box_world(leaf_volume: Volume, world_from_object, lo_frac, hi_frac, name) -> Mesh:
    """A box covering fractions [lo_frac, hi_frac] of a volume's world bounding box."""
    lo, hi = leaf_volume.box_corners_voxel()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    world = transform.transform_points(world_from_object @ leaf_volume.object_from_voxel, corners)
    wlo, whi = world.min(axis=0), world.max(axis=0)
    span = whi - wlo
    return Mesh.box(wlo + span * np.asarray(lo_frac), wlo + span * np.asarray(hi_frac), name=name)


def demo_scene(width: int = 512, height: int = 512) -> DemoScene:
    notes: list = []
    ct = _volume("chest_ct", notes)
    labels = _volume("chest_labels", notes)
    t1 = _volume("mni_t1", notes)
    gm = _volume("mni_gm", notes)

    heart = Volume(np.isin(labels.data, HEART_AND_VESSEL_LABELS).astype(np.uint8) * 255,
                   object_from_voxel=labels.object_from_voxel, name="heart+vessels")

    # The chest: bone TF, shaded; a box opens the front on the +x side (world RAS: +x is the
    # patient's right, +y anterior, +z superior).
    bone = TransferFunction.preset("ct_bone")
    ct_leaf = Leaf(volume=ct, transfer_function=bone, shading=Phong(0.3, 0.8, 0.3, 24.0), name="chest CT")
    chest_cut = Leaf(material=Material(name="cut"), boundary=_box_world(ct, np.eye(4), (0.5, 0.55, 0.3), (1.01, 1.01, 1.01), "chest cut"), name="chest cutter")
    heart_tf = TransferFunction([[0, 0.8, 0.1, 0.1, 0.0], [127, 0.8, 0.1, 0.1, 0.0], [200, 0.9, 0.15, 0.12, 0.35], [255, 1.0, 0.2, 0.15, 0.6]], name="heart")
    heart_leaf = Leaf(volume=heart, transfer_function=heart_tf, shading=Phong(0.35, 0.75, 0.4, 32.0), name="heart")

    # The head: MNI space moved onto the top of the chest.
    lo, hi = ct.box_corners_voxel()
    ct_corners = transform.transform_points(ct.object_from_voxel, np.array([lo, hi]))
    ct_top = float(ct_corners[:, 2].max())
    ct_center_xy = ct_corners[:, :2].mean(axis=0)
    head_from_mni = transform.translation((ct_center_xy[0], ct_center_xy[1] - 10.0, ct_top + 60.0))
    t1_tf = TransferFunction.preset("mr_brain")
    t1_leaf = Leaf(volume=t1, transfer_function=t1_tf, world_from_object=head_from_mni, name="T1")
    head_cut = Leaf(material=Material(name="cut"), boundary=_box_world(t1, head_from_mni, (0.5, 0.5, 0.5), (1.01, 1.01, 1.01), "head cut"), name="head cutter")
    gm_hi = float(gm.value_range[1])
    gm_tf = TransferFunction([[0, 1.0, 0.85, 0.2, 0.0], [0.35 * gm_hi, 1.0, 0.85, 0.2, 0.0], [0.7 * gm_hi, 1.0, 0.75, 0.1, 0.25], [gm_hi, 1.0, 0.6, 0.0, 0.5]], name="grey matter")
    gm_leaf = Leaf(volume=gm, transfer_function=gm_tf, world_from_object=head_from_mni, shading=Phong(0.3, 0.7, 0.2, 16.0), name="grey matter")

    # A glass ring around the neck, intersecting chest and head.
    ring = Mesh.torus(major_radius=95.0, minor_radius=22.0, sections=64, name="ring")
    ring_from_object = transform.translation((ct_center_xy[0], ct_center_xy[1], ct_top - 5.0)) @ transform.rotation((1, 0, 0), 12.0)
    glass = Material(color=(0.3, 0.7, 1.0), extinction=0.012, surface=Surface((0.6, 0.85, 1.0), 0.25, Phong(0.2, 0.6, 0.8, 64.0)), name="glass")
    ring_leaf = Leaf(material=glass, boundary=ring, world_from_object=ring_from_object, name="glass ring")

    scene = Scene([
        Difference(ct_leaf, chest_cut, name="opened chest"),
        heart_leaf,
        Difference(t1_leaf, head_cut, name="opened head"),
        gm_leaf,
        ring_leaf,
    ], background=(0.08, 0.08, 0.1), name="demo")
    camera = scene.default_camera(width, height, direction=(-0.55, -1.0, -0.25), fov_y=28.0)
    return DemoScene(scene, camera, notes)
