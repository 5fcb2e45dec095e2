"""The multi-volume benchmark scenes of thesis 3.3 (Table 3.1: C1–C8) and the depth-complexity
scenes S1–S3, at three sizes.

``scale`` divides every volume edge of the thesis's sizes (1: ``--full``, 2: default, 4:
``--quick``); meshes keep their triangle counts except at the quick size. Real data are used
where installed (chest CT and its organ labels from ``diffdrr``, MNI152 maps from
``nilearn``, CGAL meshes), deterministic phantoms otherwise; each scene says which in its
``sources``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import datasets, phantoms
from ..render.atlas import downsample_volume
from ..scene import Leaf, Light, Material, Mesh, Scene, Surface, TransferFunction, Volume, transform

#: scene name -> one-line content (thesis size)
CONTENT = {
    "C1": "1 x 512^3",
    "C2": "2 x 256^3",
    "C3": "4 x 256^3",
    "C4": "1 x 256^3 + 7 x 128^3",
    "C5": "1 x 256^3 + 20 x 64^3",
    "C6": "1 x 512^3 + 30k-triangle iso-surface",
    "C7": "1 x 512^3 + vessel tree 30k, liver 10k, tumor 5k",
    "C8": "50 x 64^3 + 30k-triangle mesh",
    "S1": "20k-triangle detailed mesh, translucent",
    "S2": "20 translucent boxes in a row (depth 40)",
    "S3": "screw with a helical thread",
}


@dataclass
class BenchScene:
    name: str
    scene: Scene
    sources: list = field(default_factory=list)  # "chest_ct: real (512, 512, 133)" or "...: phantom"

    @property
    def content(self) -> str:
        return CONTENT.get(self.name, self.name)


# ---- data at a size ---------------------------------------------------------------------


def _fit(volume: Volume, edge: int) -> Volume:
    """Block-average ``volume`` until its largest edge is at most ``edge`` voxels."""
    factor = 1
    while max(volume.shape) / factor > edge * 1.01:
        factor *= 2
    return downsample_volume(volume, factor) if factor > 1 else volume


def _real_or_phantom(name: str, edge: int, sources: list, phantom) -> Volume:
    try:
        v = datasets.volume(name)
        sources.append(f"{name}: real {v.shape}")
    except datasets.DatasetMissing:
        v = phantom()
        sources.append(f"{name}: phantom {v.shape} (install: bash .ci/install-data.sh)")
    return _fit(v, edge)


def chest_ct(edge: int, sources: list) -> Volume:
    return _real_or_phantom("chest_ct", edge, sources, phantoms.chest_ct)


def mni(tissue: str, edge: int, sources: list) -> Volume:
    return _real_or_phantom(f"mni_{tissue}", edge, sources, lambda: phantoms.mr_brain(tissue=tissue))


def blob_volume(n: int, seed: int) -> Volume:
    """Smooth blobs in [0, 1] on an n^3 grid of 1 mm voxels, centred on the origin."""
    return Volume(phantoms.blobs(n, seed=seed).data, spacing=1.0, name=f"blobs{n}-{seed}")


def iso_surface(volume: Volume, level: float, faces: int, name: str) -> Mesh:
    """Closed iso-surface of ``volume`` at ``level`` (marching cubes, then quadric
    simplification to about ``faces`` triangles), in the volume's world frame."""
    import pymeshlab
    import trimesh
    from skimage.measure import marching_cubes

    data = np.pad(volume.data.astype(np.float32), 1, mode="constant", constant_values=float(volume.data.min()))
    verts, tris, _, _ = marching_cubes(data, level)
    verts -= 1.0  # undo the padding: voxel indices of the volume
    world = (volume.object_from_voxel @ np.c_[verts, np.ones(len(verts))].T).T[:, :3]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(world, tris.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(faces), preservetopology=True, preservenormal=True)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    tm = trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=True)
    # Keep the largest closed component: tiny islands of noise are not what the scene is about.
    parts = [p for p in tm.split(only_watertight=True)]
    if parts:
        tm = max(parts, key=lambda p: len(p.faces))
    return Mesh.from_trimesh(tm, name=name)


def simplified(mesh: Mesh, faces: int, name: str) -> Mesh:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(mesh.vertices, mesh.faces.astype(np.int32)))
    if len(mesh.faces) < faces:
        ms.meshing_surface_subdivision_loop(iterations=int(np.ceil(np.log(faces / len(mesh.faces)) / np.log(4))))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(faces), preservetopology=True)
    m = ms.current_mesh()
    return Mesh(m.vertex_matrix(), m.face_matrix(), name=name)


def detailed_mesh(faces: int, sources: list) -> Mesh:
    try:
        m = datasets.mesh("armadillo")
        sources.append("armadillo: real (CGAL)")
    except datasets.DatasetMissing:
        m = phantoms.phantom_mesh("vessel_tree")
        sources.append("armadillo: vessel_tree phantom (install: bash .ci/install-data.sh)")
    return simplified(m, faces, f"{m.name}-{faces}")


# ---- transfer functions -----------------------------------------------------------------


def ct_tf() -> TransferFunction:
    return TransferFunction([[-1000, 0, 0, 0, 0], [-200, 0.9, 0.6, 0.5, 0.0], [0, 0.95, 0.7, 0.6, 0.01],
                             [300, 1, 0.9, 0.8, 0.02], [1200, 1, 1, 1, 0.2]], name="ct")


def mr_tf(color) -> TransferFunction:
    return TransferFunction([[0.0, *color, 0.0], [0.3, *color, 0.0], [1.0, *color, 0.03]], relative=True, name="mr")


def blob_tf(color, alpha=0.03) -> TransferFunction:
    return TransferFunction([[0.0, *color, 0.0], [0.2, *color, 0.0], [1.0, *color, alpha]], name="blob")


COLORS = [(1.0, 0.6, 0.3), (0.3, 0.6, 1.0), (0.4, 1.0, 0.4), (1.0, 0.3, 0.7), (0.9, 0.9, 0.3), (0.5, 0.3, 1.0)]


def glass(color=(0.6, 0.8, 1.0), sigma=0.01, opacity=0.15) -> Material:
    return Material(color, sigma, Surface(color, opacity))


def _blob_leaves(count, n, radius_mm, seed0=1, alpha=0.03):
    """``count`` n^3 blob volumes spread over a sphere of ``radius_mm`` (deterministic)."""
    rng = np.random.default_rng(seed0)
    leaves = []
    for i in range(count):
        v = blob_volume(n, seed=seed0 + i)
        offset = rng.uniform(-1, 1, 3) * radius_mm
        m = transform.translation(offset) @ transform.euler_xyz(rng.uniform(-40, 40, 3))
        leaves.append(Leaf(volume=v, transfer_function=blob_tf(COLORS[i % len(COLORS)], alpha), world_from_object=m,
                           name=f"blob{i}"))
    return leaves


# ---- the scenes ---------------------------------------------------------------------------


def build(name: str, scale: int = 2) -> BenchScene:
    """Scene ``name`` (C1..C8, S1..S3) with volume edges divided by ``scale``."""
    if name not in CONTENT:
        raise KeyError(f"no benchmark scene {name!r}; known: {', '.join(CONTENT)}")
    e512, e256, e128, e64 = (512 // scale, 256 // scale, 128 // scale, 64 // scale)
    mesh_scale = 4 if scale >= 4 else 1  # quick: fewer triangles too
    src: list = []
    light = [Light("headlight")]
    if name == "C1":
        leaves = [Leaf(volume=chest_ct(e512, src), transfer_function=ct_tf(), name="chest")]
    elif name == "C2":
        leaves = [Leaf(volume=mni("t1", e256, src), transfer_function=mr_tf(COLORS[0]), name="t1"),
                  Leaf(volume=mni("gm", e256, src), transfer_function=mr_tf(COLORS[1]), name="gm")]
    elif name == "C3":
        t1 = mni("t1", e256, src)
        leaves = [Leaf(volume=t1, transfer_function=mr_tf(COLORS[0]), name="t1"),
                  Leaf(volume=mni("gm", e256, src), transfer_function=mr_tf(COLORS[1]), name="gm"),
                  Leaf(volume=mni("wm", e256, src), transfer_function=mr_tf(COLORS[2]), name="wm"),
                  # a second T1 instance, turned and shifted: a follow-up scan
                  Leaf(volume=t1, transfer_function=mr_tf(COLORS[3]),
                       world_from_object=transform.translation((20, 10, -10)) @ transform.euler_xyz((0, 0, 15)), name="t1b")]
    elif name == "C4":
        leaves = [Leaf(volume=mni("t1", e256, src), transfer_function=mr_tf(COLORS[0]), name="t1")]
        leaves += _blob_leaves(7, e128, 40.0)
    elif name == "C5":
        leaves = [Leaf(volume=mni("t1", e256, src), transfer_function=mr_tf(COLORS[0]), name="t1")]
        leaves += _blob_leaves(20, e64, 60.0)
    elif name in ("C6", "C7"):
        ct = chest_ct(e512, src)
        leaves = [Leaf(volume=ct, transfer_function=ct_tf(), name="chest")]
        if name == "C6":
            bone = iso_surface(_fit(ct, 128), 250.0, 30000 // mesh_scale, "bone iso-surface")
            leaves.append(Leaf(material=glass((1.0, 0.95, 0.8), 0.0, 0.5), boundary=bone, name="bone"))
        else:
            tree = simplified(phantoms.vessel_tree(generations=3), 30000 // mesh_scale, "vessel tree")
            liver_labels = _real_or_phantom("liver", 128, src, phantoms.liver)
            liver = iso_surface(liver_labels, 200.0, 10000 // mesh_scale, "liver")
            tumor = phantoms.tumor(subdivisions=4 if mesh_scale == 1 else 3)
            centre = -np.asarray(liver.bounds().mean(axis=0))  # liver surface around the origin
            leaves += [Leaf(material=glass((1.0, 0.3, 0.3), 0.02, 0.3), boundary=tree,
                            world_from_object=transform.translation((0, 0, -60)), name="vessels"),
                       Leaf(material=glass((0.7, 0.35, 0.2), 0.005, 0.2), boundary=liver,
                            world_from_object=transform.translation(centre + (-40, 20, -40)), name="liver"),
                       Leaf(material=glass((0.3, 1.0, 0.3), 0.05, 0.5), boundary=tumor,
                            world_from_object=transform.translation((-40, 20, -40)), name="tumor")]
    elif name == "C8":
        leaves = _blob_leaves(50, e64, 70.0)
        mesh = detailed_mesh(30000 // mesh_scale, src)
        size = float(np.max(np.ptp(mesh.bounds(), axis=0)))
        m = transform.scaling(120.0 / size) @ transform.translation(-mesh.bounds().mean(axis=0))
        leaves.append(Leaf(material=glass(), boundary=mesh, world_from_object=m, name="mesh"))
    elif name == "S1":
        mesh = detailed_mesh(20000 // mesh_scale, src)
        leaves = [Leaf(material=glass((0.9, 0.8, 0.6), 0.002, 0.12), boundary=mesh, name="mesh")]
    elif name == "S2":
        leaves = translucent_boxes(20)
    else:  # S3
        leaves = [Leaf(material=glass((0.8, 0.8, 0.9), 0.0, 0.1), boundary=phantoms.screw(), name="screw")]
    return BenchScene(name, Scene(leaves, lights=light), src)


def translucent_boxes(count: int) -> list:
    """``count`` thin translucent boxes in a row along x: depth complexity 2 x count."""
    return [Leaf(material=glass(COLORS[i % len(COLORS)], 0.02, 0.04), boundary=Mesh.box((i * 6.0, 0, 0), (i * 6.0 + 3.0, 40, 40)),
                 name=f"box{i}") for i in range(count)]


def overlapping_volumes(count: int, n: int) -> Scene:
    """``count`` n^3 blob volumes in one box (rotated copies): constant screen coverage."""
    leaves = []
    for i in range(count):
        v = blob_volume(n, seed=1 + i % 8)
        leaves.append(Leaf(volume=v, transfer_function=blob_tf(COLORS[i % len(COLORS)], 0.3 / count),
                           world_from_object=transform.rotation((0, 0, 1), 90.0 * (i // 8)), name=f"v{i}"))
    return Scene(leaves, lights=[Light("headlight")])


def orbit_cameras(scene: Scene, size: int, views: int, elevation_deg: float = 20.0):
    """``views`` cameras on a circle around the scene (a rotating camera), each framing it whole."""
    e = np.radians(elevation_deg)
    return [scene.default_camera(size, size, direction=(-np.cos(a) * np.cos(e), -np.sin(a) * np.cos(e), -np.sin(e)))
            for a in np.linspace(0, 2 * np.pi, views, endpoint=False)]
