"""Area safety (thesis 6.2.3): how much leeway each safe access area around the target offers.

The thesis's five steps, as written here:

1. **Approximate the target by an ellipsoid** whose axes are the principal axes of the tumor voxel
   coordinates (PCA). A solid ellipsoid of semi-axis a has variance a²/5 along that axis, so
   a_i = √(5 λ_i) for the eigenvalues λ_i of the covariance. The covariance is that of the target as
   a *solid* (each voxel a box, adding the box's own second moment M Mᵀ / 12, M the voxel's edges):
   a one-voxel target gets a small sphere of the voxel's volume (√(5/12) h ≈ 0.65 h) and a target
   one voxel thick a flat ellipsoid half a voxel thick, instead of a degenerate PCA (:func:`target_ellipsoid`).
2. **Tessellate it on a regular spherical grid** ("the angular distances between the vertices ... are
   equal in both angular directions"): r polar intervals and 2r azimuthal ones, one vertex per pole;
   r is the smallest for which every edge of the *fully extruded* geometry is no longer than the
   output spacing (:func:`rings_for`).
3. **Extrude every vertex along its normal** until ``distance_mm`` or the first unsafe point: where
   a path-safety volume says unsafe (SVV below a threshold, or a blocking kind above one:
   :func:`path_safety_criterion`), or where the blocking value b exceeds a threshold
   (:func:`blocking_criterion`, the thesis's "fast preview"). The march steps half the criterion's
   spacing; the stop is then found to 1/64 of a step by bisection.
4. **Classify and cluster**: a vertex extruded the full distance is *safe*, any other *unsafe*;
   the safe clusters are the connected components of the safe vertices along mesh edges.
5. **Weight**: each cluster's volume — the solid between its ellipsoid patch and its extruded patch,
   closed by side walls along the patch's border — by the divergence theorem,
   V = (1/6) Σ_t x₀·(x₁ × x₂) over its watertight triangles (Alyassin et al., thesis ref. [7];
   :func:`glvol.scene.mesh.signed_volume`), stored with every vertex of the cluster, absolute (mm³)
   and relative to the largest cluster (Table 6.2's "relative area safety").

The result is written as PLY (:meth:`AreaSafety.save_ply`) with per-vertex attributes ``safety_class``
(0 safe, 2 unsafe: the codes of :mod:`glvol.access.classes`), ``cluster`` (−1 for unsafe vertices),
``weight`` (relative cluster volume, 0 … 1), ``cluster_volume_mm3``, ``extrusion_mm`` and the vertex
normals (the extrusion directions; the MPR's thick lines follow them, 6.3 "Rendering").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import AccessError, ValidationError
from ..scene.mesh import signed_volume
from . import classes
from .blocking import BlockingField
from .result import PathSafety
from .sampling import spacing_of, to_voxel, trilinear, voxel_from_world
from .target import Target

#: Default extrusion distance for the blocking-value criterion, mm (the path-safety criterion
#: defaults to the largest distance that stays inside the ROI sphere).
DISTANCE_MM = 50.0

#: Default threshold of the blocking-value criterion: b above it is unsafe (a tenth of the most
#: vulnerable passable tissue's weight, reached inside the outer band of every blocker's margin).
BLOCKING_THRESHOLD = 0.1

#: Refuse tessellations with more vertices than this (a tiny spacing or a huge distance).
MAX_VERTICES = 2_000_000

#: Bisection steps that locate the first unsafe point between two march samples (1/2^6 of a step).
BISECTIONS = 6

#: Points sampled per chunk while marching.
MARCH_CHUNK = 1 << 20

SAFE, UNSAFE = classes.SAFE, classes.UNSAFE


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """An ellipsoid x = centre + axes · diag(semi_axes) · u for unit vectors u.

    Attributes
    ----------
    centre_world : (3,) float64, mm
    axes : (3, 3) float64
        Orthonormal principal directions (columns), largest semi-axis first.
    semi_axes_mm : (3,) float64
    """

    centre_world: np.ndarray
    axes: np.ndarray
    semi_axes_mm: np.ndarray

    @property
    def volume_mm3(self) -> float:
        return float(4.0 / 3.0 * np.pi * np.prod(self.semi_axes_mm))

    def points(self, unit: np.ndarray) -> np.ndarray:
        """(n, 3) surface points for (n, 3) unit vectors."""
        return self.centre_world + (unit * self.semi_axes_mm) @ self.axes.T

    def normals(self, unit: np.ndarray) -> np.ndarray:
        """(n, 3) outward unit normals at :meth:`points` (∇ of |diag(1/a) Rᵀ (x − c)|²)."""
        n = (unit / self.semi_axes_mm) @ self.axes.T
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def unit_of(self, p_world: np.ndarray) -> np.ndarray:
        """(n, 3) ellipsoid coordinates: |u| = 1 on the surface, < 1 inside."""
        return ((np.atleast_2d(p_world) - self.centre_world) @ self.axes) / self.semi_axes_mm


def target_ellipsoid(target: Target) -> Ellipsoid:
    """The PCA ellipsoid of a target's voxels (6.2.3; module docstring, step 1)."""
    validation.instance(target, "target", Target, "build one with target_from_mask")
    x = target.voxels_world - target.centroid_world
    edges = target.world_from_voxel[:3, :3]
    covariance = x.T @ x / len(x) + edges @ edges.T / 12.0  # the voxels as solid boxes: never singular
    eigenvalues, vectors = np.linalg.eigh(covariance)
    order = np.argsort(eigenvalues)[::-1]
    vectors = vectors[:, order]
    if np.linalg.det(vectors) < 0:  # a right-handed frame keeps the tessellation outward
        vectors[:, 2] = -vectors[:, 2]
    return Ellipsoid(target.centroid_world.copy(), vectors, np.sqrt(5.0 * eigenvalues[order]))


def sphere_grid(rings: int) -> tuple:
    """The regular spherical grid of step 2: unit vertices and outward triangles.

    Parameters
    ----------
    rings : int >= 2
        Polar intervals; the azimuth has 2 · rings (equal angular steps π / rings in both directions).

    Returns
    -------
    unit : (2 + (rings − 1) · 2 rings, 3) float64
        North pole first, then the rings from north to south (azimuth fastest), then the south pole.
    faces : (4 rings (rings − 1), 3) int64
        Counter-clockwise seen from outside.
    """
    rings = validation.integer(rings, "rings", lo=2)
    m = 2 * rings
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2.0 * np.pi * np.arange(m) / m
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    unit = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    south = len(unit) - 1
    j = np.arange(m)
    k = (j + 1) % m
    faces = [np.stack([np.zeros(m, dtype=np.int64), 1 + j, 1 + k], axis=1)]
    for i in range(rings - 2):
        a, b = 1 + i * m + j, 1 + i * m + k
        c, d = a + m, b + m
        faces += [np.stack([a, c, d], axis=1), np.stack([a, d, b], axis=1)]
    last = 1 + (rings - 2) * m
    faces.append(np.stack([np.full(m, south), last + k, last + j], axis=1))
    return unit, np.vstack(faces).astype(np.int64)


def _edges(faces: np.ndarray) -> np.ndarray:
    """(k, 2) undirected edges of a triangle list."""
    pairs = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(pairs, axis=0)


def rings_for(ellipsoid: Ellipsoid, distance_mm: float, spacing_mm: float, max_vertices: int = MAX_VERTICES) -> int:
    """The coarsest grid whose fully extruded edges are all <= ``spacing_mm`` (6.2.3, step 2).

    Raises
    ------
    ValidationError
        More than ``max_vertices`` vertices would be needed.
    """
    h = validation.number(spacing_mm, "spacing_mm", lo=0.0, lo_open=True, unit="mm")
    reach = float(ellipsoid.semi_axes_mm.max()) + distance_mm
    rings = max(2, int(np.ceil(np.pi * reach / h)))
    while True:
        if 2 + (rings - 1) * 2 * rings > max_vertices:
            raise ValidationError(f"area safety needs more than {max_vertices} vertices for edges <= {h:g} mm at "
                                  f"{distance_mm:g} mm from the target; raise the spacing or lower the distance")
        unit, faces = sphere_grid(rings)
        outer = ellipsoid.points(unit) + distance_mm * ellipsoid.normals(unit)
        e = _edges(faces)
        longest = float(np.max(np.linalg.norm(outer[e[:, 0]] - outer[e[:, 1]], axis=1)))
        if longest <= h:
            return rings
        rings = int(np.ceil(rings * max(1.02, longest / h)))


@dataclass(frozen=True, eq=False)
class Criterion:
    """Where a point stops being safe, for the extrusion (6.2.3, footnote: "can be varied").

    Attributes
    ----------
    name : str
        For messages and summaries.
    unsafe : callable((n, 3) world mm) -> (n,) bool
    step_mm : float
        March step (half the spacing the criterion is sampled on).
    spacing_mm : float
        The output spacing the tessellation's edges must not exceed.
    largest_distance : callable(centre (3,), radius) -> float, or None
        The longest extrusion from any point of the ball (centre, radius) that stays where the
        criterion is defined (None: unlimited).
    """

    name: str
    unsafe: object
    step_mm: float
    spacing_mm: float
    largest_distance: object = None


def path_safety_criterion(result: PathSafety, threshold: float = None) -> Criterion:
    """Unsafe where a path-safety volume crosses ``threshold`` (sampled trilinearly in world mm).

    Parameters
    ----------
    result : PathSafety
    threshold : float, optional
        SVV (safe is high): unsafe below it, default :data:`glvol.access.classes.SVV_SAFE` (90 %: a
        point stops being safe as it leaves the safe class). Other kinds (safe is low): unsafe above
        it; required (they have no natural scale).
    """
    validation.instance(result, "path safety", PathSafety, "compute one with glvol.access.gpu.path_safety")
    if threshold is None:
        if not result.kind.safe_is_high:
            raise ValidationError(f"the area-safety criterion on {result.kind.name.upper()} needs a threshold "
                                  f"({result.kind.unit}); only SVV has a default ({classes.SVV_SAFE:g} %)")
        threshold = classes.SVV_SAFE
    threshold = validation.number(threshold, "path-safety threshold", lo=0.0)
    grid = result.grid
    from_world = voxel_from_world(grid.world_from_voxel)
    h = float(np.min(spacing_of(grid.world_from_voxel)))
    high = result.kind.safe_is_high

    def unsafe(p):
        v = trilinear(result.values, to_voxel(from_world, p))
        if np.isnan(v).any():
            raise AccessError(f"area-safety extrusion left the path-safety ROI ({grid.radius_mm:g} mm around "
                              f"[{', '.join(f'{c:.1f}' for c in grid.centre_world)}]); lower the distance")
        return v < threshold if high else v > threshold

    def largest(centre, radius):
        # every trilinear stencil (a cell, up to √3 h across) must lie in the ROI sphere
        reach = float(np.linalg.norm(np.asarray(centre) - grid.centre_world)) + radius
        return float(grid.radius_mm - reach - np.sqrt(3.0) * h * 1.01)

    op = "<" if high else ">"
    return Criterion(f"{result.kind.name} {op} {threshold:g}", unsafe, 0.5 * h, h, largest)


def blocking_criterion(field: BlockingField, threshold: float = BLOCKING_THRESHOLD, target: Target = None,
                       spacing_mm: float = None) -> Criterion:
    """Unsafe where the blocking value b exceeds ``threshold`` (6.2.3's fast preview).

    Parameters
    ----------
    field : BlockingField
    threshold : float, default 0.1
        Dimensionless level weight (glvol.access.levels).
    target : Target, optional
        Inside it nothing blocks (b · (1 − I_T), as the rays count it: ``AccessCase.clear_target``).
    spacing_mm : float, optional
        Tessellation edge bound; default the field's smallest spacing.
    """
    validation.instance(field, "blocking field", BlockingField, "build one with glvol.access.blocking_field")
    threshold = validation.number(threshold, "blocking threshold", lo=0.0)
    validation.instance(target, "target", Target, "build one with target_from_mask", optional=True)
    h = float(np.min(field.spacing))
    spacing = h if spacing_mm is None else validation.number(spacing_mm, "spacing_mm", lo=0.0, lo_open=True, unit="mm")

    def unsafe(p):
        b = field.sample(p)
        if target is not None:
            b = np.where(target.contains(p), 0.0, b)
        return b > threshold

    return Criterion(f"b > {threshold:g}", unsafe, 0.5 * h, spacing, None)


@dataclass(frozen=True, eq=False)
class AreaSafety:
    """The area-safety geometry: the extruded ellipsoid with its classes, clusters and weights.

    Attributes
    ----------
    base_world : (n, 3) float64
        The ellipsoid's vertices.
    normals_world : (n, 3) float64
        Extrusion directions (the ellipsoid's unit normals).
    extrusion_mm : (n,) float64
        How far each vertex got (``distance_mm`` when safe).
    faces : (f, 3) int64
        Outward triangles (the same for the ellipsoid and the extruded geometry).
    distance_mm : float
    cluster : (n,) int64
        Safe cluster of each vertex, −1 for unsafe vertices; clusters numbered by falling volume.
    cluster_volumes_mm3 : (k,) float64
        Volume of each cluster's solid (largest first).
    criterion : str
    ellipsoid : Ellipsoid
        The target's ellipsoid (read back from a PLY file: refitted to the base vertices, :func:`fit_ellipsoid`).
    """

    base_world: np.ndarray
    normals_world: np.ndarray
    extrusion_mm: np.ndarray
    faces: np.ndarray
    distance_mm: float
    cluster: np.ndarray
    cluster_volumes_mm3: np.ndarray
    criterion: str = ""
    ellipsoid: Ellipsoid = None

    @property
    def vertices_world(self) -> np.ndarray:
        """(n, 3) the extruded vertices: the area-safety geometry."""
        return self.base_world + self.extrusion_mm[:, None] * self.normals_world

    @property
    def safe(self) -> np.ndarray:
        return self.cluster >= 0

    @property
    def safety_class(self) -> np.ndarray:
        """(n,) uint8: :data:`SAFE` (extruded the full distance) or :data:`UNSAFE`."""
        return np.where(self.safe, SAFE, UNSAFE).astype(np.uint8)

    @property
    def cluster_volume_mm3(self) -> np.ndarray:
        """(n,) the volume of each vertex's cluster, 0 for unsafe vertices."""
        out = np.zeros(len(self.cluster))
        out[self.safe] = self.cluster_volumes_mm3[self.cluster[self.safe]]
        return out

    @property
    def weight(self) -> np.ndarray:
        """(n,) each vertex's cluster volume over the largest cluster's (0 … 1; 0 for unsafe vertices)."""
        largest = float(self.cluster_volumes_mm3.max()) if len(self.cluster_volumes_mm3) else 0.0
        return self.cluster_volume_mm3 / largest if largest > 0 else np.zeros(len(self.cluster))

    def cluster_solid(self, c: int) -> tuple:
        """(vertices, faces) of cluster ``c``'s closed solid: the extruded patch, the ellipsoid patch
        reversed and side walls along the patch's border (watertight; outward)."""
        return cluster_solid(self.base_world, self.vertices_world, self.faces, self.cluster == c)

    def deepest_vertex(self, c: int) -> int:
        """The vertex of cluster ``c`` farthest (on the ellipsoid) from every vertex outside it: the middle
        of the safe area, where a needle has the most leeway around it."""
        from scipy.spatial import cKDTree

        member = self.cluster == validation.integer(c, "cluster", lo=0)
        if not member.any():
            raise AccessError(f"no safe cluster {c} (the area-safety geometry has {len(self.cluster_volumes_mm3)})")
        if member.all():
            return int(np.flatnonzero(member)[0])
        distance, _ = cKDTree(self.base_world[~member]).query(self.base_world[member])
        return int(np.flatnonzero(member)[int(np.argmax(distance))])

    def summary(self) -> dict:
        return {"vertices": int(len(self.cluster)), "faces": int(len(self.faces)), "distance_mm": self.distance_mm,
                "criterion": self.criterion, "safe_vertices": int(self.safe.sum()),
                "clusters": int(len(self.cluster_volumes_mm3)),
                "cluster_volumes_mm3": [float(v) for v in self.cluster_volumes_mm3],
                "ellipsoid": None if self.ellipsoid is None else {
                    "centre_mm": [float(v) for v in self.ellipsoid.centre_world],
                    "semi_axes_mm": [float(v) for v in self.ellipsoid.semi_axes_mm],
                    "axes": [[float(v) for v in row] for row in self.ellipsoid.axes.T]}}

    def to_trimesh(self):
        """A trimesh of the extruded geometry with the vertex attributes of the PLY file."""
        import trimesh

        mesh = trimesh.Trimesh(self.vertices_world, self.faces, process=False)
        mesh.vertex_normals = self.normals_world
        mesh.vertex_attributes.update({
            "safety_class": self.safety_class, "cluster": self.cluster.astype(np.int32),
            "weight": self.weight.astype(np.float32), "cluster_volume_mm3": self.cluster_volume_mm3.astype(np.float32),
            "extrusion_mm": self.extrusion_mm.astype(np.float32)})
        return mesh

    def save_ply(self, path) -> None:
        """Write the geometry as binary PLY with its vertex attributes, atomically."""
        import trimesh

        from ..io.files import atomic_output

        data = trimesh.exchange.ply.export_ply(self.to_trimesh(), encoding="binary", vertex_normal=True)
        with atomic_output(path, (".ply",)) as tmp:
            tmp.write_bytes(data)


def cluster_solid(base: np.ndarray, outer: np.ndarray, faces: np.ndarray, member: np.ndarray) -> tuple:
    """The closed layer between a patch of the ellipsoid and its extrusion (module docstring, step 5).

    Parameters
    ----------
    base, outer : (n, 3) float64
        Ellipsoid and extruded vertices.
    faces : (f, 3) int64, outward
    member : (n,) bool
        The patch's vertices; its faces are those with all three corners in it.

    Returns
    -------
    vertices : (2n, 3)
        ``outer`` then ``base``.
    faces : (t, 3) int64, outward
    """
    n = len(base)
    patch = faces[member[faces].all(axis=1)]
    if not len(patch):
        return np.vstack([outer, base]), np.zeros((0, 3), dtype=np.int64)
    directed = patch[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    border = directed[counts[inverse.reshape(-1)] == 1]  # (e, 2) a -> b as the outer patch traverses it
    a, b = border[:, 0], border[:, 1]
    walls = np.vstack([np.stack([b, a, a + n], axis=1), np.stack([b, a + n, b + n], axis=1)])
    solid = np.vstack([patch, patch[:, ::-1] + n, walls])
    return np.vstack([outer, base]), solid.astype(np.int64)


def _march(criterion: Criterion, base: np.ndarray, normals: np.ndarray, distance: float) -> np.ndarray:
    """How far each vertex can be extruded before the first unsafe point (<= distance)."""
    k = max(1, int(np.ceil(distance / criterion.step_mm - 1e-9)))
    t = np.linspace(0.0, distance, k + 1)  # t[0] = 0: a vertex already unsafe on the ellipsoid stays there
    out = np.full(len(base), distance)
    rows = max(1, MARCH_CHUNK // len(t))
    for i0 in range(0, len(base), rows):
        p0, n0 = base[i0:i0 + rows], normals[i0:i0 + rows]
        points = p0[:, None, :] + t[None, :, None] * n0[:, None, :]
        bad = criterion.unsafe(points.reshape(-1, 3)).reshape(len(p0), len(t))
        hit = bad.any(axis=1)
        first = np.argmax(bad, axis=1)
        stop = np.where(hit, t[first], distance)
        # bisection between the last safe sample and the first unsafe one
        refine = hit & (first > 0)
        lo, hi = t[np.maximum(first - 1, 0)][refine], t[first][refine]
        pr, nr = p0[refine], n0[refine]
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            bad_mid = criterion.unsafe(pr + mid[:, None] * nr)
            hi, lo = np.where(bad_mid, mid, hi), np.where(bad_mid, lo, mid)
        stop[refine] = lo
        out[i0:i0 + len(p0)] = stop
    return out


def area_safety(target: Target, criterion: Criterion, distance_mm: float = None, *, rings: int = None,
                max_vertices: int = MAX_VERTICES) -> AreaSafety:
    """The area-safety geometry of a target under a safety criterion (thesis 6.2.3).

    Parameters
    ----------
    target : Target
    criterion : Criterion
        :func:`path_safety_criterion` or :func:`blocking_criterion`.
    distance_mm : float, optional
        The fixed extrusion distance. Default: for a path-safety criterion the largest that keeps
        every extruded vertex in the ROI sphere; else :data:`DISTANCE_MM`.
    rings : int, optional
        The spherical grid's polar intervals (default :func:`rings_for` the criterion's spacing).
    max_vertices : int

    Raises
    ------
    ValidationError
        ``distance_mm`` reaches outside the path-safety ROI, or the tessellation is too fine.
    glvol.errors.AccessError
        The target's ellipsoid does not fit inside the path-safety ROI.
    """
    validation.instance(criterion, "criterion", Criterion, "use path_safety_criterion or blocking_criterion")
    ellipsoid = target_ellipsoid(target)
    largest = None
    if criterion.largest_distance is not None:
        # the ellipsoid lies in the ball of its largest semi-axis around its centre (the ROI's centre when
        # the path safety was computed for this target: then the bound is exact, at the axis' tip)
        largest = criterion.largest_distance(ellipsoid.centre_world, float(ellipsoid.semi_axes_mm.max()))
        if largest <= 0:
            raise AccessError(f"the target's ellipsoid (semi-axes {np.round(ellipsoid.semi_axes_mm, 1).tolist()} mm) "
                              "does not fit inside the path-safety ROI; compute path safety with a larger ROI radius")
    if distance_mm is None:
        distance_mm = DISTANCE_MM if largest is None else largest
    distance_mm = validation.number(distance_mm, "distance_mm", lo=0.0, lo_open=True, unit="mm")
    if largest is not None and distance_mm > largest + 1e-9:
        raise ValidationError(f"distance_mm = {distance_mm:g} mm leaves the path-safety ROI; at most {largest:.2f} mm "
                              "here (or compute path safety with a larger ROI radius)")
    if rings is None:
        rings = rings_for(ellipsoid, distance_mm, criterion.spacing_mm, max_vertices)
    unit, faces = sphere_grid(rings)
    base, normals = ellipsoid.points(unit), ellipsoid.normals(unit)
    extrusion = _march(criterion, base, normals, distance_mm)
    safe = extrusion >= distance_mm
    cluster, volumes = _clusters(base, normals, distance_mm, faces, safe)
    return AreaSafety(base, normals, extrusion, faces, float(distance_mm), cluster, volumes, criterion.name, ellipsoid)


def _clusters(base, normals, distance, faces, safe) -> tuple:
    """Connected components of the safe vertices and their solids' volumes, numbered by falling volume."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(base)
    e = _edges(faces)
    e = e[safe[e[:, 0]] & safe[e[:, 1]]]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    label = np.where(safe, label, -1)
    ids = np.unique(label[safe])
    outer = base + distance * normals
    volumes = np.array([signed_volume(*cluster_solid(base, outer, faces, label == c)) for c in ids])
    order = np.argsort(-volumes, kind="stable")
    remap = np.full(int(label.max()) + 2, -1, dtype=np.int64)
    remap[ids[order]] = np.arange(len(ids))
    return remap[label], volumes[order]


def load_area_safety(path) -> AreaSafety:
    """An :class:`AreaSafety` read back from a PLY file written by :meth:`AreaSafety.save_ply`."""
    import trimesh

    from ..errors import GlvolError

    try:
        mesh = trimesh.load(str(path), file_type="ply", process=False, force="mesh")
        raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
        names = raw.dtype.names
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise GlvolError(f"{path}: cannot read an area-safety PLY ({exc})") from exc
    wanted = ("cluster", "cluster_volume_mm3", "extrusion_mm", "nx", "ny", "nz")
    missing = [w for w in wanted if w not in names]
    if missing:
        raise GlvolError(f"{path}: not an area-safety PLY (no vertex attributes {', '.join(missing)}); "
                         "write one with glvol access area-safety")
    normals = np.stack([raw[a] for a in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    extrusion = raw["extrusion_mm"].astype(np.float64)
    cluster = raw["cluster"].astype(np.int64)
    volume = raw["cluster_volume_mm3"].astype(np.float64)
    k = int(cluster.max()) + 1 if (cluster >= 0).any() else 0
    volumes = np.zeros(k)
    for c in range(k):
        volumes[c] = volume[cluster == c][0] if (cluster == c).any() else 0.0
    base = np.asarray(mesh.vertices, dtype=np.float64) - extrusion[:, None] * normals
    distance = float(extrusion.max()) if len(extrusion) else 0.0
    return AreaSafety(base, normals, extrusion, np.asarray(mesh.faces, dtype=np.int64), distance, cluster, volumes,
                      "read from " + str(path), fit_ellipsoid(base))


def fit_ellipsoid(points: np.ndarray) -> Ellipsoid:
    """The ellipsoid through the vertices of a :func:`sphere_grid` tessellation (their mean is its centre:
    the grid is symmetric), by least squares on (x − c)ᵀ Q (x − c) = 1."""
    c = points.mean(axis=0)
    x, y, z = (points - c).T
    design = np.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z], axis=1)
    q = np.linalg.lstsq(design, np.ones(len(points)), rcond=None)[0]
    quadric = np.array([[q[0], q[3], q[4]], [q[3], q[1], q[5]], [q[4], q[5], q[2]]])
    eigenvalues, vectors = np.linalg.eigh(quadric)
    if np.any(eigenvalues <= 0):
        raise ValueError("the area-safety base vertices do not lie on an ellipsoid")
    order = np.argsort(eigenvalues)
    vectors = vectors[:, order]
    if np.linalg.det(vectors) < 0:
        vectors[:, 2] = -vectors[:, 2]
    return Ellipsoid(c, vectors, 1.0 / np.sqrt(eigenvalues[order]))
