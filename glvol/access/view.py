"""The 3D path-safety view (thesis 6.2.4, Fig. 6.1(a), 6.9) as a ``glvol render`` scene file.

"We use a multi-volume rendering system to visualize the output of the path safety computation
algorithm along with the original 3D body scans ... As the values in the path safety volume represent
the intensity of 'emitted light' reaching a point in space, we do not perform additional lighting or
shadowing during the ray casting of this volume." The renderer has exactly that mode: a leaf with
``emission_only = true`` emits and absorbs along camera rays only, receives no shading, shadows or
scattering and casts no shadows (glvol.scene.Leaf, docs/rendering-model.md); no kernel change.

:func:`scene_text` writes the scene:

* the CT (optional) as two shaded leaves, bone (``ct_bone``) and faint soft tissue;
* the path-safety volume as an emission-only leaf whose 1D transfer function paints each safety
  class in the colours of :mod:`glvol.access.palette` with its own opacity (a class at opacity 0 is
  removed from the view, as the thesis lets the user do), bounded by the ROI sphere (a sphere mesh
  of its radius). The volume it reads is :func:`view_volume`'s: the values outside the ROI
  replaced by the nearest ROI voxel's, because trilinear sampling between a safe voxel (SVV 100) and
  the fill value outside the ROI (−1) would pass through every class in between and wrap the ROI in a
  false medium-safe shell;
* the area-safety geometry (optional) as a material leaf with a translucent boundary surface
  (Fig. 6.9: "additionally displayed as translucent geometry in 3D");
* label meshes (optional; Fig. 6.1(a), 6.9 show the vulnerable structures as surfaces): closed
  iso-surfaces of chosen labels of a label map (:func:`label_mesh`: marching cubes of the label's
  mask, smoothed and simplified by :func:`glvol.features.isosurface.iso_surface`), each a material
  leaf with a translucent surface in the label's MPR colour (:func:`glvol.access.mpr.label_colours`);
* a camera looking at the target's centroid from the patient's front (RAS +y), superior up.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import validation
from . import palette
from .kinds import ValueKind

#: Default class opacities of the path-safety leaf (safe, medium, unsafe) per mm of path: Fig. 6.1(a)
#: shows the safe and medium-safe paths only.
OPACITY = (0.02, 0.04, 0.0)

#: Label meshes: surface opacity, and the faces each is simplified to (a label of the chest CT at full
#: resolution has 10⁵–10⁶ marching-cubes faces; the view needs its shape, not its voxel terraces).
LABEL_OPACITY = 0.3
LABEL_FACES = 20_000


@dataclass(frozen=True)
class LabelMesh:
    """A label's surface for the 3D view: its scene-file name, mesh file and colour (RGB in [0, 1])."""

    name: str
    path: Path
    colour: tuple


def view_crop(volume, around=None) -> tuple:
    """(lo, hi) voxel indices of ``volume`` covering the cube of half-side ``around[1]`` mm around
    ``around[0]`` (whole voxels, clipped to the volume); the whole volume when ``around`` is None."""
    from .blocking import index_box

    shape = np.asarray(volume.shape)
    if around is None:
        return np.zeros(3, dtype=np.int64), shape
    centre = validation.vector(around[0], "view centre")
    radius = validation.number(around[1], "view radius", lo=0.0, lo_open=True, unit="mm")
    lo, hi = index_box(np.asarray(volume.object_from_voxel, dtype=np.float64), (centre - radius, centre + radius), 0)
    lo = np.clip(lo, 0, shape)
    return lo, np.clip(hi, lo, shape)


def label_mesh(labels, label: int, name: str = None, simplify_faces: int = LABEL_FACES, around=None):
    """The closed surface of one label of a label map in world mm (a :class:`glvol.features.FeatureMesh`).

    Parameters
    ----------
    labels : glvol.scene.Volume
        The label map.
    label : int
        The label value.
    name : str, optional
    simplify_faces : int or None
        Simplify to about this many faces (None: the raw marching-cubes surface).
    around : ((3,) centre mm, radius mm), optional
        Only the part within this cube (the view's surroundings); the surface closes at the cube's faces.

    Raises
    ------
    glvol.errors.AccessError
        No voxel carries the label (within ``around``).
    """
    from ..errors import AccessError
    from ..features.isosurface import iso_surface
    from ..scene import Volume

    validation.instance(labels, "labels", Volume, "load one with glvol.datasets.volume or glvol.io.load_volume")
    label = validation.integer(label, "label", lo=0)
    lo, hi = view_crop(labels, around)
    m = np.asarray(labels.object_from_voxel, dtype=np.float64)
    box = np.asarray(labels.data[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]) == label
    if not box.any():
        where = "" if around is None else f" within {around[1]:g} mm of the view centre"
        raise AccessError(f"label {label} of {labels.name!r} has no voxel{where}; nothing to mesh")
    idx = np.argwhere(box)
    lo = lo + idx.min(axis=0)
    box = box[tuple(slice(a, b + 1) for a, b in zip(idx.min(axis=0), idx.max(axis=0)))]
    shifted = m.copy()
    shifted[:3, 3] = m[:3, :3] @ (lo - 1) + m[:3, 3]
    # one voxel of 0 around the crop: the surface closes where the crop cuts the label, and a label that
    # fills its box still has a value range around the iso level
    mask = Volume(np.pad(box, 1).astype(np.float32), object_from_voxel=shifted, name=name or f"label {label}")
    return iso_surface(mask, 0.5, simplify_faces=simplify_faces, name=mask.name, step=1)


def write_label_meshes(folder, labels, wanted: dict, *, simplify_faces: int = LABEL_FACES, around=None) -> list:
    """Write :func:`label_mesh` of each label as ``label_<name>.ply`` in ``folder`` (atomic) and return the
    :class:`LabelMesh` list for :func:`scene_text`.

    ``wanted`` maps a name (letters, digits, ``_``: the scene file's namespace) to a label value.
    """
    import re

    import trimesh

    from ..io.files import atomic_output
    from .mpr import label_colours

    folder = Path(folder)
    meshes = {}
    for name, label in wanted.items():  # every surface first: a missing label writes nothing
        key = re.sub(r"[^A-Za-z0-9_]+", "_", validation.name(name, "label mesh name")).strip("_") or f"label{label}"
        meshes[key] = (label, label_mesh(labels, label, key, simplify_faces, around))
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for key, (label, mesh) in meshes.items():
        path = folder / f"label_{key}.ply"
        with atomic_output(path, (".ply",)) as tmp:
            trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(tmp, file_type="ply")
        out.append(LabelMesh(f"label_{key}", path, tuple(float(c) for c in label_colours([label])[0])))
    return out


def view_volume(result, name: str = None, patient_frame: str = None):
    """The path-safety volume for the 3D view: a float32 Volume on the result's grid whose voxels outside
    the ROI hold the value of the nearest ROI voxel (module docstring)."""
    from scipy.ndimage import distance_transform_edt

    roi = result.in_roi
    if not roi.any():
        raise ValueError("the path-safety volume has no ROI voxel")
    _, nearest = distance_transform_edt(~roi, return_indices=True)
    values = result.values[tuple(nearest)].astype(np.float32)
    from ..scene import Volume

    return Volume(values, object_from_voxel=result.grid.world_from_voxel,
                  name=name or f"path safety ({result.kind.name}), view", patient_frame=patient_frame)


def _path(path, base: Path) -> str:
    path = Path(path).resolve()
    try:
        return os.path.relpath(path, base.resolve())
    except ValueError:
        return str(path)


def _toml_list(values) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def scene_text(scene_path, safety_path, kind: ValueKind, centre_world, *, roi_radius_mm: float = None,
               ct_path=None, area_path=None, preset: str = "traffic", opacity=OPACITY, view_radius_mm: float = 120.0,
               width: int = 384, height: int = 384, safe=None, unsafe=None, outside: float = -1.0, area_opacity: float = 0.25,
               label_meshes=(), label_opacity: float = LABEL_OPACITY) -> str:
    """The TOML text of the 3D view's scene file (module docstring).

    Parameters
    ----------
    scene_path : path
        Where the scene file will live (the other paths are written relative to its folder).
    safety_path : path
        The path-safety volume file to render (best :func:`view_volume`'s; ``glvol access path-safety``'s
        ``<kind>.nii.gz`` works too, with the false shell at the ROI's edge).
    kind : ValueKind
        Its value kind (the transfer function's direction and class thresholds).
    centre_world : (3,) mm
        What the camera looks at (the target's centroid), and the ROI sphere's centre.
    roi_radius_mm : float, optional
        The ROI sphere: the safety leaf's boundary (a sphere mesh of this radius); default the volume's box.
    ct_path, area_path : path, optional
        The CT volume file and the area-safety PLY.
    preset : "traffic" or "blue_yellow"
    opacity : (3,) float in [0, 1]
        Safe, medium, unsafe opacities (per smallest voxel edge of the path-safety volume).
    view_radius_mm : float
        Half the height the camera frames at the centre.
    width, height : int
    safe, unsafe : float, optional
        Class thresholds (required for the blocking kinds).
    outside : float
        The value outside the ROI (transparent).
    area_opacity : float
        The area-safety surface's opacity.
    label_meshes : sequence of LabelMesh
        Label surfaces (:func:`write_label_meshes`), each a translucent material leaf.
    label_opacity : float
        Their surfaces' opacity.
    """
    base = Path(scene_path).parent
    centre = validation.vector(centre_world, "view centre")
    radius = validation.number(view_radius_mm, "view radius", lo=0.0, lo_open=True, unit="mm")
    area_opacity = validation.number(area_opacity, "area-safety opacity", lo=0.0, hi=1.0)
    label_opacity = validation.number(label_opacity, "label-mesh opacity", lo=0.0, hi=1.0)
    fov = 30.0
    distance = radius / np.tan(np.radians(fov / 2.0))
    eye = centre + np.array([0.0, distance, 0.0])
    points = palette.transfer_points(kind, preset, opacity, safe, unsafe, outside)
    colours = palette.class_colours(preset)
    lines = [
        f'name = "path safety ({kind.name})"',
        'background = [0.0, 0.0, 0.0]',
        "",
        "[camera]",
        f"eye = {_toml_list(eye)}",
        f"target = {_toml_list(centre)}",
        "up = [0.0, 0.0, 1.0]",
        f"fov_y = {fov}",
        f"width = {int(width)}",
        f"height = {int(height)}",
        "",
        "[render]",
        "step_factor = 0.5",
        f"width = {int(width)}",
        f"height = {int(height)}",
        "",
        "[[lights]]",
        'kind = "headlight"',
        "",
        "[volumes.safety]",
        f'path = "{_path(safety_path, base)}"',
        "",
        "[transfer_functions.safety]",
        "points = [" + ", ".join(_toml_list(row) for row in points) + "]",
        "",
        "[objects.safety]",
        'volume = "safety"',
        'transfer_function = "safety"',
        "emission_only = true   # 6.2.4: emitted light, no lighting or shadowing",
    ]
    if roi_radius_mm is not None:
        r = validation.number(roi_radius_mm, "ROI radius", lo=0.0, lo_open=True, unit="mm")
        lines += [
            'boundary = "roi"',
            "",
            "[meshes.roi]   # the ROI sphere: path safety is computed only inside it",
            'primitive = "sphere"',
            f"radius = {r:.6g}",
            f"center = {_toml_list(centre)}",
            "subdivisions = 4",
        ]
    if ct_path is not None:
        lines += [
            "",
            "[volumes.ct]",
            f'path = "{_path(ct_path, base)}"',
            "",
            "[transfer_functions.bone]",
            'preset = "ct_bone"',
            "",
            "[transfer_functions.soft]",
            "points = [[-200, 0, 0, 0, 0], [-100, 0.75, 0.55, 0.45, 0.0], [100, 0.8, 0.6, 0.5, 0.004], "
            "[200, 0.8, 0.6, 0.5, 0.0]]",
            "",
            "[objects.bone]",
            'volume = "ct"',
            'transfer_function = "bone"',
            "shading = { ambient = 0.3, diffuse = 0.6, specular = 0.2, shininess = 20.0 }",
            "",
            "[objects.soft]",
            'volume = "ct"',
            'transfer_function = "soft"',
        ]
    if area_path is not None:
        lines += [
            "",
            "[meshes.area]",
            f'path = "{_path(area_path, base)}"',
            "",
            "[materials.area]",
            f"color = {_toml_list(colours[0])}",
            "extinction = 0.0",
            "[materials.area.surface]",
            f"color = {_toml_list(colours[0])}",
            f"opacity = {area_opacity:g}",
            "",
            "[objects.area]",
            'material = "area"',
            'boundary = "area"',
        ]
    for mesh in label_meshes:
        validation.instance(mesh, "label mesh", LabelMesh, "write them with glvol.access.view.write_label_meshes")
        lines += [
            "",
            f"[meshes.{mesh.name}]",
            f'path = "{_path(mesh.path, base)}"',
            "",
            f"[materials.{mesh.name}]",
            f"color = {_toml_list(mesh.colour)}",
            "extinction = 0.0",
            f"[materials.{mesh.name}.surface]",
            f"color = {_toml_list(mesh.colour)}",
            f"opacity = {label_opacity:g}",
            "",
            f"[objects.{mesh.name}]",
            f'material = "{mesh.name}"',
            f'boundary = "{mesh.name}"',
        ]
    return "\n".join(lines) + "\n"


def write_scene(scene_path, **kwargs) -> Path:
    """Write :func:`scene_text` to ``scene_path`` atomically; returns the path."""
    from ..io.files import atomic_output

    text = scene_text(scene_path, **kwargs)
    with atomic_output(scene_path, (".toml",)) as tmp:
        Path(tmp).write_text(text)
    return Path(scene_path)


def render_scene(scene_path, image_path, backend: str = None) -> dict:
    """Render a scene file to an image with the fragment-list renderer; returns its timings and stats."""
    import glvol

    from ..imageio import check_image_path

    check_image_path(image_path)
    setup = glvol.load_scene(scene_path).render_setup()
    renderer = glvol.FragmentListRenderer(setup.scene, setup.options, backend=backend)
    try:
        result = renderer.render(setup.camera)
        glvol.write_image(image_path, result.image, setup.scene.background)
    finally:
        renderer.release()
    return {"timings_ms": dict(result.timings_ms), "stats": {k: int(v) for k, v in result.stats.items()},
            "warnings": list(result.log)}
