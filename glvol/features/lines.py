"""Object-space feature lines for the feature-guided sampling pass (thesis 4.3.1, 4.5, Fig. 2.7).

Every line is the zero set of a per-vertex scalar, linearly interpolated on each face:
a face whose corner values change sign contributes one segment between the two points
where the value crosses zero along its edges. Each extractor returns a :class:`LineSet`
of ``(k, 2, 3)`` segments with a per-segment ``strength`` (dimensionless, larger = more
salient; thresholds are in the same units, relative to ``Curvature.feature_size``).

View-dependent (``view`` is an eye position, (3,) in mesh units, for a perspective view, or a
:class:`glvol.scene.Camera`, perspective or orthographic):

=========================  ==========================================================  ========
line                       zero set and test                                           strength
=========================  ==========================================================  ========
contours                   ``n . v = 0``                                               1
exterior silhouette        contour segments on the boundary of the projected mesh      1
suggestive contours        ``k_r = 0``, ``D_w k_r > 0``, ``n . v > 0`` (DeCarlo 2003)   ``D_w k_r fs^2``
suggestive highlights      ``k_r = 0``, ``D_w k_r < 0``, ``n . v > 0`` (DeCarlo 2007)   ``-D_w k_r fs^2``
=========================  ==========================================================  ========

View-independent (cached per mesh and thresholds): ridges, where ``k1 > |k2|`` is extremal
(a maximum) along its own direction, ``D_e1 k1 = 0`` with ``D^2_e1 k1 < 0``; valleys, the same for
``-k2``. Kept where ``(k1 - |k2|) fs > threshold`` and ``-D^2_e1 k1 fs^3 > sharpness``. Strength
``k1 fs`` (ridges) or ``-k2 fs`` (valleys).

Here ``v`` is the unit vector from the surface point to the eye, ``w = v - (n . v) n`` its
tangential part (``|w| = sin(theta)``), ``k_r = II(w, w) / |w|^2`` the radial curvature and
``fs`` the feature size. Following DeCarlo et al. (2003, "Suggestive contours for conveying
shape"), on ``k_r = 0``

    D_w k_r = C(w, w, w) / |w|^2 + 2 K (n . v),

the derivative along the (unnormalized) ``w``: it equals ``sin(theta) (C(w^, w^, w^) + 2 K cot(theta))``,
so the test fades out where the surface faces the viewer and ``w`` is ill-defined.

Hidden lines are *not* removed here: the feature-buffer pass renders the opaque base mesh
with the lines (thesis 4.3.1, "To remove any hidden features...").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .curvature import Curvature, _dot, _normalize, compute_curvature

#: Default thresholds (dimensionless, relative to ``Curvature.feature_size``). They equal rtsc's
#: defaults (0.01, 0.02, 0.1), but the quantities they bound and the feature size are defined here
#: (see the docstrings), so values are not interchangeable with rtsc's.
SUGGESTIVE_CONTOUR_THRESHOLD = 0.01
SUGGESTIVE_HIGHLIGHT_THRESHOLD = 0.02
RIDGE_THRESHOLD = 0.1
#: Ridges and valleys must also be sharp maxima: ``-D^2 k fs^3`` above this (torus tube: ~0.002,
#: rounded-box edges: ~3; see tests/test_curvature.py).
RIDGE_SHARPNESS = 0.05
#: Exterior-silhouette test: the probe point is moved off the contour along the normal by this times
#: the median edge length (it must clear the polygonal silhouette, which lies within about an edge).
SILHOUETTE_OFFSET = 0.5
#: Where |w|^2 = sin^2(theta) is below this, C(w, w, w) / |w|^2 is taken as 0 (its limit).
TANGENT_EPS = 1e-12


@dataclass(eq=False)
class LineSet:
    """Line segments of one feature kind.

    Attributes
    ----------
    kind : str
    segments : (k, 2, 3) float, mesh units
    strength : (k,) float, dimensionless
    faces : (k,) int
        Index of the face (into ``Curvature.faces``) each segment lies on.
    """

    kind: str
    segments: np.ndarray
    strength: np.ndarray
    faces: np.ndarray

    def __len__(self) -> int:
        return len(self.segments)

    def lengths(self) -> np.ndarray:
        """(k,) segment lengths, mesh units."""
        return np.linalg.norm(self.segments[:, 1] - self.segments[:, 0], axis=1)

    def total_length(self) -> float:
        return float(self.lengths().sum())


# ---- zero crossings on faces --------------------------------------------------------------


@dataclass(eq=False)
class _Crossings:
    """Per crossing face: the corner whose sign differs (``lone``) and the two edge parameters.

    Endpoint ``i`` lies at ``(1 - t_i) P[lone] + t_i P[other_i]`` of its face.
    """

    face: np.ndarray    # (k,) face index
    lone: np.ndarray    # (k,) corner 0..2
    other: np.ndarray   # (k, 2) corners
    t: np.ndarray       # (k, 2) in [0, 1]

    def interpolate(self, corner_values):
        """Values at both endpoints from per-corner values (m, 3, ...) -> (k, 2, ...)."""
        return self._between(corner_values[self.face])

    def at(self, vertex_values, faces):
        """Values at both endpoints from per-vertex values (n, ...) of the mesh ``faces`` -> (k, 2, ...)
        (only the crossing faces' corners are gathered)."""
        return self._between(vertex_values[faces[self.face]])

    def _between(self, cv):
        k = np.arange(len(self.face))
        lone = cv[k, self.lone][:, None]
        other = np.stack([cv[k, self.other[:, 0]], cv[k, self.other[:, 1]]], axis=1)
        t = self.t.reshape(self.t.shape + (1,) * (cv.ndim - 2))
        return (1.0 - t) * lone + t * other


def _zero_crossings(corner_values) -> _Crossings:
    """Faces whose corner values (m, 3) change sign (zero counts as negative) and where they cross."""
    positive = corner_values > 0
    count = positive.sum(axis=1)
    face = np.flatnonzero((count == 1) | (count == 2))
    pos = positive[face]
    lone = np.where(count[face] == 1, np.argmax(pos, axis=1), np.argmax(~pos, axis=1))
    other = np.stack([(lone + 1) % 3, (lone + 2) % 3], axis=1)
    k = np.arange(len(face))
    f = corner_values[face]
    f_lone = f[k, lone][:, None]
    f_other = np.stack([f[k, other[:, 0]], f[k, other[:, 1]]], axis=1)
    return _Crossings(face, lone, other, f_lone / (f_lone - f_other))


# ---- view ----------------------------------------------------------------------------------


def _view(view, vertices):
    """``(v, eye, forward, perspective)`` for an eye position or a Camera.

    ``v`` (n, 3) are unit vectors from the vertices to the eye (or, orthographic, the constant
    direction opposite the view); ``forward`` (3,) is the camera's view direction, None for a bare
    eye position.
    """
    from ..scene.camera import Camera

    if isinstance(view, Camera):
        forward = _normalize(view.target - view.eye)
        if view.projection == "orthographic":
            return np.broadcast_to(-forward, vertices.shape), view.eye, forward, False
        eye = view.eye
    else:
        eye = np.asarray(view, dtype=np.float64).reshape(-1)
        if eye.shape != (3,) or not np.all(np.isfinite(eye)):
            raise SceneError(f"view must be an eye position (3 finite numbers) or a Camera, got {view!r}")
        forward = None
    to_eye = eye - vertices
    if np.any(np.linalg.norm(to_eye, axis=1) == 0):
        raise SceneError(f"the eye {eye.tolist()} coincides with a mesh vertex")
    return _normalize(to_eye), eye, forward, True


def _view_key(view) -> bytes:
    """Bytes that identify a view (a Camera's rays, or an eye position)."""
    from ..scene.camera import Camera

    if isinstance(view, Camera):
        numbers = np.concatenate([view.eye, view.target, view.up, [view.fov_y, view.ortho_height]]).astype(np.float64)
        return view.projection.encode() + numbers.tobytes()
    return np.asarray(view, np.float64).tobytes()


def view_terms(curv: Curvature, view):
    """Per-vertex view quantities for the view-dependent lines.

    Returns
    -------
    ndotv : (n,) float
        ``n . v``.
    kr : (n,) float, 1 / mesh units
        ``II(w, w) = |w|^2 k_r`` (same zero set as ``k_r``, smooth where ``w`` vanishes).
    dwkr : (n,) float, 1 / mesh units^2
        ``C(w, w, w) / |w|^2 + 2 K (n . v)``, the derivative of ``k_r`` along ``w`` on ``k_r = 0``
        (DeCarlo et al. 2003).
    """
    v, _, _, _ = _view(view, curv.vertices)
    ndotv = _dot(curv.normals, v)
    return (ndotv, *_radial_terms(curv, v, ndotv))


def _radial_terms(curv: Curvature, v, ndotv, index=None, derivative: bool = True):
    """``(kr, dwkr)`` of :func:`view_terms` at the vertices ``index`` (default all); ``dwkr`` is
    None without ``derivative``."""
    at = slice(None) if index is None else index
    ndotv = ndotv[at]
    w = v[at] - ndotv[:, None] * curv.normals[at]
    u1, u2 = _dot(w, curv.pdir1[at]), _dot(w, curv.pdir2[at])
    kr = curv.k1[at] * u1 * u1 + curv.k2[at] * u2 * u2
    if not derivative:
        return kr, None
    w2 = u1 * u1 + u2 * u2
    cwww = curv.dcurv_along(w, index)
    dwkr = np.divide(cwww, w2, out=np.zeros_like(w2), where=w2 > TANGENT_EPS) + 2.0 * curv.gaussian[at] * ndotv
    return kr, dwkr


# ---- the extractor -------------------------------------------------------------------------


class FeatureLines:
    """Feature lines of one mesh: curvature computed once, ridges and valleys cached.

    Parameters
    ----------
    mesh : Curvature, ``trimesh.Trimesh`` or (n, 3) vertices (then pass ``faces``)
    faces : (m, 3) int, optional
    **curvature_options
        Passed to :func:`compute_curvature` (``normals``, ``smooth_normals``, ``smooth_curvature``).
    """

    def __init__(self, mesh, faces=None, **curvature_options):
        if isinstance(mesh, Curvature):
            if faces is not None or curvature_options:
                raise TypeError(f"FeatureLines: a Curvature is already computed; faces/options "
                                f"{sorted(curvature_options)} would be ignored")
            self.curvature = mesh
        else:
            self.curvature = compute_curvature(mesh, faces, **curvature_options)
        self._cache = {}
        self._last_view = (None, {})   # (view key, per-view results): contours and both radial lines share them

    # ---- view-dependent -------------------------------------------------------------------

    def _per_view(self, view, name, compute):
        """``compute()`` once per view: the view-dependent kinds of a frame share the view vectors
        and n . v, the contours and the exterior silhouette their zero crossings, and the two
        radial kinds the zero crossings of k_r."""
        key = _view_key(view)
        if self._last_view[0] != key:
            self._last_view = (key, {})
        results = self._last_view[1]
        if name not in results:
            results[name] = compute()
        return results[name]

    def _view_of(self, view):
        """:func:`_view` of the mesh's vertices, once per view."""
        return self._per_view(view, "view", lambda: _view(view, self.curvature.vertices))

    def _ndotv(self, view):
        return self._per_view(view, "ndotv", lambda: _dot(self.curvature.normals, self._view_of(view)[0]))

    def _contour_crossings(self, view):
        """Zero crossings of ``n . v``, shared by the contours and the exterior silhouette."""
        return self._per_view(view, "contours", lambda: _zero_crossings(self._ndotv(view)[self.curvature.faces]))

    def _segments(self, crossings):
        return crossings.at(self.curvature.vertices, self.curvature.faces)

    def contours(self, view) -> LineSet:
        """Contours ``n . v = 0`` (the occluding contour generator plus its hidden parts)."""
        cross = self._contour_crossings(view)
        return LineSet("contours", self._segments(cross), np.ones(len(cross.face)), cross.face)

    def exterior_silhouette(self, view) -> LineSet:
        """The contour segments on the boundary of the projected mesh (thesis 4.5, "exterior silhouette").

        Approximation: a contour segment is exterior when the ray from the eye through its midpoint,
        moved outward along the interpolated surface normal by ``SILHOUETTE_OFFSET`` median edge
        lengths, misses the whole mesh. (On a contour the normal is perpendicular to the view ray and
        its projection points away from the silhouette's inside.) Segments closer than that offset to
        another part of the projected mesh are classified as interior. Needs a perspective view with
        the mesh entirely in front of the eye, or an orthographic camera.
        """
        c = self.curvature
        _, eye, forward, perspective = self._view_of(view)
        cross = self._contour_crossings(view)
        segments = self._segments(cross)
        if not len(segments):
            return LineSet("exterior_silhouette", segments, np.ones(0), cross.face)
        normal = _normalize(cross.interpolate(c.normals[c.faces]).mean(axis=1))
        probe = segments.mean(axis=1) + SILHOUETTE_OFFSET * c.median_edge_length * normal
        if forward is None:   # bare eye position: look at the centre of the bounding box
            forward = _normalize(0.5 * (c.vertices.min(0) + c.vertices.max(0)) - eye)
            if not np.any(forward):
                raise SceneError(f"exterior silhouette: the eye {eye.tolist()} is at the centre of the mesh's "
                                 "bounding box; pass a Camera to fix the view direction")
        miss = ~_rays_hit(c.vertices, c.faces, probe, eye, forward, perspective)
        return LineSet("exterior_silhouette", segments[miss], np.ones(int(miss.sum())), cross.face[miss])

    def _radial_zero_set(self, view, sign, threshold, kind):
        c = self.curvature

        def radial():
            # k_r everywhere (its zero set), D_w k_r only at the corners of the faces it crosses.
            v = self._view_of(view)[0]
            ndotv = self._ndotv(view)
            cross = _zero_crossings(_radial_terms(c, v, ndotv, derivative=False)[0][c.faces])
            corners = np.unique(c.faces[cross.face])
            dwkr = np.zeros(len(c.vertices))
            dwkr[corners] = _radial_terms(c, v, ndotv, corners)[1]
            front = (cross.at(ndotv, c.faces) > 0).all(axis=1)
            return cross, front, cross.at(dwkr, c.faces).mean(axis=1), self._segments(cross)
        cross, front, dwkr_mean, segments = self._per_view(view, "radial", radial)
        fs = c.feature_size
        strength = sign * dwkr_mean * fs * fs
        keep = front & (strength > threshold)
        return LineSet(kind, segments[keep], strength[keep], cross.face[keep])

    def suggestive_contours(self, view, threshold: float = SUGGESTIVE_CONTOUR_THRESHOLD) -> LineSet:
        """Suggestive contours: ``k_r = 0`` with ``D_w k_r fs^2 > threshold`` on front faces (DeCarlo 2003)."""
        return self._radial_zero_set(view, +1.0, threshold, "suggestive_contours")

    def suggestive_highlights(self, view, threshold: float = SUGGESTIVE_HIGHLIGHT_THRESHOLD) -> LineSet:
        """Suggestive highlights: ``k_r = 0`` with ``-D_w k_r fs^2 > threshold`` on front faces
        (DeCarlo and Rusinkiewicz 2007, "Highlight lines for conveying shape"): maxima of ``n . v``
        along ``w``, where suggestive contours are its minima."""
        return self._radial_zero_set(view, -1.0, threshold, "suggestive_highlights")

    # ---- view-independent -----------------------------------------------------------------

    def ridges(self, threshold: float = RIDGE_THRESHOLD, sharpness: float = RIDGE_SHARPNESS) -> LineSet:
        """Ridges: maxima of ``k1`` along ``pdir1`` (Ohtake et al. 2004), kept where
        ``(k1 - |k2|) fs > threshold`` and ``-D^2_e1 k1 fs^3 > sharpness``."""
        key = ("ridges", float(threshold), float(sharpness))
        if key not in self._cache:
            c = self.curvature
            self._cache[key] = self._extremal(c.k1, c.k2, c.pdir1, c.dcurv[:, 0], threshold, sharpness, "ridges")
        return self._cache[key]

    def valleys(self, threshold: float = RIDGE_THRESHOLD, sharpness: float = RIDGE_SHARPNESS) -> LineSet:
        """Valleys: minima of ``k2`` along ``pdir2``, kept where ``(-k2 - |k1|) fs > threshold`` and
        ``D^2_e2 k2 fs^3 > sharpness`` (the ridges of the surface with its normal reversed)."""
        key = ("valleys", float(threshold), float(sharpness))
        if key not in self._cache:
            c = self.curvature
            self._cache[key] = self._extremal(-c.k2, -c.k1, c.pdir2, -c.dcurv[:, 3], threshold, sharpness,
                                              "valleys")
        return self._cache[key]

    def _extremal(self, kmax, kother, direction, derivative, threshold, sharpness, kind):
        """Zero crossings of ``derivative = D_direction kmax`` that are maxima of ``kmax`` (Ohtake et al. 2004).

        Principal directions are defined up to sign, and ``derivative`` is odd in the direction, so per
        face the corners are aligned with corner 0 before looking for a sign change. A crossing is a
        maximum when the in-face gradient of the derivative points against the aligned direction; that
        gradient along the direction estimates ``D^2 kmax``. The two filters reject near-umbilic points,
        whose principal directions are noise (``kmax - |kother|`` small: spheres), and flat maxima, where
        ``kmax`` is constant along its line of curvature (``D^2 kmax = 0``: the tube of a torus).
        """
        c = self.curvature
        F = c.faces
        dirs = direction[F]                                                  # (m, 3, 3)
        flip = np.where(_dot(dirs, dirs[:, :1]) < 0, -1.0, 1.0)             # (m, 3)
        e = derivative[F] * flip
        cross = _zero_crossings(e)
        f = cross.face
        # In-face gradient of the linear interpolant: grad = sum_j e_j grad(lambda_j),
        # grad(lambda_j) = n_f x (P_{j+2} - P_{j+1}) / (2 A).
        P = c.vertices[F[f]]
        E = P[:, [2, 0, 1]] - P[:, [1, 2, 0]]
        nrm = np.cross(E[:, 0], E[:, 1])
        twice_area = np.linalg.norm(nrm, axis=1)
        grad_lambda = np.cross(nrm[:, None] / twice_area[:, None, None], E) / twice_area[:, None, None]
        grad_e = np.einsum("kj,kji->ki", e[f], grad_lambda)
        mean_dir = _normalize(np.einsum("kj,kji->ki", flip[f], dirs[f]))
        second = _dot(grad_e, mean_dir)                                      # (k,) D^2 kmax, 1 / units^3
        ends_k = cross.interpolate(kmax[F])                                  # (k, 2)
        ends_other = cross.interpolate(kother[F])
        fs = c.feature_size
        strength = ends_k.mean(axis=1) * fs
        anisotropy = (ends_k - np.abs(ends_other)).min(axis=1) * fs
        keep = (anisotropy > threshold) & (-second * fs ** 3 > sharpness)
        return LineSet(kind, self._segments(cross)[keep], strength[keep], f[keep])


# ---- ray-miss test for the exterior silhouette ------------------------------------------


def _rays_hit(vertices, faces, targets, eye, forward, perspective):
    """(q,) bool: does the ray from the eye (or, orthographic, along ``forward``) through each target hit a face?

    Triangles and targets are projected onto the image plane (central projection about the eye, or
    parallel along ``forward``), binned on a uniform grid by their bounding boxes, and tested for
    containment (barycentric coordinates >= 0) against the candidates of each target's cell.
    """
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = _normalize(np.cross(forward, up))
    up = np.cross(right, forward)
    basis = np.stack([right, up], axis=1)                                    # (3, 2)

    def project(x):
        rel = x - eye
        if not perspective:
            return rel @ basis
        depth = rel @ forward
        if np.any(depth <= 0):
            raise SceneError(f"exterior silhouette: {int(np.count_nonzero(depth <= 0))} points lie behind the "
                             f"eye {np.asarray(eye).tolist()} (looking along {np.round(forward, 4).tolist()}); "
                             "move the eye out of the mesh or use an orthographic camera")
        return (rel @ basis) / depth[:, None]

    xy = project(vertices)
    q = project(targets)
    tri = xy[faces]                                                          # (m, 3, 2)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    origin = lo.min(axis=0)
    extent = np.maximum(hi.max(axis=0) - origin, 1e-300)
    grid = int(np.clip(np.sqrt(len(faces)) / 2, 1, 1024))
    cell = extent / grid
    c0 = np.clip(((lo - origin) / cell).astype(np.int64), 0, grid - 1)      # (m, 2)
    c1 = np.clip(((hi - origin) / cell).astype(np.int64), 0, grid - 1)
    nx, ny = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
    count = nx * ny
    tri_of = np.repeat(np.arange(len(faces)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    cell_of = (c0[tri_of, 1] + local // nx[tri_of]) * grid + c0[tri_of, 0] + local % nx[tri_of]
    order = np.argsort(cell_of, kind="stable")
    cell_sorted, tri_sorted = cell_of[order], tri_of[order]
    start = np.searchsorted(cell_sorted, np.arange(grid * grid), side="left")
    stop = np.searchsorted(cell_sorted, np.arange(grid * grid), side="right")

    qc = np.floor((q - origin) / cell).astype(np.int64)
    inside_grid = np.all((qc >= 0) & (qc < grid), axis=1)
    qcell = np.where(inside_grid, qc[:, 1] * grid + qc[:, 0], 0)
    ncand = np.where(inside_grid, stop[qcell] - start[qcell], 0)
    pair_q = np.repeat(np.arange(len(q)), ncand)
    offset = np.arange(int(ncand.sum())) - np.repeat(np.cumsum(ncand) - ncand, ncand)
    pair_t = tri_sorted[np.repeat(start[qcell], ncand) + offset]

    a, b, cc = tri[pair_t, 0], tri[pair_t, 1], tri[pair_t, 2]
    p = q[pair_q]

    def cross2(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    denom = cross2(b - a, cc - a)
    ok = np.abs(denom) > 0
    safe = np.where(ok, denom, 1.0)
    lam_b = cross2(p - a, cc - a) / safe
    lam_c = cross2(b - a, p - a) / safe
    hit = ok & (lam_b >= 0) & (lam_c >= 0) & (lam_b + lam_c <= 1)
    return np.bincount(pair_q[hit], minlength=len(q)) > 0
