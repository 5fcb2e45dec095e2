"""Per-vertex curvature and curvature-derivative tensors of triangle meshes (thesis 4.3.1, 4.5).

The feature lines that steer adaptive sampling (suggestive contours and highlights,
ridges and valleys; thesis 2.2.5.2, Fig. 2.7, Section 4.3.1 "we have extended the
approach from [52]") are zero sets of curvature quantities. They are estimated here by
the per-face tensor method of Rusinkiewicz (2004), "Estimating curvatures and their
derivatives on triangle meshes":

1. Per face, in an orthonormal face frame (t, b), fit the second fundamental form
   ``II = [[e, f], [f, g]]`` by least squares to the three edges:
   ``II @ (e_i . t, e_i . b) = (dn_i . t, dn_i . b)`` where ``dn_i`` is the difference
   of the vertex normals at the ends of edge ``e_i``.
2. Per vertex, average the face tensors of its faces, each first expressed in the
   vertex frame: the vertex frame is *rotated* about ``n_v x n_f`` until its normal is
   the face normal (the rotate-coordinate-system step), then the 2x2 tensor is changed
   to that basis. The weights are the corner areas of Meyer et al. (2003) ("mixed
   Voronoi" areas) divided by the vertex's total area.
3. Diagonalize: principal curvatures ``k1 >= k2`` and directions ``pdir1, pdir2``.
4. Repeat 1-2 one order up for the curvature-derivative tensor ``C = grad II``, a
   symmetric 2x2x2 tensor with four unique entries
   ``(C111, C112, C122, C222) = (a, b, c, d)`` in the principal frame, fitted per face to
   the differences of the vertex curvature tensors along the edges.

Sign convention: ``dn = II dx`` with the given (outward) normals, so a sphere of radius
``r`` has ``k1 = k2 = +1/r`` and ridges are convex.

Robustness: faces whose area is below ``DEGENERATE_AREA_RTOL`` times the squared mean
edge length are skipped (``Curvature.skipped_faces`` counts them). Non-manifold and
boundary edges are *tolerated*: the method only accumulates per-face estimates at the
face's corners, so it needs no adjacency; their counts are reported. Vertices that no
valid face uses get zero curvature and ``valid == False``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MeshError

#: A face whose area is below this times the squared mean edge length is degenerate and skipped.
DEGENERATE_AREA_RTOL = 1e-12
#: Normals shorter than this (after averaging) are undefined; their vertex is marked invalid.
NORMAL_EPS = 1e-12

_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


# ---- small vectorized helpers -----------------------------------------------------------


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _normalize(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def _scatter_add(index, values, n):
    """Sum ``values`` (k, ...) into ``n`` bins by ``index`` (k,) int: (n, ...)."""
    values = np.asarray(values, dtype=np.float64)
    flat = values.reshape(len(values), -1)
    out = np.stack([np.bincount(index, weights=flat[:, c], minlength=n) for c in range(flat.shape[1])], axis=1)
    return out.reshape((n,) + values.shape[1:])


def _perpendicular_frame(normals):
    """Right-handed tangent frames ``(u, v)`` with ``u x v = n`` for unit normals (k, 3)."""
    axis = np.zeros_like(normals)
    axis[np.arange(len(normals)), np.argmin(np.abs(normals), axis=1)] = 1.0
    u = _normalize(np.cross(axis, normals))
    return u, np.cross(normals, u)


def _rotate_frame(u, v, n_from, n_to):
    """Rotate tangent vectors ``u, v`` (k, 3) by the rotation about ``n_from x n_to`` taking ``n_from`` to ``n_to``.

    Rodrigues' formula with the unnormalized axis ``k = n_from x n_to`` and ``c = n_from . n_to``:
    ``R x = c x + k x x + k (k . x) / (1 + c)``. Opposite normals (``c = -1``) leave the frame unchanged:
    its plane already is the target plane (Rusinkiewicz 2004, Section 3, "rotate the coordinate system").
    """
    c = _dot(n_from, n_to)[:, None]
    k = np.cross(n_from, n_to)
    ok = c > -1.0 + 1e-12
    inv = np.divide(1.0, 1.0 + c, out=np.zeros_like(c), where=ok)

    def rot(x):
        r = c * x + np.cross(k, x) + k * (_dot(k, x)[:, None] * inv)
        return np.where(ok, r, x)

    return rot(u), rot(v)


def _change_of_frame(dst_u, dst_v, dst_n, src_u, src_v, src_n):
    """2x2 matrices ``R`` (k, 2, 2) taking tangent coordinates in the src frame to the dst frame.

    The dst frame is first rotated into the src tangent plane (``_rotate_frame``); then
    ``R[a, b] = dst'_a . src_b``, so a tensor changes as ``II_dst = R II_src R^T`` and
    ``C_dst = R (x) R (x) R . C_src``.
    """
    ru, rv = _rotate_frame(dst_u, dst_v, dst_n, src_n)
    return np.stack([np.stack([_dot(ru, src_u), _dot(ru, src_v)], -1),
                     np.stack([_dot(rv, src_u), _dot(rv, src_v)], -1)], -2)


def _full_dcurv(abcd):
    """(k, 4) unique entries ``(C111, C112, C122, C222)`` -> full symmetric (k, 2, 2, 2) tensor."""
    a, b, c, d = abcd.T
    C = np.empty((len(abcd), 2, 2, 2))
    C[:, 0, 0, 0] = a
    C[:, 0, 0, 1] = C[:, 0, 1, 0] = C[:, 1, 0, 0] = b
    C[:, 0, 1, 1] = C[:, 1, 0, 1] = C[:, 1, 1, 0] = c
    C[:, 1, 1, 1] = d
    return C


def _transform_dcurv(R, abcd):
    """``C_dst = R (x) R (x) R . C_src`` for (k, 2, 2) R and (k, 4) unique entries -> (k, 4)."""
    C = np.einsum("kia,kjb,klc,kabc->kijl", R, R, R, _full_dcurv(abcd))
    return np.stack([C[:, 0, 0, 0], C[:, 0, 0, 1], C[:, 0, 1, 1], C[:, 1, 1, 1]], axis=1)


def max_vertex_normals(vertices, faces):
    """Vertex normals with the weights of Max (1999), "Weights for computing vertex normals from facet normals".

    Each face adds ``(a x b) / (|a|^2 |b|^2)`` for its two edges ``a, b`` leaving the vertex; the result is
    exact for vertices on a sphere, whatever the triangulation. Returns (n, 3) unit vectors (zero if unused).
    """
    P = vertices[faces]
    a = P[:, _NEXT] - P
    b = P[:, _PREV] - P
    w = np.cross(a, b) / (_dot(a, a) * _dot(b, b))[..., None]
    return _normalize(_scatter_add(faces.ravel(), w.reshape(-1, 3), len(vertices)))


def corner_areas(vertices, faces):
    """Mixed Voronoi corner areas of Meyer et al. (2003), "Discrete differential-geometry operators".

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int, no degenerate faces

    Returns
    -------
    (m, 3) float, area units
        The part of each face attributed to each of its corners; rows sum to the face area.
        Non-obtuse faces: the Voronoi region, ``(|PR|^2 cot Q + |PQ|^2 cot R) / 8`` at ``P``.
        Obtuse faces: half the area at the obtuse corner, a quarter at the other two.
    """
    P = vertices[faces]
    a = P[:, _NEXT] - P                       # (m, 3, 3) edge from corner j to j+1
    b = P[:, _PREV] - P                       # (m, 3, 3) edge from corner j to j+2
    dots = _dot(a, b)                         # (m, 3) |a||b| cos(angle at j)
    twice_area = np.linalg.norm(np.cross(a[:, 0], b[:, 0]), axis=1)   # (m,)
    cot = dots / twice_area[:, None]
    l2 = _dot(P[:, _PREV] - P[:, _NEXT], P[:, _PREV] - P[:, _NEXT])   # (m, 3) squared length opposite j
    voronoi = (l2[:, _NEXT] * cot[:, _NEXT] + l2[:, _PREV] * cot[:, _PREV]) / 8.0
    area = 0.5 * twice_area[:, None]
    obtuse = dots < 0
    mixed = np.where(obtuse, area / 2.0, area / 4.0)
    return np.where(obtuse.any(axis=1, keepdims=True), mixed, voronoi)


# ---- result -----------------------------------------------------------------------------


@dataclass(eq=False)
class Curvature:
    """Per-vertex differential geometry of a triangle mesh (see the module docstring).

    Attributes
    ----------
    vertices : (n, 3) float, mesh units
    faces : (m, 3) int64
        The valid (non-degenerate) faces, consistently wound if the mesh was closed.
    normals : (n, 3) float, unit (zero where ``valid`` is False)
    k1, k2 : (n,) float, 1 / mesh units
        Principal curvatures, ``k1 >= k2``.
    pdir1, pdir2 : (n, 3) float, unit
        Principal directions, ``pdir1 x pdir2 = normal``.
    dcurv : (n, 4) float, 1 / mesh units^2
        Curvature-derivative tensor ``(C111, C112, C122, C222)`` in the ``(pdir1, pdir2)`` frame:
        ``C_ijk = (grad_k II)(e_i, e_j)``, so ``C111 = D_pdir1 k1`` and ``C222 = D_pdir2 k2``.
    point_area : (n,) float, mesh units^2
        Sum of the corner areas at each vertex.
    corner_area : (m, 3) float
    valid : (n,) bool
        The vertex belongs to a valid face and has a defined normal.
    skipped_faces : int
        Degenerate (zero-area or non-finite) faces dropped from the input.
    boundary_edges, nonmanifold_edges : int
        Counts over the valid faces (both tolerated).
    flipped : bool
        The input was closed with inward winding and was re-oriented outward.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    pdir1: np.ndarray
    pdir2: np.ndarray
    dcurv: np.ndarray
    point_area: np.ndarray
    corner_area: np.ndarray
    valid: np.ndarray
    skipped_faces: int = 0
    boundary_edges: int = 0
    nonmanifold_edges: int = 0
    flipped: bool = False
    _feature_size: float = field(default=None, repr=False)

    @property
    def gaussian(self) -> np.ndarray:
        """(n,) Gaussian curvature ``K = k1 k2``, 1 / mesh units^2."""
        return self.k1 * self.k2

    @property
    def mean(self) -> np.ndarray:
        """(n,) mean curvature ``H = (k1 + k2) / 2``, 1 / mesh units."""
        return 0.5 * (self.k1 + self.k2)

    @property
    def median_edge_length(self) -> float:
        P = self.vertices[self.faces]
        return float(np.median(np.linalg.norm(P[:, _PREV] - P[:, _NEXT], axis=2)))

    @property
    def feature_size(self) -> float:
        """Length scale of the mesh's features, mesh units; line thresholds are relative to it.

        ``1 / k_90`` where ``k_90`` is the 90th percentile of ``max(|k1|, |k2|)`` over valid vertices,
        capped at the bounding-sphere radius (half the bounding-box diagonal) for nearly flat meshes.
        Like rtsc's feature size it comes from a high percentile of curvature, so dimensionless
        thresholds (``k * feature_size``, ``D k * feature_size^2``) do not change when the mesh is
        scaled or remeshed.
        """
        if self._feature_size is None:
            kmax = np.maximum(np.abs(self.k1), np.abs(self.k2))[self.valid]
            radius = 0.5 * float(np.linalg.norm(np.ptp(self.vertices[self.valid], axis=0)))
            k90 = float(np.percentile(kmax, 90)) if len(kmax) else 0.0
            self._feature_size = min(1.0 / k90, radius) if k90 > 0 else radius
        return self._feature_size

    def dcurv_along(self, directions: np.ndarray, index=None) -> np.ndarray:
        """(n,) cubic form ``C(x, x, x)`` for tangent vectors ``directions`` (n, 3), 1 / mesh units^2
        (or at the vertices ``index`` only, one direction each)."""
        at = slice(None) if index is None else index
        u = _dot(directions, self.pdir1[at])
        v = _dot(directions, self.pdir2[at])
        a, b, c, d = self.dcurv[at].T
        return a * u ** 3 + 3 * b * u * u * v + 3 * c * u * v * v + d * v ** 3


# ---- input coercion -----------------------------------------------------------------------


def _coerce(mesh, faces):
    """Arrays from ``(vertices, faces)`` or a ``trimesh.Trimesh``; raise :class:`MeshError` on bad input."""
    if faces is None:
        if not (hasattr(mesh, "vertices") and hasattr(mesh, "faces")):
            raise MeshError(f"compute_curvature: pass (vertices, faces) arrays or a trimesh.Trimesh, "
                            f"got {type(mesh).__name__}")
        vertices, faces = mesh.vertices, mesh.faces
    else:
        vertices = mesh
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise MeshError(f"vertices must be (n, 3) with n >= 3, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise MeshError(f"faces must be (m, 3) with m >= 1, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
            raise MeshError(f"faces must hold integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]")
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any():
        raise MeshError(f"{int(bad.sum())} vertices are NaN/Inf (first: index {int(np.flatnonzero(bad)[0])})")
    return v, f


def _edge_counts(faces):
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.count_nonzero(counts == 1)), int(np.count_nonzero(counts > 2))


def _unique_edges(faces):
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(edges, axis=0)


# ---- the estimator -------------------------------------------------------------------------


def _face_frames(P):
    """Edges ``e_j = P_{j+2} - P_{j+1}`` (opposite corner j) and the face frame (t, b, n): each (m, 3[, 3])."""
    E = P[:, _PREV] - P[:, _NEXT]
    t = _normalize(E[:, 0])
    n = _normalize(np.cross(E[:, 0], E[:, 1]))
    return E, t, np.cross(n, t), n


def _fit_face_curvature(E, t, b, dN):
    """Least-squares second fundamental form per face (Rusinkiewicz 2004, Eq. 5): (m, 2, 2).

    Unknowns ``(e, f, g)``; per edge ``e u + f v = dn.t`` and ``f u + g v = dn.b`` with
    ``(u, v) = (e_j . t, e_j . b)``; solved through the 3x3 normal equations.
    """
    u, v = _dot(E, t[:, None]), _dot(E, b[:, None])                 # (m, 3)
    dnu, dnv = _dot(dN, t[:, None]), _dot(dN, b[:, None])
    suu, suv, svv = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    zero = np.zeros_like(suu)
    A = np.stack([np.stack([suu, suv, zero], -1),
                  np.stack([suv, suu + svv, suv], -1),
                  np.stack([zero, suv, svv], -1)], -2)
    rhs = np.stack([(u * dnu).sum(1), (v * dnu + u * dnv).sum(1), (v * dnv).sum(1)], -1)
    e, f, g = np.linalg.solve(A, rhs[..., None])[..., 0].T
    return np.stack([np.stack([e, f], -1), np.stack([f, g], -1)], -2)


def _fit_face_dcurv(E, t, b, dII):
    """Least-squares curvature-derivative tensor per face (Rusinkiewicz 2004, Section 4): (m, 4).

    Unknowns ``(a, b, c, d)``; per edge ``(u, v)`` the change ``dII = (dku, dkuv, dkv)`` of the
    curvature tensor along the edge must equal ``(a u + b v, b u + c v, c u + d v)``. The residual is
    the Frobenius norm of the 2x2 difference, so the off-diagonal equation counts twice.
    """
    u, v = _dot(E, t[:, None]), _dot(E, b[:, None])
    dku, dkuv, dkv = dII[..., 0, 0], dII[..., 0, 1], dII[..., 1, 1]
    suu, suv, svv = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    zero = np.zeros_like(suu)
    A = np.stack([np.stack([suu, suv, zero, zero], -1),
                  np.stack([suv, svv + 2 * suu, 2 * suv, zero], -1),
                  np.stack([zero, 2 * suv, 2 * svv + suu, suv], -1),
                  np.stack([zero, zero, suv, svv], -1)], -2)
    rhs = np.stack([(u * dku).sum(1), (v * dku + 2 * u * dkuv).sum(1),
                    (2 * v * dkuv + u * dkv).sum(1), (v * dkv).sum(1)], -1)
    return np.linalg.solve(A, rhs[..., None])[..., 0]


def _smooth_normals(normals, edges, weight, iterations):
    """One-ring averaging of unit normals, ``iterations`` times, weighted by point area."""
    n = len(normals)
    for _ in range(iterations):
        acc = normals * weight[:, None]
        acc = acc + _scatter_add(edges[:, 0], normals[edges[:, 1]] * weight[edges[:, 1], None], n)
        acc = acc + _scatter_add(edges[:, 1], normals[edges[:, 0]] * weight[edges[:, 0], None], n)
        normals = _normalize(acc)
    return normals


def _smooth_tensors(T, U, V, N, edges, weight, iterations):
    """One-ring averaging of vertex curvature tensors (n, 2, 2) in frames (U, V, N), weighted by point area.

    Each neighbour's tensor is first carried into the vertex frame with the rotate-coordinate-system step.
    """
    n = len(T)
    directed = np.concatenate([edges, edges[:, ::-1]])            # (dst, src)
    dst, src = directed[:, 0], directed[:, 1]
    R = _change_of_frame(U[dst], V[dst], N[dst], U[src], V[src], N[src])
    for _ in range(iterations):
        moved = np.einsum("kab,kbc,kdc->kad", R, T[src], R) * weight[src, None, None]
        acc = T * weight[:, None, None] + _scatter_add(dst, moved, n)
        total = weight + np.bincount(dst, weights=weight[src], minlength=n)
        T = acc / np.where(total > 0, total, 1.0)[:, None, None]
    return T


def compute_curvature(mesh, faces=None, *, normals="trimesh", smooth_normals: int = 0,
                      smooth_curvature: int = 0, orient: bool = True) -> Curvature:
    """Principal curvatures, directions and the curvature-derivative tensor at every vertex.

    Parameters
    ----------
    mesh : (n, 3) float array of vertices, or ``trimesh.Trimesh`` (then leave ``faces`` out)
    faces : (m, 3) int, optional
        Triangles (any winding consistent with the outward normal).
    normals : "trimesh" | "max" | (n, 3) float, default "trimesh"
        Vertex normals: ``trimesh``'s (angle-weighted) of the valid faces, Max's weights
        (:func:`max_vertex_normals`, exact on spheres; angle weights leave an O(1) curvature error on
        irregular meshes such as icospheres, see the tests), or given vectors.
    smooth_normals : int, default 0
        Passes of one-ring, area-weighted averaging of the normals before fitting (noisy scans).
    smooth_curvature : int, default 0
        Passes of one-ring averaging of the curvature tensors before diagonalizing; the derivative
        tensor is then fitted to the smoothed curvature.
    orient : bool, default True
        Re-orient a closed mesh with negative signed volume so that normals point outward.

    Returns
    -------
    Curvature

    Raises
    ------
    MeshError
        Bad shapes, NaN vertices, out-of-range indices, or no non-degenerate face; the message
        carries the offending value.
    """
    import trimesh

    vertices, faces = _coerce(mesh, faces)
    n = len(vertices)

    # Drop degenerate faces (Rusinkiewicz's normal equations are singular for them).
    P = vertices[faces]
    twice_area = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    mean_edge2 = float(np.mean(np.sum((P[:, _PREV] - P[:, _NEXT]) ** 2, axis=2)))
    good = np.isfinite(twice_area) & (0.5 * twice_area > DEGENERATE_AREA_RTOL * mean_edge2)
    good &= (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    skipped = int(np.count_nonzero(~good))
    if not good.any():
        raise MeshError(f"all {len(faces)} faces are degenerate (area <= {DEGENERATE_AREA_RTOL:g} x mean "
                        f"squared edge length {mean_edge2:.3g}); nothing to estimate curvature from")
    faces = faces[good]
    boundary, nonmanifold = _edge_counts(faces)

    flipped = False
    if orient and boundary == 0 and nonmanifold == 0:
        P = vertices[faces]
        volume = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6.0
        if volume < 0:
            faces, flipped = faces[:, ::-1].copy(), True

    if isinstance(normals, str) and normals == "trimesh":
        tm = trimesh.Trimesh(vertices, faces, process=False, validate=False)
        normals = np.array(tm.vertex_normals, dtype=np.float64)
    elif isinstance(normals, str) and normals == "max":
        normals = max_vertex_normals(vertices, faces)
    elif isinstance(normals, str):
        raise MeshError(f"normals must be 'trimesh', 'max' or an (n, 3) array, got {normals!r}")
    else:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != vertices.shape:
            raise MeshError(f"normals must have the vertices' shape {vertices.shape}, got {normals.shape}")
    used = np.zeros(n, bool)
    used[faces.ravel()] = True

    corner = corner_areas(vertices, faces)                          # (m, 3)
    point_area = np.bincount(faces.ravel(), weights=corner.ravel(), minlength=n)
    edges = _unique_edges(faces)
    if smooth_normals:
        normals = _smooth_normals(_normalize(normals), edges, point_area, int(smooth_normals))
    length = np.linalg.norm(normals, axis=1)
    valid = used & (length > NORMAL_EPS) & (point_area > 0)
    normals = np.where(valid[:, None], _normalize(normals), 0.0)
    safe_normals = np.where(valid[:, None], normals, [0.0, 0.0, 1.0])
    weight_fc = corner / np.where(point_area > 0, point_area, 1.0)[faces]   # (m, 3) corner weights

    # 1-2: face tensors, carried into each corner's vertex frame and averaged.
    P = vertices[faces]
    E, t, b, nf = _face_frames(P)
    Nc = safe_normals[faces]
    II_face = _fit_face_curvature(E, t, b, Nc[:, _PREV] - Nc[:, _NEXT])
    U, V = _perpendicular_frame(safe_normals)
    T = np.zeros((n, 2, 2))
    for j in range(3):   # three corners, each vectorized over all faces
        vj = faces[:, j]
        R = _change_of_frame(U[vj], V[vj], safe_normals[vj], t, b, nf)
        T += _scatter_add(vj, np.einsum("kab,kbc,kdc->kad", R, II_face, R) * weight_fc[:, j, None, None], n)
    if smooth_curvature:
        T = _smooth_tensors(T, U, V, safe_normals, edges, point_area, int(smooth_curvature))

    # 3: diagonalize; eigh sorts ascending, so column 1 belongs to k1 (the larger).
    evals, evecs = np.linalg.eigh(T)
    k1, k2 = evals[:, 1], evals[:, 0]
    pdir1 = _normalize(U * evecs[:, 0, 1, None] + V * evecs[:, 1, 1, None])
    pdir2 = np.cross(safe_normals, pdir1)

    # 4: derivative tensor from the vertex tensors expressed in each face frame.
    II_corner = np.empty((len(faces), 3, 2, 2))
    diag = np.zeros((n, 2, 2))
    diag[:, 0, 0], diag[:, 1, 1] = k1, k2
    for j in range(3):
        vj = faces[:, j]
        R = _change_of_frame(t, b, nf, pdir1[vj], pdir2[vj], safe_normals[vj])
        II_corner[:, j] = np.einsum("kab,kbc,kdc->kad", R, diag[vj], R)
    C_face = _fit_face_dcurv(E, t, b, II_corner[:, _PREV] - II_corner[:, _NEXT])
    dcurv = np.zeros((n, 4))
    for j in range(3):
        vj = faces[:, j]
        R = _change_of_frame(pdir1[vj], pdir2[vj], safe_normals[vj], t, b, nf)
        dcurv += _scatter_add(vj, _transform_dcurv(R, C_face) * weight_fc[:, j, None], n)

    invalid = ~valid
    k1[invalid] = k2[invalid] = 0.0
    dcurv[invalid] = 0.0
    return Curvature(vertices=vertices, faces=faces, normals=normals, k1=k1, k2=k2, pdir1=pdir1, pdir2=pdir2,
                     dcurv=dcurv, point_area=point_area, corner_area=corner, valid=valid, skipped_faces=skipped,
                     boundary_edges=boundary, nonmanifold_edges=nonmanifold, flipped=flipped)
