"""2D multi-planar reconstruction with path and area safety (thesis 6.2.4, Fig. 6.1(b), 6.9).

"For 2D visualization, we display slices of the available datasets using cutting planes with the
desired orientations. The default layout uses axial, coronal, and sagittal orientations ... the
user can choose an arbitrary orientation." Each :class:`Plane` is sampled in world mm (every input
on its own grid): a grey volume (the CT, windowed), label maps (a translucent colour per label) and
the path-safety volume (its safety class in the colours of :mod:`glvol.access.palette`), and the
area-safety geometry is cut by the plane and drawn as thick lines:

* **where**: the segments where the plane cuts the extruded geometry's triangles
  (``trimesh.intersections.mesh_plane``);
* **direction**: "we project the geometry's normal vectors onto the desired cutting planes ... the
  projected normal vectors define the direction of the quads": each segment becomes a quad extruded
  from the contour along the vertex normals interpolated at its two ends and projected into the
  plane (so that neighbouring quads share their edges: a strip);
* **thickness**: "defined by the area safety information ... the upper limit for the line thickness
  [is] one centimeter in the patient coordinate system": the face's relative cluster weight
  (0 … 1) times :data:`MAX_LINE_MM` = 10 mm, at least one pixel;
* **colour**: "the same color scheme as for the three-dimensional path safety rendering", applied to
  the leeway: a safe cluster with ≥ 90 % of the largest cluster's volume is drawn in the safe colour,
  ≥ 50 % in the medium colour, smaller ones and unsafe faces (not extruded the full distance: a
  corner is unsafe) in the unsafe colour (the thesis's "thin red lines" for little leeway).

Orientations (the world is glvol's RAS+ patient frame, as NIfTI files give it), radiological:
axial seen from the feet (patient right on the image's left, anterior up), coronal seen from the
front (right on the left, superior up), sagittal seen from the patient's left (anterior on the left,
superior up). The oblique plane contains a needle trajectory (entry up) or the main axis of a safe
area (Fig. 6.9: "aligned with the direction of the main axis of one safe access area").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates

from .. import validation
from ..errors import AccessError
from . import classes, palette
from .area import AreaSafety
from .result import PathSafety
from .sampling import to_voxel, voxel_from_world

#: Upper limit of the area-safety line thickness in patient space, mm (6.2.4).
MAX_LINE_MM = 10.0

#: Default CT window (centre, width) in HU: soft tissue.
SOFT_TISSUE_WINDOW = (40.0, 400.0)

#: Orientations of the standard planes: (image right, image up) in the RAS+ world.
ORIENTATIONS = {
    "axial": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "coronal": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "sagittal": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
}


@dataclass(frozen=True)
class Plane:
    """A cutting plane and its image: pixel (row i, column j) lies at
    ``centre + (j − (W − 1)/2) · pixel · right + ((H − 1)/2 − i) · pixel · up`` (row 0 at the top).

    Attributes
    ----------
    name : str
    centre_world : (3,) mm
    right, up : (3,) orthonormal world directions
    width, height : int, pixels
    pixel_mm : float
    """

    name: str
    centre_world: np.ndarray
    right: np.ndarray
    up: np.ndarray
    width: int
    height: int
    pixel_mm: float

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.right, self.up)

    def points_world(self) -> np.ndarray:
        """(H, W, 3) world centres of the pixels."""
        j = (np.arange(self.width) - (self.width - 1) / 2.0) * self.pixel_mm
        i = ((self.height - 1) / 2.0 - np.arange(self.height)) * self.pixel_mm
        return (self.centre_world + i[:, None, None] * self.up + j[None, :, None] * self.right)

    def pixel_of(self, p_world: np.ndarray) -> np.ndarray:
        """(n, 2) (column, row) pixel coordinates of world points (projected onto the plane)."""
        d = np.atleast_2d(p_world) - self.centre_world
        col = d @ self.right / self.pixel_mm + (self.width - 1) / 2.0
        row = (self.height - 1) / 2.0 - d @ self.up / self.pixel_mm
        return np.stack([col, row], axis=1)


def plane(name: str, centre_world, right, up, size_mm: float = 160.0, pixel_mm: float = 0.5) -> Plane:
    """A square plane of side ``size_mm`` through ``centre_world``; ``up`` is orthogonalized to ``right``."""
    c = validation.vector(centre_world, f"{name} plane centre")
    r = validation.vector(right, f"{name} plane right")
    u = validation.vector(up, f"{name} plane up")
    size = validation.number(size_mm, "plane size", lo=0.0, lo_open=True, unit="mm")
    px = validation.number(pixel_mm, "pixel size", lo=0.0, lo_open=True, unit="mm")
    r = r / np.linalg.norm(r)
    u = u - (u @ r) * r
    if np.linalg.norm(u) < 1e-9:
        raise AccessError(f"{name} plane: its up direction is parallel to its right direction")
    u = u / np.linalg.norm(u)
    n = max(1, int(round(size / px)))
    if n > 8192:
        raise AccessError(f"{name} plane: {n} x {n} pixels ({size:g} mm at {px:g} mm); raise the pixel size")
    return Plane(name, c, r, u, n, n, px)


def standard_planes(centre_world, size_mm: float = 160.0, pixel_mm: float = 0.5) -> dict:
    """Axial, coronal and sagittal planes through a point (module docstring's orientations)."""
    return {name: plane(name, centre_world, r, u, size_mm, pixel_mm) for name, (r, u) in ORIENTATIONS.items()}


def _in_plane_axis(direction: np.ndarray) -> np.ndarray:
    """The standard image axis (−x, −y, +z) most orthogonal to ``direction``."""
    candidates = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    return candidates[int(np.argmin(np.abs(candidates @ direction)))]


def trajectory_plane(entry_world, target_world, size_mm: float = 160.0, pixel_mm: float = 0.5,
                     name: str = "oblique") -> Plane:
    """The oblique plane along a needle: through the target point, the entry straight up."""
    e = validation.vector(entry_world, "entry point")
    t = validation.vector(target_world, "target point")
    d = e - t
    if np.linalg.norm(d) <= 0:
        raise AccessError("the entry point and the target point coincide; a needle needs two distinct points")
    up = d / np.linalg.norm(d)
    right = _in_plane_axis(up)
    return plane(name, t, right - (right @ up) * up, up, size_mm, pixel_mm)


def area_plane(area: AreaSafety, cluster: int = 0, size_mm: float = 160.0, pixel_mm: float = 0.5,
               name: str = "oblique") -> Plane:
    """The oblique plane along the main axis of a safe area (Fig. 6.9): through the ellipsoid's centre and
    the cluster's deepest vertex (:meth:`AreaSafety.deepest_vertex`; a cluster all around the target: the
    ellipsoid's main axis)."""
    centre = area.ellipsoid.centre_world
    member = area.cluster == validation.integer(cluster, "cluster", lo=0)
    if member.all():
        axis = area.ellipsoid.axes[:, 0]
    else:
        axis = area.base_world[area.deepest_vertex(cluster)] - centre
    return trajectory_plane(centre + axis / np.linalg.norm(axis), centre, size_mm, pixel_mm, name)


def sample(data: np.ndarray, world_from_voxel: np.ndarray, points_world: np.ndarray, order: int = 1) -> np.ndarray:
    """A grid at world points: trilinear (order 1) or nearest (order 0, labels); NaN outside the grid.

    Returns
    -------
    float64 array of the points' leading shape
    """
    shape = points_world.shape[:-1]
    q = to_voxel(voxel_from_world(world_from_voxel), points_world.reshape(-1, 3)).T
    n = np.asarray(data.shape)[:, None]
    inside = np.all((q >= -0.5) & (q <= n - 0.5), axis=0)
    out = np.full(q.shape[1], np.nan)
    if order == 0:
        idx = np.clip(np.rint(q[:, inside]).astype(np.int64), 0, n - 1)
        out[inside] = data[idx[0], idx[1], idx[2]]
    elif inside.any():  # only the block of the grid the plane crosses, in its own dtype
        qi = q[:, inside]
        lo = np.clip(np.floor(qi.min(axis=1)).astype(np.int64), 0, n[:, 0] - 1)
        hi = np.clip(np.ceil(qi.max(axis=1)).astype(np.int64) + 1, 1, n[:, 0])
        block = data[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        out[inside] = map_coordinates(block, qi - lo[:, None], order=1, mode="nearest", output=np.float64)
    return out.reshape(shape)


def label_colours(labels: np.ndarray) -> np.ndarray:
    """(n, 3) a fixed colour per label value (golden-angle hues; 0 is background)."""
    import colorsys

    hues = (np.asarray(labels, dtype=np.float64) * 0.618033988749895) % 1.0
    return np.array([colorsys.hsv_to_rgb(h, 0.55, 0.95) for h in hues]).reshape(-1, 3)


@dataclass(frozen=True)
class Layers:
    """What an MPR slice shows; every field optional.

    Attributes
    ----------
    grey : (data, world_from_voxel) or None
        A grey-value volume (the CT), windowed by ``window`` = (centre, width).
    labels : list of (data, world_from_voxel)
        Label maps, each label a translucent colour (``label_opacity``).
    safety : PathSafety or None
        Its classes in ``preset``'s colours (``safety_opacity``; NaN outside the ROI: none).
    area : AreaSafety or None
        Cut and drawn as thick lines (module docstring).
    trajectory : ((3,), (3,)) or None
        A needle (entry, target), drawn where it lies near the plane.
    """

    grey: tuple = None
    labels: tuple = ()
    safety: PathSafety = None
    area: AreaSafety = None
    trajectory: tuple = None
    window: tuple = SOFT_TISSUE_WINDOW
    preset: str = "traffic"
    label_opacity: float = 0.3
    safety_opacity: float = 0.45
    safe_threshold: float = None
    unsafe_threshold: float = None


def blend(rgb: np.ndarray, colour: np.ndarray, alpha) -> np.ndarray:
    """``(1 − α) rgb + α colour`` per pixel (α an (H, W) array or a number)."""
    a = np.asarray(alpha, dtype=np.float64)
    a = a[..., None] if a.ndim == 2 else a
    return (1.0 - a) * rgb + a * colour


def render_slice(p: Plane, layers: Layers) -> np.ndarray:
    """One MPR slice as (H, W, 3) float RGB in [0, 1] (module docstring)."""
    points = p.points_world()
    rgb = np.zeros((p.height, p.width, 3))
    if layers.grey is not None:
        centre, width = layers.window
        g = sample(*layers.grey, points, order=1)
        g = np.clip((g - (centre - width / 2.0)) / width, 0.0, 1.0)
        rgb = np.repeat(np.nan_to_num(g, nan=0.0)[..., None], 3, axis=2)
    for data, m in layers.labels:
        lab = sample(data, m, points, order=0)
        present = np.nan_to_num(lab, nan=0.0).astype(np.int64)
        values = np.unique(present)
        values = values[values != 0]
        if len(values):
            table = np.zeros((int(values.max()) + 1, 3))
            table[values] = label_colours(values)
            rgb = blend(rgb, table[present], np.where(present > 0, layers.label_opacity, 0.0))
    if layers.safety is not None:
        r = layers.safety
        # the ROI voxels only: the value over the share of the trilinear weight on them, shown where it is >= 1/2
        w = np.nan_to_num(sample(r.in_roi.astype(np.float32), r.grid.world_from_voxel, points, order=1), nan=0.0)
        v = sample(r.filled(0.0), r.grid.world_from_voxel, points, order=1) / np.maximum(w, 0.5)
        v[w < 0.5] = np.nan
        c = palette.classes_of(r.kind, v, layers.safe_threshold, layers.unsafe_threshold)
        colours = palette.class_colours(layers.preset)
        rgb = blend(rgb, colours[np.clip(c, 0, 2)], np.where(c >= 0, layers.safety_opacity, 0.0))
    rgb = np.clip(rgb, 0.0, 1.0)
    if layers.area is not None:
        rgb = draw_area_contour(rgb, p, layers.area, layers.preset)
    if layers.trajectory is not None:
        rgb = draw_trajectory(rgb, p, *layers.trajectory)
    return rgb


def contour_segments(p: Plane, area: AreaSafety) -> tuple:
    """The plane's cut through the area-safety geometry: (n, 2, 3) segments and their (n,) faces."""
    import trimesh

    mesh = trimesh.Trimesh(area.vertices_world, area.faces, process=False)
    segments, faces = trimesh.intersections.mesh_plane(mesh, p.normal, p.centre_world, return_faces=True)
    return np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3), np.asarray(faces, dtype=np.int64)


def leeway_classes(weights: np.ndarray, safe: np.ndarray) -> np.ndarray:
    """Colour class of a contour segment from its relative cluster weight (module docstring)."""
    w = 100.0 * np.asarray(weights, dtype=np.float64)
    c = np.where(w >= classes.SVV_SAFE, classes.SAFE, np.where(w >= classes.SVV_UNSAFE, classes.MEDIUM, classes.UNSAFE))
    return np.where(safe, c, classes.UNSAFE)


def line_quads(p: Plane, area: AreaSafety, segments: np.ndarray, faces: np.ndarray) -> tuple:
    """The thick lines of a cut: (n, 4, 2) pixel quads and their (n,) colour classes."""
    corners = area.faces[faces]  # (n, 3)
    safe = area.safe[corners].all(axis=1)
    weight = np.where(safe, area.weight[corners].min(axis=1), 0.0)
    thickness_px = np.maximum(weight * MAX_LINE_MM / p.pixel_mm, 1.0)
    a, b = p.pixel_of(segments[:, 0]), p.pixel_of(segments[:, 1])
    along = b - a
    perpendicular = np.stack([-along[:, 1], along[:, 0]], axis=1)
    centre = p.pixel_of(area.ellipsoid.centre_world[None, :])[0]
    outward = np.sign(np.einsum("ij,ij->i", perpendicular, 0.5 * (a + b) - centre))[:, None] * perpendicular
    offsets = []
    for end in (0, 1):  # the vertex normals interpolated at each end: neighbouring quads share their edges
        n = np.einsum("ij,ijk->ik", _barycentric(segments[:, end], area.vertices_world[corners]),
                      area.normals_world[corners])
        d = np.stack([n @ p.right, -(n @ p.up)], axis=1)  # the projected normal in (column, row)
        weak = np.linalg.norm(d, axis=1) < 0.2 * np.maximum(np.linalg.norm(n, axis=1), 1e-12)  # cut face-on
        d[weak] = outward[weak]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        offsets.append(d * thickness_px[:, None])
    quads = np.stack([a, b, b + offsets[1], a + offsets[0]], axis=1)
    return quads, leeway_classes(weight, safe)


def _barycentric(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) barycentric weights of (n, 3) points in (n, 3, 3) triangles (projected onto their planes)."""
    v0, v1 = triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    v2 = points - triangles[:, 0]
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) > 0, den, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, 1.0)


def draw_area_contour(rgb: np.ndarray, p: Plane, area: AreaSafety, preset: str = "traffic") -> np.ndarray:
    """Draw the area-safety contour's thick lines onto an RGB image (thinnest last, so that thin red
    lines of little leeway stay visible over thick ones)."""
    import cv2

    segments, faces = contour_segments(p, area)
    if not len(segments):
        return rgb
    quads, code = line_quads(p, area, segments, faces)
    colours = palette.class_colours(preset)
    out = np.ascontiguousarray((rgb * 255.0).round().astype(np.uint8))
    shift = 4
    size = np.linalg.norm(quads[:, 2] - quads[:, 1], axis=1)
    for k in np.argsort(-size, kind="stable"):
        pts = np.round((quads[k] + 0.5) * (1 << shift) - 0.5).astype(np.int32)
        colour = tuple(int(round(255 * c)) for c in colours[code[k]])
        cv2.fillConvexPoly(out, pts, colour, lineType=cv2.LINE_AA, shift=shift)
        cv2.polylines(out, [pts[:2]], False, colour, 1, lineType=cv2.LINE_AA, shift=shift)
    return out.astype(np.float64) / 255.0


def draw_trajectory(rgb: np.ndarray, p: Plane, entry, target, near_mm: float = 2.0) -> np.ndarray:
    """The needle as a white line where it lies within ``near_mm`` of the plane, and its target as a dot."""
    import cv2

    e, t = np.asarray(entry, dtype=np.float64), np.asarray(target, dtype=np.float64)
    s = np.linspace(0.0, 1.0, 200)
    pts = t + s[:, None] * (e - t)
    near = np.abs((pts - p.centre_world) @ p.normal) <= near_mm
    out = np.ascontiguousarray((rgb * 255.0).round().astype(np.uint8))
    px = np.round(p.pixel_of(pts) * 16).astype(np.int32)
    for k in range(len(s) - 1):
        if near[k] and near[k + 1]:
            cv2.line(out, tuple(px[k]), tuple(px[k + 1]), (255, 255, 255), 1, lineType=cv2.LINE_AA, shift=4)
    if near[0]:
        cv2.circle(out, tuple(px[0]), 3 * 16, (255, 255, 255), 1, lineType=cv2.LINE_AA, shift=4)
    return out.astype(np.float64) / 255.0


def write_slice(path, rgb: np.ndarray) -> None:
    """Write an RGB slice as PNG (atomic, through :func:`glvol.imageio.write_image`)."""
    from ..imageio import write_image

    rgba = np.concatenate([rgb, np.ones(rgb.shape[:2] + (1,))], axis=2)
    write_image(path, rgba)
