"""Reflection and refraction at a smooth interface in float64 (thesis 2.1, Algorithm 1; 4.6).

The twin of ``glsl/lib/optics.glsl``, vectorized over rays. Conventions: ``d`` unit incident
directions, ``n`` unit normals facing the incident side (``d . n < 0``), ``eta = n_incident /
n_transmitted``. Reflected and transmitted weights are ``R`` and ``1 - R``.
"""
from __future__ import annotations

import numpy as np


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def reflect(d, n) -> np.ndarray:
    """(..., 3) mirror directions of ``d`` about ``n``."""
    d, n = np.asarray(d, np.float64), np.asarray(n, np.float64)
    return d - 2.0 * _dot(d, n)[..., None] * n


def transmitted_sine2(cos_i, eta) -> np.ndarray:
    """sin^2 of the transmitted angle (above 1: total internal reflection)."""
    cos_i = np.asarray(cos_i, np.float64)
    return np.asarray(eta, np.float64) ** 2 * np.maximum(1.0 - cos_i * cos_i, 0.0)


def refract(d, n, eta):
    """Snell's law: ``(t, ok)``, the (..., 3) transmitted directions and where they exist (False:
    total internal reflection, ``t`` zero there)."""
    d, n = np.asarray(d, np.float64), np.asarray(n, np.float64)
    eta = np.asarray(eta, np.float64)
    cos_i = np.clip(-_dot(d, n), 0.0, 1.0)
    sin2_t = transmitted_sine2(cos_i, eta)
    ok = sin2_t <= 1.0
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    t = eta[..., None] * d + (eta * cos_i - cos_t)[..., None] * n
    t = t / np.linalg.norm(t, axis=-1, keepdims=True)
    return np.where(ok[..., None], t, 0.0), ok


def fresnel_dielectric(cos_i, eta) -> np.ndarray:
    """Exact unpolarized reflectance (mean of the s and p Fresnel equations); 1 under TIR."""
    cos_i = np.clip(np.asarray(cos_i, np.float64), 0.0, 1.0)
    eta = np.asarray(eta, np.float64)
    sin2_t = transmitted_sine2(cos_i, eta)
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
        rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return np.where(sin2_t >= 1.0, 1.0, 0.5 * (rs * rs + rp * rp))


def fresnel_schlick(cos_i, eta) -> np.ndarray:
    """Schlick's approximation ``R0 + (1 - R0)(1 - c)^5`` with c the cosine on the thinner side; 1 under TIR."""
    cos_i = np.clip(np.asarray(cos_i, np.float64), 0.0, 1.0)
    eta = np.asarray(eta, np.float64)
    r0 = ((eta - 1.0) / (eta + 1.0)) ** 2
    sin2_t = transmitted_sine2(cos_i, eta)
    c = np.where(eta > 1.0, np.sqrt(np.maximum(1.0 - sin2_t, 0.0)), cos_i)
    return np.where((eta > 1.0) & (sin2_t >= 1.0), 1.0, r0 + (1.0 - r0) * (1.0 - c) ** 5)


def critical_cosine(eta) -> np.ndarray:
    """cos of the critical angle for ``eta > 1`` (rays at larger angles are totally reflected)."""
    eta = np.asarray(eta, np.float64)
    return np.sqrt(np.maximum(1.0 - 1.0 / (eta * eta), 0.0))


def slab_offset(thickness, cos_i, ior) -> np.ndarray:
    """Closed-form lateral displacement of a ray through a parallel slab of index ``ior`` (in
    vacuum/air of index 1): ``d = thickness sin(i) (1 - cos(i) / sqrt(ior^2 - sin^2(i)))``."""
    cos_i = np.asarray(cos_i, np.float64)
    sin_i = np.sqrt(np.maximum(1.0 - cos_i * cos_i, 0.0))
    return thickness * sin_i * (1.0 - cos_i / np.sqrt(ior * ior - sin_i * sin_i))


def optical_paths_reference(scene, optics: dict, origins, directions, max_depth: int = 8, min_weight: float = 1e-3,
                            fresnel: str = "exact") -> list:
    """Float64 optical paths of rays through mirror and glass leaves: the rules of
    ``glsl/optics/paths.comp`` (glvol.render.optics.trace_optical_paths), recursive with an
    explicit stack, one ray at a time.

    Each branch's fragments and inside state come from :func:`glvol.reference.ray_fragments` and
    :func:`glvol.reference.csg.build_gaps`; the medium at a point is the dielectric leaf of
    highest GPU leaf index that contains it (vacuum outside all); the branch is attenuated by
    Beer-Lambert per stretch and splits at the first group holding a leaf with optics: a mirror
    into one reflected child (``reflectance``), glass into reflected (R) and refracted (1 - R)
    children with the exact Fresnel reflectance (``fresnel="schlick"``: Schlick's), ``eta`` the
    indices before and after the group; total internal reflection gives the reflected child only.
    Children deeper than ``max_depth`` end at the depth limit; children whose largest channel is
    below ``min_weight`` are dropped.

    Parameters
    ----------
    scene : Scene
    optics : dict
        Leaf name -> glvol.render.optics.Dielectric or Mirror.
    origins, directions : (N, 3) float

    Returns
    -------
    list of dict per ray: ``escaped``, ``depth_limited``, ``dropped``, ``absorbed`` (rgb),
    ``branches`` (int) and ``terminals``: ``[(origin, direction, weight, depth, kind)]`` with
    kind ``"escaped"`` or ``"depth_limit"``, in the order the GPU writes them (depth first, the
    reflected child popped after the refracted one).
    """
    from ..render.optics import Dielectric, Mirror
    from ..render.records import gpu_leaf_order
    from .csg import CSGTables, build_gaps
    from .intersect import leaf_geometry, ray_fragments

    leaves = scene.leaves()
    rank = {id(l): i for i, l in enumerate(gpu_leaf_order(scene))}
    gpu_rank = np.array([rank[id(l)] for l in leaves])
    kind = [optics.get(l.name) for l in leaves]
    geometry = [leaf_geometry(l) for l in leaves]
    tables = CSGTables(scene.items, leaves)
    schlick = fresnel == "schlick"

    def medium(inside):
        glass = [i for i in range(len(leaves)) if inside[i] and isinstance(kind[i], Dielectric)]
        return max(glass, key=lambda i: gpu_rank[i]) if glass else None

    def index(m):
        return 1.0 if m is None else kind[m].ior

    def absorption(m):
        return np.zeros(3) if m is None else np.asarray(kind[m].absorption, np.float64)

    results = []
    for o0, d0 in zip(np.asarray(origins, np.float64).reshape(-1, 3), np.asarray(directions, np.float64).reshape(-1, 3)):
        r = {"escaped": np.zeros(3), "depth_limited": np.zeros(3), "dropped": np.zeros(3), "absorbed": np.zeros(3),
             "branches": 0, "terminals": []}
        stack = [(o0, d0 / np.linalg.norm(d0), np.ones(3), 0)]
        while stack:
            o, d, w, depth = stack.pop()
            r["branches"] += 1
            frags = ray_fragments(scene, o[None], d[None], geometry)
            gaps = build_gaps(frags, len(leaves), tables)
            m = medium(gaps.inside[0])
            hit, t_last = None, 0.0
            for g in range(len(gaps.t0) - 1):  # gap g ends at group g
                members = np.nonzero(gaps.gap_before == g)[0]
                t_group = frags.t[members[0]]
                kept = w * np.exp(-absorption(m) * (t_group - t_last))
                r["absorbed"] += w - kept
                w = kept
                t_last = frags.t[members[-1]]
                optical = [f for f in members if kind[frags.leaf[f]] is not None]
                if optical:
                    hit = (optical[0], gaps.inside[g + 1])
                    break
                m = medium(gaps.inside[g + 1])
            if hit is None:
                r["terminals"].append((o, d, w, depth, "escaped"))
                r["escaped"] += w
                continue
            f, after = hit
            material = kind[frags.leaf[f]]
            n = frags.face_normal[f] if not material.smooth else frags.normal[f]
            n = -n if frags.is_back[f] else n
            if np.dot(n, d) > 0:
                n = -n
            p = o + frags.t[f] * d
            children = []
            if isinstance(material, Mirror):
                children.append((reflect(d, n), w * material.reflectance))
                r["absorbed"] += w - w * material.reflectance
            else:
                eta = index(m) / index(medium(after))
                cos_i = -np.dot(d, n)
                R = float(fresnel_schlick(cos_i, eta) if schlick else fresnel_dielectric(cos_i, eta))
                t_dir, ok = refract(d, n, eta)
                children.append((reflect(d, n), w * (R if ok else 1.0)))
                if ok and R < 1.0:
                    children.append((t_dir, w - children[0][1]))
            for direction, weight in children:
                if depth + 1 > max_depth:
                    r["terminals"].append((p, direction, weight, depth + 1, "depth_limit"))
                    r["depth_limited"] += weight
                elif weight.max() < min_weight:
                    r["dropped"] += weight
                else:
                    stack.append((p, direction, weight, depth + 1))
        results.append(r)
    return results
