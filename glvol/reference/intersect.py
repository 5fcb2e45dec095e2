"""Ray / boundary-mesh intersection for the reference renderer (docs/rendering-model.md, "Rays").

Every leaf boundary is intersected with every ray by the Möller–Trumbore
algorithm in float64, vectorized over blocks of (ray, triangle) pairs that are
small enough to keep the temporaries well under 1 GB. Pairs are pre-selected by
a conservative cull (ray vs. the leaf's bounding box, then vs. bounding spheres
of clusters of 16 nearby triangles) so that the cost does not grow with rays x
triangles. The result is the per-ray list of *fragments* ``(t, leaf,
front|back, normal)`` that the GPU fragment lists hold (thesis 3.2.1–3.2.2),
sorted by ``t``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..scene.scene import Scene
from ..scene.transform import transform_points

#: Two fragments whose ``t`` differ by at most ``GROUP_EPSILON_ABS + GROUP_EPSILON_REL * t``
#: are crossed together (docs/rendering-model.md, "Segments and the active set").
GROUP_EPSILON_ABS = 1e-4  # mm
GROUP_EPSILON_REL = 1e-6
#: The closed barycentric test ``u >= 0, v >= 0, u + v <= 1`` is widened by this much so a
#: ray through a shared edge or vertex is never lost to rounding in *both* adjacent
#: triangles; the duplicates this creates are removed afterwards (see ``_deduplicate``).
BARYCENTRIC_SLACK = 1e-10
#: A triangle is skipped when |cos(angle between ray and face normal)| is below this:
#: the ray runs inside the triangle's plane, and such grazing contacts do not change
#: the inside state (the adjacent, non-parallel faces account for the crossing).
PARALLEL_COSINE = 1e-12
#: Number of (ray, triangle) pairs per Möller–Trumbore block: ~10 (P, 3) float64
#: temporaries are alive at once, i.e. ~250 MB at most.
PAIRS_PER_BLOCK = 1 << 20
#: Triangles per culling cluster (bounding sphere tested against each ray first).
TRIANGLES_PER_CLUSTER = 16


@dataclass
class RayFragments:
    """Fragments of a bundle of rays, flat and sorted by ``(ray, t, leaf, is_back)``.

    Attributes
    ----------
    ray : (F,) int64
        Index of the ray (into the flattened ``origins``) each fragment lies on.
    t : (F,) float64, mm
        Distance from the ray origin, ``t > GROUP_EPSILON_ABS`` (:func:`at_ray_origin`).
    leaf : (F,) int64
        Index of the leaf in ``scene.leaves()``.
    is_back : (F,) bool
        True where the ray leaves the leaf (direction . outward normal > 0).
    normal : (F, 3) float64
        Unit world-space shading normal: the boundary's vertex normals interpolated with
        the barycentrics (outward oriented; not flipped towards the viewer).
    offsets : (N + 1,) int64
        Fragments of ray ``i`` are ``offsets[i]:offsets[i + 1]``.
    face_normal : (F, 3) float64
        Unit world-space outward normal of the triangle hit (the geometric normal; optics with
        flat faces, glvol.reference.optics).
    """

    ray: np.ndarray
    t: np.ndarray
    leaf: np.ndarray
    is_back: np.ndarray
    normal: np.ndarray
    offsets: np.ndarray
    face_normal: np.ndarray = None

    @property
    def n_rays(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> np.ndarray:
        """(N,) int64 number of fragments per ray."""
        return np.diff(self.offsets)

    def for_ray(self, i: int) -> list:
        """Fragments of ray ``i`` as a list of ``(t, leaf_index, is_back, normal)`` tuples, sorted by t."""
        s = slice(int(self.offsets[i]), int(self.offsets[i + 1]))
        return [
            (float(t), int(l), bool(b), n.copy())
            for t, l, b, n in zip(self.t[s], self.leaf[s], self.is_back[s], self.normal[s])
        ]

    def per_ray(self) -> list:
        """``[for_ray(0), for_ray(1), ...]``."""
        return [self.for_ray(i) for i in range(self.n_rays)]


@dataclass
class _LeafGeometry:
    """World-space triangles of one leaf boundary, prepared for Möller–Trumbore."""

    v0: np.ndarray  # (T, 3) first vertex
    e1: np.ndarray  # (T, 3) v1 - v0
    e2: np.ndarray  # (T, 3) v2 - v0
    cos_tol: np.ndarray  # (T,) |det| threshold = PARALLEL_COSINE * |e1 x e2|
    outward_sign: float  # +1, or -1 when world_from_object mirrors (det < 0)
    faces: np.ndarray  # (T, 3) int64
    vertex_normals: np.ndarray  # (V, 3) unit world normals, outward
    face_normals: np.ndarray  # (T, 3) unit world outward geometric normals (fallback)
    lo: np.ndarray  # (3,) world AABB
    hi: np.ndarray
    cluster_start: np.ndarray  # (C + 1,) triangles of cluster c: cluster_start[c]:cluster_start[c + 1]
    cluster_center: np.ndarray  # (C, 3) bounding-sphere centres
    cluster_radius: np.ndarray  # (C,) bounding-sphere radii (padded)


def leaf_geometry(leaf) -> _LeafGeometry:
    """World triangles and normals of ``leaf.boundary`` placed by ``leaf.world_from_object``."""
    m = leaf.world_from_object
    verts = transform_points(m, leaf.boundary.vertices)
    faces = leaf.boundary.faces.astype(np.int64)
    # Triangles are reordered into clusters for culling; the order is internal.
    perm, starts = _clusters(verts[faces].mean(axis=1), TRIANGLES_PER_CLUSTER)
    faces = faces[perm]
    tri = verts[faces]
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    # Mesh faces are outward in the object frame; a mirroring placement reverses the
    # winding, so the world cross product then points inward.
    sign = 1.0 if np.linalg.det(m[:3, :3]) > 0 else -1.0
    ng = np.cross(e1, e2)
    area2 = np.linalg.norm(ng, axis=1)
    face_n = sign * np.divide(ng, area2[:, None], out=np.zeros_like(ng), where=area2[:, None] > 0)
    # Normals transform with the inverse transpose (row vectors: n @ inv(A)); this keeps
    # them outward for any invertible placement, mirrors included.
    vn = leaf.boundary.vertex_normals() @ np.linalg.inv(m[:3, :3])
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    vn = np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)
    scale = float(np.max(np.abs(verts))) + 1.0
    pad = 1e-9 * scale
    centers, radii = [], []
    for c0, c1 in zip(starts[:-1], starts[1:]):
        pts = tri[c0:c1].reshape(-1, 3)
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        centers.append(c)
        radii.append(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1))))
    # Generous padding: the sphere test only culls, so it must never lose a hit to rounding
    # (|oc|^2 - tca^2 cancels for distant rays).
    radii = np.asarray(radii) * (1 + 1e-6) + 1e-6 * scale
    return _LeafGeometry(
        v0=np.ascontiguousarray(tri[:, 0]), e1=e1, e2=e2, cos_tol=PARALLEL_COSINE * area2,
        outward_sign=sign, faces=faces, vertex_normals=vn, face_normals=face_n,
        lo=verts.min(axis=0) - pad, hi=verts.max(axis=0) + pad,
        cluster_start=starts, cluster_center=np.asarray(centers), cluster_radius=radii,
    )


def _rays_hitting_box(origins, directions, lo, hi) -> np.ndarray:
    """Indices of rays whose half line ``t >= 0`` meets the box [lo, hi] (slab test)."""
    tmin = np.zeros(len(origins))
    tmax = np.full(len(origins), np.inf)
    for k in range(3):
        o, d = origins[:, k], directions[:, k]
        par = d == 0.0
        # A direction component near 0 (5e-324) overflows to +-inf: the slab's far side, as wanted.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a = (lo[k] - o) / d
            b = (hi[k] - o) / d
        near = np.where(par, -np.inf, np.minimum(a, b))
        far = np.where(par, np.inf, np.maximum(a, b))
        # A ray parallel to the slab is in it for all t or for none.
        outside = par & ((o < lo[k]) | (o > hi[k]))
        tmin = np.maximum(tmin, near)
        tmax = np.where(outside, -np.inf, np.minimum(tmax, far))
    return np.nonzero(tmax >= tmin)[0]


def _moller_trumbore(origins, directions, geo: _LeafGeometry):
    """All hits of the given rays with the triangles of one leaf.

    Rays are first tested against the bounding spheres of small spatially coherent
    clusters of triangles (a conservative cull: it only decides which pairs are
    tested); the surviving (ray, triangle) pairs go through Möller–Trumbore in
    blocks of at most ``PAIRS_PER_BLOCK`` pairs.

    Parameters
    ----------
    origins, directions : (R, 3) float64
        Ray origins (mm) and unit directions.
    geo : _LeafGeometry

    Returns
    -------
    ray, tri : (H,) int64
        Local ray index and triangle index (into ``geo``'s arrays) of every hit.
    t, u, v : (H,) float64
        Distance (mm) and barycentrics of the hit (weights of vertices 1 and 2).
    det : (H,) float64
        Möller–Trumbore determinant ``e1 . (d x e2) = -d . (e1 x e2)``; its sign gives the facing.
    """
    n_clu = len(geo.cluster_center)
    sizes = geo.cluster_start[1:] - geo.cluster_start[:-1]
    ray_block = max(1, PAIRS_PER_BLOCK // (8 * n_clu))
    out = []
    for r0 in range(0, len(origins), ray_block):
        o, d = origins[r0:r0 + ray_block], directions[r0:r0 + ray_block]
        # Ray (half line t >= 0) vs cluster bounding spheres, (R, C).
        oc = geo.cluster_center[None, :, :] - o[:, None, :]
        tca = np.einsum("rck,rk->rc", oc, d)
        oc2 = np.einsum("rck,rck->rc", oc, oc)
        rad = geo.cluster_radius[None, :]
        # |oc|^2 - tca^2 cancels for distant clusters (error ~ 1e-16 |oc|^2): widen by
        # far more than that so that the cull stays conservative.
        ri, ci = np.nonzero((oc2 - tca * tca <= rad * rad + 1e-12 * oc2) & (tca >= -rad))
        if len(ri) == 0:
            continue
        n = sizes[ci]
        first = np.zeros(len(n), np.int64)
        first[1:] = np.cumsum(n)[:-1]
        total = int(n.sum())
        pr = np.repeat(ri, n)
        pt = np.repeat(geo.cluster_start[ci], n) + (np.arange(total) - np.repeat(first, n))
        for p0 in range(0, total, PAIRS_PER_BLOCK):
            r, t = pr[p0:p0 + PAIRS_PER_BLOCK], pt[p0:p0 + PAIRS_PER_BLOCK]
            hit = _mt_pairs(o[r], d[r], geo, t)
            if hit is not None:
                k, tt, u, v, det = hit
                out.append((r0 + r[k], t[k], tt, u, v, det))
    if not out:
        e = np.zeros(0)
        return np.zeros(0, np.int64), np.zeros(0, np.int64), e, e, e, e
    return tuple(np.concatenate(c) for c in zip(*out))


def _mt_pairs(o, d, geo, tri):
    """Möller–Trumbore on explicit (ray, triangle) pairs; returns (pair index, t, u, v, det) of hits."""
    e1, e2 = geo.e1[tri], geo.e2[tri]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    s = o - geo.v0[tri]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # |u| -> inf: no hit
        u = np.einsum("ij,ij->i", s, p) / det
    lo_b, hi_b = -BARYCENTRIC_SLACK, 1.0 + BARYCENTRIC_SLACK
    k = np.nonzero((np.abs(det) > geo.cos_tol[tri]) & (u >= lo_b) & (u <= hi_b))[0]
    if len(k) == 0:
        return None
    # Second stage only on the survivors of the u test (most pairs fail it).
    u, det = u[k], det[k]
    q = np.cross(s[k], e1[k])
    v = np.einsum("ij,ij->i", d[k], q) / det
    t = np.einsum("ij,ij->i", e2[k], q) / det
    keep = (v >= lo_b) & (u + v <= hi_b) & ~at_ray_origin(t)
    if not np.any(keep):
        return None
    return k[keep], t[keep], u[keep], v[keep], det[keep]


def _clusters(centroids, size):
    """Permutation of triangles into spatially coherent clusters of at most ``size``.

    Recursive median split along the longest axis of the centroids' bounding box.

    Returns
    -------
    perm : (T,) int64
    starts : (C + 1,) int64
        Cluster c holds ``perm[starts[c]:starts[c + 1]]``.
    """
    perm = []
    starts = [0]
    stack = [np.arange(len(centroids))]
    while stack:
        idx = stack.pop()
        if len(idx) <= size:
            perm.append(idx)
            starts.append(starts[-1] + len(idx))
            continue
        c = centroids[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        stack.append(order[half:])
        stack.append(order[:half])
    return np.concatenate(perm), np.asarray(starts, np.int64)


def group_epsilon(t) -> np.ndarray:
    """Largest ``t`` difference (mm) from a group's first fragment at ``t`` at which a fragment still
    belongs to the group (anchored at the first fragment, not chained; docs/rendering-model.md)."""
    return GROUP_EPSILON_ABS + GROUP_EPSILON_REL * np.abs(t)


def at_ray_origin(t) -> np.ndarray:
    """Hits within the group tolerance of the ray origin, ``t <= GROUP_EPSILON_ABS``: no fragments.

    The eye (or the orthographic eye plane) lies on that boundary; the GPU's rasterizer sees such
    a face edge-on and may or may not produce it, so both renderers drop it: it is neither
    counted in the inside state nor drawn (docs/rendering-model.md, "Segments and the active set").
    """
    return np.asarray(t) <= group_epsilon(0.0)


def _deduplicate(ray, leaf, is_back, t):
    """Mask of hits to keep: one per (ray, leaf, facing) within a group epsilon.

    A ray through an edge or vertex shared by several triangles hits each of them (the
    barycentric test is closed). Those hits lie at (almost) the same ``t`` with the same
    facing; crossing the surface once must count once, so later ones are dropped. Two
    genuine crossings of one closed surface with the same facing are always separated by
    a crossing of the other facing, and much further apart than the epsilon in practice.
    """
    order = np.lexsort((t, is_back, leaf, ray))
    r, l, b, tt = ray[order], leaf[order], is_back[order], t[order]
    dup = np.zeros(len(order), bool)
    dup[1:] = (r[1:] == r[:-1]) & (l[1:] == l[:-1]) & (b[1:] == b[:-1]) & (tt[1:] - tt[:-1] <= group_epsilon(tt[:-1]))
    keep = np.ones(len(order), bool)
    keep[order[dup]] = False
    return keep


def _as_rays(origins, directions):
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if o.shape[-1:] != (3,) or d.shape[-1:] != (3,):
        raise SceneError(f"ray_fragments: origins and directions must be (..., 3), got {o.shape} and {d.shape}")
    o, d = np.broadcast_arrays(o, d)
    o = o.reshape(-1, 3)
    d = d.reshape(-1, 3)
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise SceneError("ray_fragments: origins and directions must be finite")
    length = np.linalg.norm(d, axis=1)
    if np.any(length == 0):
        raise SceneError(f"ray_fragments: {int(np.count_nonzero(length == 0))} rays have a zero direction")
    return np.ascontiguousarray(o), d / length[:, None]


def ray_fragments(scene: Scene, origins, directions, geometry=None) -> RayFragments:
    """Intersect rays with every leaf boundary of ``scene``.

    Parameters
    ----------
    scene : Scene
    origins : (..., 3) float, mm, world
    directions : (..., 3) float, world
        Broadcast against ``origins`` and flattened (C order) to N rays; normalized here,
        so ``t`` is always a distance in mm.
    geometry : list of _LeafGeometry, optional
        Precomputed ``leaf_geometry`` per leaf (internal reuse).

    Returns
    -------
    RayFragments
        Sorted by ``(ray, t, leaf, is_back)``; only hits with ``t > GROUP_EPSILON_ABS``
        (:func:`at_ray_origin`). Leaf indices
        refer to ``scene.leaves()``. Front (``is_back`` False) when the ray enters the
        leaf's region: direction . outward face normal < 0.
    """
    if not isinstance(scene, Scene):
        raise SceneError(f"ray_fragments: expected a Scene, got {type(scene).__name__}")
    o, d = _as_rays(origins, directions)
    leaves = scene.leaves()
    if geometry is None:
        geometry = [leaf_geometry(l) for l in leaves]
    parts = []
    for li, geo in enumerate(geometry):
        cand = _rays_hitting_box(o, d, geo.lo, geo.hi)
        if len(cand) == 0:
            continue
        r, tri, t, u, v, det = _moller_trumbore(o[cand], d[cand], geo)
        # det = -d . (e1 x e2); outward normal = sign * (e1 x e2): back-facing when d . n_out > 0.
        is_back = det * geo.outward_sign < 0
        vn = geo.vertex_normals[geo.faces[tri]]  # (H, 3 vertices, 3)
        n = (1.0 - u - v)[:, None] * vn[:, 0] + u[:, None] * vn[:, 1] + v[:, None] * vn[:, 2]
        ln = np.linalg.norm(n, axis=1)
        bad = ln < 1e-12
        n[bad] = geo.face_normals[tri[bad]]
        ln[bad] = 1.0
        parts.append((cand[r], t, np.full(len(t), li, np.int64), is_back, n / ln[:, None], geo.face_normals[tri]))
    if parts:
        ray, t, leaf, is_back, normal, face = (np.concatenate(c) for c in zip(*parts))
        keep = _deduplicate(ray, leaf, is_back, t)
        ray, t, leaf, is_back, normal, face = ray[keep], t[keep], leaf[keep], is_back[keep], normal[keep], face[keep]
        order = np.lexsort((is_back, leaf, t, ray))
        ray, t, leaf, is_back, normal, face = ray[order], t[order], leaf[order], is_back[order], normal[order], face[order]
    else:
        ray = leaf = np.zeros(0, np.int64)
        t = np.zeros(0)
        is_back = np.zeros(0, bool)
        normal = face = np.zeros((0, 3))
    offsets = np.zeros(len(o) + 1, np.int64)
    offsets[1:] = np.cumsum(np.bincount(ray, minlength=len(o)))
    return RayFragments(ray=ray.astype(np.int64), t=t, leaf=leaf.astype(np.int64), is_back=is_back,
                        normal=normal, offsets=offsets, face_normal=face)
