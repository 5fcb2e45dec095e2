"""Closed iso-surfaces of volumes on the CPU (marching cubes, Taubin smoothing, quadric
simplification), the feature meshes of volume leaves (thesis 4.6.2).
"""
from __future__ import annotations

import time

import numpy as np

from ..errors import SceneError
from .feature_mesh import FeatureMesh

#: Marching cubes of a surface that is simplified anyway visits about this many voxels at most.
MARCHING_VOXELS = 2_000_000


def marching_step(shape, simplify_faces) -> int:
    """Voxel step of marching cubes: 1, or, for a surface simplified anyway, the step that
    visits at most :data:`MARCHING_VOXELS` voxels (a 512 x 512 x 133 CT: step 3, 58 -> ~4 s)."""
    if simplify_faces is None:
        return 1
    return max(1, int(round((float(np.prod(shape)) / MARCHING_VOXELS) ** (1.0 / 3.0))))


def iso_surface(volume, level: float, world_from_voxel=None, simplify_faces: int = None, taubin_steps: int = 10,
                name: str = "iso-surface", step: int = None, weight: float = 1.0) -> FeatureMesh:
    """Closed iso-surface of ``volume`` at ``level`` in world mm (thesis 4.6.2).

    Marching cubes (scikit-image) on the volume padded by one voxel of its minimum, so the
    surface closes at the volume's faces, on every ``step``-th voxel (default
    :func:`marching_step`); then, when ``simplify_faces`` is given, Taubin smoothing, quadric
    simplification to about that many faces and Taubin smoothing again (pymeshlab). ``weight``
    becomes :attr:`FeatureMesh.weight`.
    """
    from skimage.measure import marching_cubes

    start = time.perf_counter()
    lo, hi = volume.value_range
    if not lo < level < hi:
        raise SceneError(f"iso level {level} of volume {volume.name!r} lies outside its value range ({lo}, {hi})")
    data = np.pad(volume.data.astype(np.float32), 1, mode="constant", constant_values=float(lo))
    step = marching_step(volume.shape, simplify_faces) if step is None else int(step)
    if step < 1:
        raise SceneError(f"marching cubes step must be >= 1 voxel, got {step}")
    verts, faces, _, _ = marching_cubes(data, float(level), step_size=step)
    verts = verts - 1.0
    if simplify_faces is not None and len(faces) > simplify_faces:
        import pymeshlab

        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(verts.astype(np.float64), faces.astype(np.int32)))
        ms.apply_coord_taubin_smoothing(stepsmoothnum=taubin_steps)
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(simplify_faces), preservetopology=True)
        ms.apply_coord_taubin_smoothing(stepsmoothnum=taubin_steps)
        ms.meshing_remove_unreferenced_vertices()
        m = ms.current_mesh()
        verts, faces = m.vertex_matrix(), m.face_matrix()
    matrix = volume.object_from_voxel if world_from_voxel is None else np.asarray(world_from_voxel, float)
    world = verts @ matrix[:3, :3].T + matrix[:3, 3]
    return FeatureMesh(world, np.asarray(faces, np.int64), np.eye(4), name, (time.perf_counter() - start) * 1e3,
                       float(weight))
