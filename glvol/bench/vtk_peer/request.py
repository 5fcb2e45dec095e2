"""The VTK peer's request: glvol scene objects -> the worker's plain arrays and JSON (no VTK here).

What VTK cannot render is refused here, before any process starts, with
:class:`PeerUnsupported`; how each part maps onto VTK is the table in
:mod:`glvol.bench.vtk_peer`.
"""
from __future__ import annotations

import numpy as np

from ...errors import GlvolError, SceneError

#: A rotation's columns must be orthonormal to this tolerance (else the affine has shear).
ORTHONORMAL_TOLERANCE = 1e-6
#: glvol's Blinn-Phong exponent p matches VTK's Phong exponent p / 4 for a headlight (:mod:`glvol.bench.vtk_peer`).
SPECULAR_POWER_FROM_SHININESS = 0.25
#: vtkGPUVolumeRayCastMapper's input ports (its constructor: SetNumberOfInputPorts(10)); the
#: worker checks the installed mapper agrees.
MAX_VTK_INPUTS = 10
#: Dual depth peeling cap: large, so peeling ends when no fragment is left (occlusion ratio 0).
MAX_PEELS = 1000


class PeerUnsupported(GlvolError):
    """The scene has something VTK cannot render; the message is the reason ("n.p.: <reason>")."""


def vtk_image_placement(data: np.ndarray, world_from_voxel: np.ndarray):
    """Split a volume's affine into what VTK takes: image spacing and a rigid prop matrix.

    Parameters
    ----------
    data : (nx, ny, nz) array
        Voxels indexed (i, j, k).
    world_from_voxel : (4, 4) float
        Voxel indices -> world mm.

    Returns
    -------
    data : (nx, ny, nz) array
        ``data``, reversed along i when the affine is a reflection.
    spacing : (3,) float, mm
        Voxel edge lengths.
    world_from_image : (4, 4) float
        Rigid (rotation + translation) map from VTK's image frame, where voxel (i, j, k)
        sits at (i, j, k) * spacing, to the world.

    Raises
    ------
    SceneError
        When the affine has shear (VTK's image frame is orthogonal).
    """
    A = np.asarray(world_from_voxel, np.float64)
    spacing = np.linalg.norm(A[:3, :3], axis=0)
    if np.linalg.det(A[:3, :3]) < 0:
        # voxel i -> n - 1 - i makes the affine a proper rotation of the reversed data.
        flip = np.eye(4)
        flip[0, 0], flip[0, 3] = -1.0, data.shape[0] - 1
        A = A @ flip
        data = data[::-1]
    rotation = A[:3, :3] / spacing
    error = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if error > ORTHONORMAL_TOLERANCE:
        raise SceneError(
            f"VTK peer: world_from_voxel has shear (axes not orthogonal, |R^T R - I| = {error:.2e}); "
            f"VTK's image frame is orthogonal. Affine:\n{np.asarray(world_from_voxel).tolist()}"
        )
    world_from_image = np.eye(4)
    world_from_image[:3, :3] = rotation
    world_from_image[:3, 3] = A[:3, 3]
    return np.ascontiguousarray(data), spacing, world_from_image


def tf_points_in_data_units(tf, volume) -> np.ndarray:
    """(m, 5) float64 TF points with values in the volume's data units (relative TFs resolved)."""
    points = np.array(tf.points, dtype=np.float64)
    if tf.relative:
        lo, hi = volume.value_range
        points[:, 0] = lo + points[:, 0] * (hi - lo)
    return points


def _camera_entry(camera) -> dict:
    return {"eye": camera.eye.tolist(), "target": camera.target.tolist(), "up": camera.up.tolist(),
            "fov_y": float(camera.fov_y), "projection": camera.projection,
            "ortho_height": float(camera.ortho_height), "width": camera.width, "height": camera.height}


def _phong_entry(phong, specular_power_factor: float) -> dict:
    return {"ambient": phong.ambient, "diffuse": phong.diffuse, "specular": phong.specular,
            "specular_power": phong.shininess * specular_power_factor}


def _is_volume_box(leaf) -> bool:
    """True when a volume leaf's boundary is its volume's box (the only region VTK renders)."""
    from ...scene.scene import volume_box_mesh

    box = volume_box_mesh(leaf.volume)
    mesh = leaf.boundary
    return (mesh.triangle_count == box.triangle_count and mesh.vertices.shape == box.vertices.shape
            and np.allclose(mesh.bounds(), box.bounds(), atol=1e-6 * max(1.0, float(np.abs(box.bounds()).max())))
            and np.allclose(np.sort(mesh.vertices, axis=0), np.sort(box.vertices, axis=0), atol=1e-6))


def scene_parts(scene, mode: str = "composite"):
    """The volume leaves and the surface leaves VTK draws, or :class:`PeerUnsupported`.

    Returns
    -------
    volume_leaves : list of Leaf
    surface_leaves : list of Leaf
        Leaves whose boundary surface is visible (material and volume leaves); none in MIP.
    ignored : list of str
        What glvol renders and the peer leaves out (material interiors).
    """
    from ...render.options import MODES
    from ...scene import CSGNode

    if mode not in MODES:
        raise SceneError(f"VTK peer: mode must be one of {MODES}, got {mode!r}")
    csg = [item.name for item in scene.items if isinstance(item, CSGNode)]
    if csg:
        raise PeerUnsupported(f"CSG nodes ({', '.join(csg)}) have no VTK equivalent")
    leaves = scene.leaves()
    volume_leaves = [leaf for leaf in leaves if leaf.is_volume]
    if len(volume_leaves) > MAX_VTK_INPUTS:
        raise PeerUnsupported(f"{len(volume_leaves)} volumes; VTK's GPU ray cast mapper takes at most "
                              f"{MAX_VTK_INPUTS} inputs")
    if mode == "mip" and len(volume_leaves) > 1:
        raise PeerUnsupported(f"MIP with {len(volume_leaves)} volumes; VTK's multi-volume rendering "
                              "composites only")
    clipped = [leaf.name for leaf in volume_leaves if not _is_volume_box(leaf)]
    if clipped:
        raise PeerUnsupported(f"volume leaves bounded by a mesh other than their box ({', '.join(clipped)}); "
                              "VTK clips a volume only to its box")
    ignored = [f"interior extinction of {leaf.name!r} ({leaf.material.extinction:g}/mm)"
               for leaf in leaves if not leaf.is_volume and leaf.material.extinction > 0]
    surface_leaves = [leaf for leaf in leaves if leaf.material.surface.visible]
    if mode == "mip":
        ignored += [f"surface of {leaf.name!r} (MIP)" for leaf in surface_leaves]
        surface_leaves = []
    if not volume_leaves and not surface_leaves:
        raise PeerUnsupported("nothing VTK can draw: no volume and no visible surface")
    return volume_leaves, surface_leaves, ignored


def build_request(scene, cameras, sample_distance, shaded=False, repeats=1, mode="composite",
                  max_peels=None):
    """The worker's inputs: ``(arrays, request)``, arrays for the .npz and a JSON-able dict.

    Parameters are those of :func:`.runner.render_vtk_scene`.

    Raises
    ------
    PeerUnsupported
        CSG, more than ``MAX_VTK_INPUTS`` volumes, MIP with several volumes, a clipped volume.
    SceneError
        Bad arguments (no cameras, cameras of different sizes, a step <= 0, a sheared volume).
    """
    from ...scene import Phong

    cameras = list(cameras)
    if not cameras:
        raise SceneError("VTK peer: no cameras")
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise SceneError(f"VTK peer: the cameras must share one image size, got {sorted(sizes)}")
    if not (np.isfinite(sample_distance) and sample_distance > 0):
        raise SceneError(f"VTK peer: sample_distance must be > 0 mm, got {sample_distance}")
    if int(repeats) < 1:
        raise SceneError(f"VTK peer: repeats must be >= 1, got {repeats}")
    max_peels = MAX_PEELS if max_peels is None else int(max_peels)
    if max_peels < 1:
        raise SceneError(f"VTK peer: max_peels must be >= 1 (0 means no peel at all), got {max_peels}")
    volume_leaves, surface_leaves, ignored = scene_parts(scene, mode)
    arrays, volumes, meshes = {}, [], []
    for index, leaf in enumerate(volume_leaves):
        tf, volume = leaf.transfer_function, leaf.volume
        data, spacing, world_from_image = vtk_image_placement(volume.data, leaf.world_from_voxel)
        arrays[f"data_{index}"] = data
        arrays[f"tf_{index}"] = tf_points_in_data_units(tf, volume)
        unit = tf.unit_distance if tf.unit_distance is not None else leaf.world_step()  # as glvol's records
        phong = leaf.shading or (Phong() if shaded else None)
        volumes.append({"name": leaf.name, "spacing": spacing.tolist(), "world_from_image": world_from_image.tolist(),
                        "unit_distance": float(unit),
                        "phong": None if phong is None else _phong_entry(phong, SPECULAR_POWER_FROM_SHININESS)})
    for index, leaf in enumerate(surface_leaves):
        mesh, surface = leaf.boundary, leaf.material.surface
        arrays[f"mesh_vertices_{index}"] = mesh.vertices.astype(np.float64)
        arrays[f"mesh_faces_{index}"] = mesh.faces.astype(np.int64)
        arrays[f"mesh_normals_{index}"] = mesh.vertex_normals().astype(np.float64)
        meshes.append({"name": leaf.name, "world_from_object": leaf.world_from_object.tolist(),
                       "color": list(surface.color), "opacity": surface.opacity,
                       "phong": _phong_entry(surface.phong, 1.0)})
    request = {
        "volumes": volumes,
        "meshes": meshes,
        "cameras": [_camera_entry(c) for c in cameras],
        "sample_distance": float(sample_distance),
        "mode": mode,
        "repeats": int(repeats),
        "max_peels": max_peels,
        "ignored": ignored,
    }
    return arrays, request
