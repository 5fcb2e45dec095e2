"""Float64 references of the lighting models L1 and L2 for one volume (thesis 3.4, Eq. 3.4-3.5).

Implements docs/rendering-model.md, "Lighting models", for a scene of one volume leaf whose
boundary is its own box (no CSG, no materials), with the same discretization as the GPU
(``glsl/lib/lighting.glsl``): camera-ray samples at the midpoints of ``n = ceil(L / s)``
sub-intervals of the box chord, and per sample and light a shadow ray over the chord of the box
between the sample and the light (at most ``shadow_length``), sampled at the midpoints of a
lattice of cells of ``h = shadow_step_factor * world_step`` anchored at the light-side end of
the chord (``ceil(len / h)`` cells, the last one partial and weighted by its length).

L2 (:func:`render_l2_reference`) adds single scattering with the GPU's scatter-sample placement
and weights (``scatterEstimate`` in ``glsl/lib/lighting.glsl``, :func:`scatter_estimate`).

Also the pieces the GPU uses, for numerical tests: :func:`henyey_greenstein` (Eq. 3.4),
:func:`shadow_transmittance` (Eq. 3.5) and :func:`scatter_estimate`.
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from ..scene.camera import Camera
from ..scene.scene import Leaf, Scene
from ..scene.transfer import OPAQUE_EPSILON
from ..scene.transform import transform_points
from .shading import GRADIENT_EPSILON, VolumeSampler, _unit

#: |g| is clamped to this (the GPU's HG_G_LIMIT): the g -> +-1 lobe is a delta.
HG_G_LIMIT = 0.999
#: A point light closer than this (mm) to a sample: zero-length shadow ray, T = 1.
SHADOW_MIN_LENGTH = 1e-6
#: Most shadow samples evaluated in one batch (memory bound).
MAX_SHADOW_BATCH = 1 << 21
#: Gradient (normalized value per voxel) at which a sample gets the most scatter samples (GPU SCATTER_GRADIENT_FULL).
SCATTER_GRADIENT_FULL = 0.05
#: Angle between successive scatter-sample directions around the axis (GPU GOLDEN_ANGLE), rad.
GOLDEN_ANGLE = 2.39996323


def henyey_greenstein(cos_theta, g: float) -> np.ndarray:
    """Henyey–Greenstein phase function (thesis Eq. 3.4), 1/sr.

    Parameters
    ----------
    cos_theta : array of float in [-1, 1]
        Cosine of the angle between the light's propagation direction and the scattered
        direction (the thesis writes ``+ 2 g cos`` with the angle measured to the direction
        towards the light; the two agree).
    g : float in [-1, 1]
        Mean cosine: > 0 forward, < 0 backward, 0 isotropic (1 / 4 pi). Clamped to
        ``+-HG_G_LIMIT`` so g = +-1 stays finite (the exact limit is a delta lobe).

    Returns
    -------
    ndarray of float64, same shape as ``cos_theta``; integrates to 1 over the sphere.
    """
    g = float(np.clip(g, -HG_G_LIMIT, HG_G_LIMIT))
    c = np.clip(np.asarray(cos_theta, np.float64), -1.0, 1.0)
    # 1 + g^2 - 2 g c as a sum of two non-negative terms (no cancellation at the peak; the GPU's form).
    denom = (1.0 - g) ** 2 + 2.0 * g * (1.0 - c) if g >= 0 else (1.0 + g) ** 2 - 2.0 * g * (1.0 + c)
    denom = np.maximum(denom, 1e-12)
    return (1.0 - g * g) / (4.0 * np.pi * denom**1.5)


def _box_interval(voxel_from_world, lo, hi, origins, directions):
    """Per ray (K,) the world t interval [t_enter, t_exit] inside the voxel box [lo, hi]."""
    o = transform_points(voxel_from_world, origins)
    d = directions @ voxel_from_world[:3, :3].T
    d = np.where(np.abs(d) < 1e-30, 1e-30, d)
    ta, tb = (lo - o) / d, (hi - o) / d
    return np.max(np.minimum(ta, tb), axis=1), np.min(np.maximum(ta, tb), axis=1)


def shadow_transmittance(leaf: Leaf, points, to_light, t_max, shadow_step_factor: float = 1.0) -> np.ndarray:
    """Transmittance T = exp(-integral of sigma) (thesis Eq. 3.5) along shadow rays through one volume leaf.

    Parameters
    ----------
    leaf : Leaf
        A volume leaf; the shadow ray sees its box of whole voxels.
    points : (K, 3) float, mm, world
        Shadow-ray origins (the shaded samples).
    to_light : (K, 3) float
        Unit directions towards the light.
    t_max : (K,) float, mm
        Shadow-ray lengths (distance to a point light, ``inf`` for a directional one).
    shadow_step_factor : float, > 0
        Step in units of the leaf's smallest world voxel edge.

    Returns
    -------
    (K,) float64 in [0, 1]; 1 where the ray has zero length or misses the box.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    to_light = np.asarray(to_light, np.float64).reshape(-1, 3)
    t_max = np.broadcast_to(np.asarray(t_max, np.float64), (len(points),))
    sampler = VolumeSampler(leaf)
    lo, hi = leaf.volume.box_corners_voxel()
    t0, t1 = _box_interval(sampler.voxel_from_world, lo, hi, points, to_light)
    t0, t1 = np.maximum(t0, 0.0), np.minimum(t1, t_max)
    length = np.where(t1 > t0, t1 - t0, 0.0)
    step = shadow_step_factor * leaf.world_step()
    n = np.where(length > 0, np.maximum(np.ceil(length / step), 1), 0).astype(np.int64)
    tau = np.zeros(len(points))
    # Batches of rays whose expanded shadow samples stay within MAX_SHADOW_BATCH.
    cum = np.cumsum(n)
    start = 0
    while start < len(points):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + MAX_SHADOW_BATCH, side="right")), start + 1)
        sel = np.arange(start, stop)
        start = stop
        sel = sel[n[sel] > 0]
        if not len(sel):
            continue
        ray = np.repeat(sel, n[sel])
        first = np.repeat(np.cumsum(n[sel]) - n[sel], n[sel])
        i = np.arange(len(ray)) - first
        # Lattice anchored at the light-side end t1 (as the GPU): sample k at t1 - (k + 0.5) h,
        # the last one weighted by the remainder, so T is exactly monotone along a shadow ray.
        h = np.maximum(step, length / np.maximum(n, 1))[ray]
        weight = np.where(i == n[ray] - 1, length[ray] - (n[ray] - 1) * h, h)
        t = t1[ray] - (i + 0.5) * h
        sigma = _extinction(sampler, points[ray] + t[:, None] * to_light[ray])
        tau += np.bincount(ray, sigma * weight, minlength=len(points))
    return np.exp(-tau)


def _central_gradient(sampler: VolumeSampler, p_voxel) -> np.ndarray:
    """(K, 3) central-difference gradient of w in voxel units (taps clamped to the volume, as the GPU)."""
    K = len(p_voxel)
    offs = np.concatenate([p_voxel + e for e in np.eye(3)] + [p_voxel - e for e in np.eye(3)])
    wg = sampler.values(offs).reshape(6, K)
    return 0.5 * (wg[:3] - wg[3:]).T


def scatter_estimate(leaf: Leaf, p_voxel, w0, gradient, scatter_samples: int = 15, scatter_radius: float = 3.0) -> np.ndarray:
    """Local scattering estimate A(x) in [0, 1] of L2 (thesis 3.4), as ``scatterEstimate`` on the GPU.

    The weighted mean scattering opacity ``1 - exp(-sigma h)`` (h: the leaf's smallest world voxel
    edge) of ``m = 1 + floor((scatter_samples - 1) min(|g| / 0.05, 1))`` scatter samples at radii
    ``r_k = scatter_radius (k + 1) / m`` voxels along directions ``normalize(u + 0.5 (cos phi_k e1 +
    sin phi_k e2))``, ``phi_k = k x golden angle``, around ``u = -g / |g|`` (``(0, 0, 1)`` where
    |g| <= 1e-4), ``e1 = normalize(u x x)`` (``u x y`` where |u_x| >= 0.9), ``e2 = u x e1``; each
    position clamped to the voxel centres. Weights ``w_k = (1e-3 + G_k) / (1 + r_k)`` with
    ``G_k = |w_k - w_(k-1)| / (r_k - r_(k-1))`` along the chain (``w_(-1) = w0``, ``r_(-1) = 0``).

    Parameters
    ----------
    leaf : Leaf
        A volume leaf.
    p_voxel : (K, 3) float
        Sample positions in the leaf's voxel coordinates.
    w0 : (K,) float
        Normalized values at the samples.
    gradient : (K, 3) float
        Gradients of w in voxel units at the samples (central differences).
    scatter_samples : int in 1..15
    scatter_radius : float, voxels

    Returns
    -------
    (K,) float64 in [0, 1].
    """
    sampler = VolumeSampler(leaf)
    p_voxel = np.asarray(p_voxel, np.float64).reshape(-1, 3)
    g = np.asarray(gradient, np.float64).reshape(-1, 3)
    K = len(p_voxel)
    g_length = np.linalg.norm(g, axis=1)
    m = 1 + np.floor((max(int(scatter_samples), 1) - 1) * np.minimum(g_length / SCATTER_GRADIENT_FULL, 1.0)).astype(np.int64)
    u = np.where((g_length > GRADIENT_EPSILON)[:, None], -g / np.maximum(g_length, 1e-300)[:, None], [0.0, 0.0, 1.0])
    e1 = np.where((np.abs(u[:, 0]) < 0.9)[:, None], np.cross(u, [1.0, 0.0, 0.0]), np.cross(u, [0.0, 1.0, 0.0]))
    e1 = _unit(e1)
    e2 = np.cross(u, e1)
    upper = np.asarray(leaf.volume.shape, float) - 1.0
    h = leaf.world_step()
    w_previous, r_previous = np.asarray(w0, np.float64).copy(), np.zeros(K)
    weight_sum, scatter_sum = np.zeros(K), np.zeros(K)
    for k in range(int(m.max()) if K else 0):
        on = k < m
        r = scatter_radius * (k + 1) / m
        phi = GOLDEN_ANGLE * k
        direction = _unit(u + 0.5 * (np.cos(phi) * e1 + np.sin(phi) * e2))
        w = sampler.values(np.clip(p_voxel + r[:, None] * direction, 0.0, upper))
        gradient_k = np.abs(w - w_previous) / np.maximum(r - r_previous, 1e-6)
        weight = np.where(on, (1e-3 + gradient_k) / (1.0 + r), 0.0)
        alpha = np.minimum(sampler.tf_rgba(sampler.tf_coordinate(w))[:, 3], 1.0 - OPAQUE_EPSILON)
        sigma = -np.log1p(-alpha) / sampler.unit
        scatter_sum += weight * (1.0 - np.exp(-sigma * h))
        weight_sum += weight
        w_previous, r_previous = np.where(on, w, w_previous), np.where(on, r, r_previous)
    return scatter_sum / np.maximum(weight_sum, 1e-300)


def _extinction(sampler: VolumeSampler, p_world) -> np.ndarray:
    """(K,) extinction sigma (1/mm) of the leaf's TF at world points (no shading)."""
    u = sampler.tf_coordinate(sampler.values(transform_points(sampler.voxel_from_world, p_world)))
    alpha = np.minimum(sampler.tf_rgba(u)[:, 3], 1.0 - OPAQUE_EPSILON)
    return -np.log1p(-alpha) / sampler.unit


def _light_geometry(light, points):
    """Unit directions to a resolved light, shadow-ray lengths and a zero-length mask."""
    if light.kind == "point":
        v = np.asarray(light.position, float)[None, :] - points
        dist = np.linalg.norm(v, axis=1)
        return _unit(v), dist, dist <= SHADOW_MIN_LENGTH
    return np.broadcast_to(-np.asarray(light.direction, float), points.shape), np.full(len(points), np.inf), np.zeros(len(points), bool)


def _check_scene(scene):
    if not isinstance(scene, Scene):
        raise SceneError(f"render_l1_reference: scene must be a Scene, got {type(scene).__name__}")
    leaves = scene.leaves()
    if len(leaves) != 1 or scene.has_csg or not leaves[0].is_volume or not leaves[0].boundary_is_volume_box:
        raise SceneError("render_l1_reference covers one volume leaf with its own box boundary and no CSG; "
                         f"scene {scene.name!r} has {len(leaves)} leaves")
    return leaves[0]


def render_l2_reference(scene: Scene, camera: Camera, step_factor: float = 1.0, early_termination: float = 0.99,
                        shadow_step_factor: float = 1.0, shadow_length: float = None, scatter_g: float = 0.3,
                        scatter_samples: int = 15, scatter_radius: float = 3.0) -> np.ndarray:
    """Render a one-volume scene with the L2 single-scattering model in float64.

    L1 (:func:`render_l1_reference`) plus, per sample and light,
    ``c I_l T_l 4 pi p_HG((-l).v; g) A(x)`` (docs/rendering-model.md, "Lighting models"), with A
    the scatter estimate of :func:`scatter_estimate` and p_HG Eq. 3.4.

    Parameters
    ----------
    scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length
        As :func:`render_l1_reference`.
    scatter_g : float in [-1, 1]
        Henyey-Greenstein g (clamped to +-HG_G_LIMIT).
    scatter_samples : int in 1..15
        Most scatter samples per volume sample.
    scatter_radius : float, voxels
        Distance of the farthest scatter sample.

    Returns
    -------
    (H, W, 4) float64
        Premultiplied RGBA, row 0 = top.
    """
    scatter = {"g": scatter_g, "samples": scatter_samples, "radius": scatter_radius}
    return _render_lit(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, scatter)


def render_l1_reference(scene: Scene, camera: Camera, step_factor: float = 1.0, early_termination: float = 0.99,
                        shadow_step_factor: float = 1.0, shadow_length: float = None) -> np.ndarray:
    """Render a one-volume scene with the L1 light-transport model in float64.

    Parameters
    ----------
    scene : Scene
        One volume leaf with its default box boundary, no CSG; its lights (headlights resolved
        through ``camera``).
    camera : Camera
    step_factor, early_termination : float
        As :func:`glvol.reference.render_reference`.
    shadow_step_factor : float, > 0
        Shadow-ray step in units of the leaf's smallest world voxel edge.
    shadow_length : float, mm, optional
        Longest shadow ray (None: unbounded).

    Returns
    -------
    (H, W, 4) float64
        Premultiplied RGBA (``rgb = C``, ``alpha = 1 - T``), row 0 = top.

    Raises
    ------
    SceneError
        A scene other than one box-bounded volume leaf.
    """
    return _render_lit(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, None)


def _render_lit(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, scatter):
    """L1 (``scatter`` None) or L2 (``scatter``: g, samples, radius) image of a one-volume scene."""
    leaf = _check_scene(scene)
    lights = [light.resolved(camera) for light in scene.lights]
    origins, directions = (a.reshape(-1, 3) for a in camera.rays())
    sampler = VolumeSampler(leaf)
    lo, hi = leaf.volume.box_corners_voxel()
    t0, t1 = _box_interval(sampler.voxel_from_world, lo, hi, origins, directions)
    t0 = np.maximum(t0, 0.0)
    length = np.where(t1 > t0, t1 - t0, 0.0)
    step = step_factor * leaf.world_step()
    n = np.where(length > 0, np.maximum(np.ceil(length / step), 1), 0).astype(np.int64)
    ray = np.repeat(np.arange(len(origins)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    i = np.arange(len(ray)) - first
    d = length[ray] / np.maximum(n[ray], 1)
    t = t0[ray] + (i + 0.5) * d
    p = origins[ray] + t[:, None] * directions[ray]
    view = -directions[ray]

    pv = transform_points(sampler.voxel_from_world, p)
    w = sampler.values(pv)
    rgba = sampler.tf_rgba(sampler.tf_coordinate(w))
    sigma = -np.log1p(-np.minimum(rgba[:, 3], 1.0 - OPAQUE_EPSILON)) / sampler.unit
    albedo = rgba[:, :3]
    color = _lit_color(leaf, sampler, pv, w, p, view, albedo, sigma, lights, shadow_step_factor, shadow_length, scatter)
    out = _composite(ray, sigma, color, d, len(origins), early_termination)
    return out.reshape(camera.height, camera.width, 4)


def _lit_color(leaf, sampler, pv, w, p, view, albedo, sigma, lights, shadow_step_factor, shadow_length, scatter,
               transmittance=None):
    """L1 colour of samples: sum_l I_l [k_a c + T_l (k_d c max(n.l, 0) + k_s max(n.h, 0)^s)] when shaded,
    c sum_l I_l T_l otherwise; with ``scatter`` (L2) plus c sum_l I_l T_l 4 pi p_HG((-l).v) A
    (docs/rendering-model.md, "Lighting models"). ``transmittance(points, to_light, t_max)`` gives
    T_l (default: the box method through ``leaf`` alone, :func:`shadow_transmittance`)."""
    if not lights:
        return albedo.copy()
    K = len(p)
    shaded = np.zeros(K, bool)
    normal = view.copy()
    g = _central_gradient(sampler, pv) if (leaf.shading is not None or scatter is not None) and K else None
    A = None
    if scatter is not None and K:
        A = np.zeros(K)
        lit = sigma > 0
        A[lit] = scatter_estimate(leaf, pv[lit], w[lit], g[lit], scatter["samples"], scatter["radius"])
    if leaf.shading is not None and K:
        shaded = np.linalg.norm(g, axis=1) >= GRADIENT_EPSILON
        normal[shaded] = -_unit(g[shaded] @ sampler.voxel_from_world[:3, :3])
    normal = np.where((np.einsum("ij,ij->i", normal, view) < 0)[:, None], -normal, normal)
    lit = sigma > 0
    out = np.zeros_like(albedo)
    for light in lights:
        to_light, dist, zero = _light_geometry(light, p)
        to_light = np.where(zero[:, None], view, to_light)
        t_max = dist if shadow_length is None else np.minimum(dist, shadow_length)
        T = np.ones(K)
        go = lit & ~zero & (t_max > SHADOW_MIN_LENGTH)
        if transmittance is None:
            T[go] = shadow_transmittance(leaf, p[go], to_light[go], t_max[go], shadow_step_factor)
        else:
            T[go] = transmittance(p[go], to_light[go], t_max[go])
        local = T[:, None] * albedo
        if leaf.shading is not None and np.any(shaded):
            k = leaf.shading
            h = _unit(to_light + view)
            ndl = np.maximum(np.einsum("ij,ij->i", normal, to_light), 0.0)[:, None]
            ndh = np.maximum(np.einsum("ij,ij->i", normal, h), 0.0)[:, None]
            direct = k.diffuse * ndl * albedo + k.specular * ndh**k.shininess
            local[shaded] = (k.ambient * albedo + T[:, None] * direct)[shaded]
        if A is not None:
            # Single scattering towards the viewer: light propagates along -l, leaves along v.
            phase = 4.0 * np.pi * henyey_greenstein(np.einsum("ij,ij->i", -to_light, view), scatter["g"])
            local += (T * phase * A)[:, None] * albedo
        out += (np.asarray(light.color, float) * light.intensity)[None, :] * local
    return out


def _composite(ray, sigma, color, d, rays: int, early_termination: float) -> np.ndarray:
    """Front-to-back emission-absorption compositing (Eq. 2.2) of samples ordered by (ray, t)."""
    out = np.zeros((rays, 4))
    if not len(ray):
        return out
    counts = np.bincount(ray, minlength=rays)
    width = int(counts.max())
    first = np.cumsum(counts) - counts
    col = np.arange(len(ray)) - first[ray]
    transmit = np.ones((rays, width))
    transmit[ray, col] = np.exp(-sigma * d)
    before = np.cumprod(np.hstack([np.ones((rays, 1)), transmit[:, :-1]]), axis=1)
    # A ray stops after the sample at which its opacity reaches early_termination.
    opacity_after = 1.0 - before * transmit
    reached = opacity_after >= early_termination
    stopped_before = np.cumsum(reached, axis=1) - reached > 0
    keep = ~stopped_before[ray, col]
    weight = before[ray, col] * (1.0 - transmit[ray, col]) * keep
    for c in range(3):
        out[:, c] = np.bincount(ray, weight * color[:, c], minlength=rays)
    final = np.where(stopped_before, 1.0, transmit).prod(axis=1)
    out[:, 3] = 1.0 - final
    return out


def traced_shadow_transmittance(scene: Scene, points, to_light, t_max, shadow_step_factor: float = 1.0,
                                geometry=None, tables=None) -> np.ndarray:
    """Transmittance T = exp(-integral of sigma) (thesis Eq. 3.5) along shadow rays through the scene's
    boundary meshes and CSG (``shadow_geometry = "meshes"``; docs/rendering-model.md, "Lighting models").

    The shadow ray ``x + s l``, ``0 <= s <= t_max``, is a ray like a camera ray: its fragments with
    every leaf boundary (:func:`glvol.reference.ray_fragments`), grouped, give per gap the active
    leaves (inside and every CSG ancestor true, :func:`glvol.reference.csg.build_gaps`). In each gap
    ``[a, b]`` (clipped to ``[0, t_max]``) an active volume leaf adds the midpoint rule on
    ``n = ceil((b - a) / h)`` cells of ``h = shadow_step_factor * world_step`` anchored at ``b`` (the
    last cell partial), an active material leaf ``sigma_t (b - a)``; emission-only leaves add nothing.

    Parameters
    ----------
    scene : Scene
    points : (K, 3) float, mm, world
        Shadow-ray origins.
    to_light : (K, 3) float
        Unit directions towards the light.
    t_max : (K,) float, mm
        Shadow-ray lengths (``inf`` for a directional light without ``shadow_length``).
    shadow_step_factor : float, > 0
    geometry, tables : optional
        Precomputed ``leaf_geometry`` per leaf and ``CSGTables`` (reuse across calls).

    Returns
    -------
    (K,) float64 in [0, 1].
    """
    from .csg import CSGTables, build_gaps
    from .intersect import leaf_geometry, ray_fragments

    points = np.asarray(points, np.float64).reshape(-1, 3)
    to_light = np.asarray(to_light, np.float64).reshape(-1, 3)
    K = len(points)
    t_max = np.broadcast_to(np.asarray(t_max, np.float64), (K,))
    tau = np.zeros(K)
    leaves = scene.leaves()
    if K == 0 or not leaves:
        return np.exp(-tau)
    geometry = geometry if geometry is not None else [leaf_geometry(l) for l in leaves]
    tables = tables if tables is not None else CSGTables(scene.items, leaves)
    gaps = build_gaps(ray_fragments(scene, points, to_light, geometry), len(leaves), tables)
    a = np.maximum(gaps.t0, 0.0)
    b = np.minimum(gaps.t1, t_max[gaps.ray])
    length = np.where(np.isfinite(b) & (b > a), b - a, 0.0)
    for li, leaf in enumerate(leaves):
        if leaf.emission_only:
            continue
        g = np.nonzero(gaps.active[:, li] & (length > 0))[0]
        if not len(g):
            continue
        if not leaf.is_volume:
            tau += np.bincount(gaps.ray[g], leaf.material.extinction * length[g], minlength=K)
            continue
        sampler = VolumeSampler(leaf)
        step = shadow_step_factor * leaf.world_step()
        n = np.maximum(np.ceil(length[g] / step), 1).astype(np.int64)
        h = np.maximum(step, length[g] / n)
        cell = np.repeat(np.arange(len(g)), n)
        k = np.arange(len(cell)) - np.repeat(np.cumsum(n) - n, n)
        weight = np.where(k == n[cell] - 1, length[g][cell] - (n[cell] - 1) * h[cell], h[cell])
        ray = gaps.ray[g][cell]
        s = b[g][cell] - (k + 0.5) * h[cell]  # the lattice anchored at the gap's light-side end
        sigma = _extinction(sampler, points[ray] + s[:, None] * to_light[ray])
        tau += np.bincount(ray, sigma * weight, minlength=K)
    return np.exp(-tau)


def render_l2_traced_reference(scene: Scene, camera: Camera, step_factor: float = 1.0, early_termination: float = 0.99,
                               shadow_step_factor: float = 1.0, shadow_length: float = None, scatter_g: float = 0.3,
                               scatter_samples: int = 15, scatter_radius: float = 3.0) -> np.ndarray:
    """:func:`render_l1_traced_reference` under L2: plus single scattering with the scatter estimate
    of :func:`scatter_estimate` (as :func:`render_l2_reference`), the shadow rays through the
    boundary meshes and CSG."""
    scatter = {"g": scatter_g, "samples": scatter_samples, "radius": scatter_radius}
    return _render_lit_traced(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, scatter)


def render_l1_traced_reference(scene: Scene, camera: Camera, step_factor: float = 1.0, early_termination: float = 0.99,
                               shadow_step_factor: float = 1.0, shadow_length: float = None) -> np.ndarray:
    """Render a scene of volumes and homogeneous regions under L1 with shadow rays through the
    boundary meshes and CSG (:func:`traced_shadow_transmittance`), in float64.

    Camera rays are walked as by :func:`glvol.reference.render_reference` (fragments, groups,
    CSG, midpoint samples of each segment with an active volume at ``step_factor`` times the
    finest active volume's step, material-only segments in one exact step); each lit sample of an
    active volume leaf is coloured by the L1 rule of docs/rendering-model.md ("Lighting models"),
    material interiors emit unlit.

    Parameters
    ----------
    scene : Scene
        Volume leaves (any boundary mesh), material leaves, any CSG; no visible surfaces.
    camera : Camera
    step_factor, early_termination, shadow_step_factor, shadow_length
        As :func:`render_l1_reference`.

    Returns
    -------
    (H, W, 4) float64 premultiplied RGBA, row 0 = top.

    Raises
    ------
    SceneError
        A scene with a visible surface (surfaces are outside this reference).
    """
    return _render_lit_traced(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, None)


def _render_lit_traced(scene, camera, step_factor, early_termination, shadow_step_factor, shadow_length, scatter):
    """L1 (``scatter`` None) or L2 (``scatter``: g, samples, radius) image with traced shadow rays."""
    from .csg import CSGTables, build_gaps
    from .intersect import leaf_geometry, ray_fragments

    if not isinstance(scene, Scene):
        raise SceneError(f"render_l1_traced_reference: scene must be a Scene, got {type(scene).__name__}")
    leaves = scene.leaves()
    surfaced = [l.name for l in leaves if l.material.surface.visible]
    if surfaced:
        raise SceneError(f"render_l1_traced_reference covers no visible surfaces; leaves {surfaced} have one")
    lights = [light.resolved(camera) for light in scene.lights]
    origins, directions = (a.reshape(-1, 3) for a in camera.rays())
    N = len(origins)
    geometry = [leaf_geometry(l) for l in leaves]
    tables = CSGTables(scene.items, leaves)
    gaps = build_gaps(ray_fragments(scene, origins, directions, geometry), len(leaves), tables)
    is_volume = np.array([l.is_volume for l in leaves])
    steps = np.array([l.world_step() if l.is_volume else np.inf for l in leaves])
    mat_sigma = np.array([0.0 if l.is_volume else l.material.extinction for l in leaves])
    mat_color = np.array([l.material.color for l in leaves], np.float64)
    L = gaps.t1 - gaps.t0
    usable = np.isfinite(gaps.t1) & (L > 0)
    volume_active = gaps.active & is_volume[None, :]
    any_volume = volume_active.any(axis=1)
    seg_sigma = gaps.active.astype(np.float64) @ mat_sigma
    seg_emit = gaps.active.astype(np.float64) @ (mat_sigma[:, None] * mat_color)
    seg = np.nonzero(usable & (any_volume | (seg_sigma > 0)))[0]
    n = np.ones(len(seg), np.int64)
    vol = any_volume[seg]
    if np.any(vol):
        s = step_factor * np.min(np.where(volume_active[seg[vol]], steps[None, :], np.inf), axis=1)
        n[vol] = np.maximum(np.ceil(L[seg[vol]] / s), 1).astype(np.int64)
    g = np.repeat(seg, n)
    i = np.arange(len(g)) - np.repeat(np.cumsum(n) - n, n)
    d = L[g] / np.repeat(n, n)
    t = gaps.t0[g] + (i + 0.5) * d
    ray = gaps.ray[g]
    p = origins[ray] + t[:, None] * directions[ray]
    view = -directions[ray]
    sigma = seg_sigma[g].copy()
    emit = seg_emit[g].copy()
    shadow = (lambda q, l, tm: traced_shadow_transmittance(scene, q, l, tm, shadow_step_factor, geometry, tables))
    for li, leaf in enumerate(leaves):
        if not leaf.is_volume:
            continue
        m = np.nonzero(volume_active[g, li])[0]
        if not len(m):
            continue
        sampler = VolumeSampler(leaf)
        pv = transform_points(sampler.voxel_from_world, p[m])
        w = sampler.values(pv)
        rgba = sampler.tf_rgba(sampler.tf_coordinate(w))
        s_leaf = -np.log1p(-np.minimum(rgba[:, 3], 1.0 - OPAQUE_EPSILON)) / sampler.unit
        color = rgba[:, :3]
        if not leaf.emission_only:
            color = _lit_color(leaf, sampler, pv, w, p[m], view[m], color, s_leaf, lights, shadow_step_factor,
                               shadow_length, scatter, shadow)
        sigma[m] += s_leaf
        emit[m] += s_leaf[:, None] * color
    color = np.divide(emit, sigma[:, None], out=np.zeros_like(emit), where=sigma[:, None] > 0)
    return _composite(ray, sigma, color, d, N, early_termination).reshape(camera.height, camera.width, 4)
