"""The float64 numpy reference renderer (docs/rendering-model.md; thesis 2.2 and 3.2.3).

Independent of OpenGL: rays come from :meth:`Camera.rays`, fragments from an exact
float64 Möller–Trumbore intersection of every leaf boundary (``intersect.py``), inside
states and CSG from ``csg.py``, sampling and lighting from ``shading.py``.

Vectorization. Everything is flat over rays:

1. fragments of all rays -> groups -> gaps (per-ray intervals between groups), each
   with its inside / active / top-level state (a few numpy passes, no per-ray loop);
2. every gap with something active becomes a *segment*; segments with active volumes
   are expanded into midpoint samples, material-only segments into one exact step;
   visible surface crossings become surface events;
3. rays are cut into chunks that bound memory; per chunk all samples of one leaf are
   evaluated in one ``map_coordinates`` call, events are sorted by (ray, t) and
   composited front to back with a segmented cumulative product of the transmittances
   (Eq. 2.2), honouring early termination per event.
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from ..render.checks import check_renderable
from ..render.records import gpu_leaf_order
from ..scene.camera import Camera
from ..scene.scene import Scene
from .csg import CSGTables, build_gaps
from .intersect import _as_rays, leaf_geometry, ray_fragments
from .shading import VolumeSampler, phong
from ..scene.separable import and_groups, refuse_mip
from ..tf.separable import combine
from ..scene.transfer import OPAQUE_EPSILON

MODES = ("composite", "mip")
#: Most events (samples + surface hits) composited in one chunk of rays.
MAX_EVENTS_PER_CHUNK = 1 << 20
#: Most cells of the (rays x events per ray) transmittance table of one chunk.
MAX_TABLE_CELLS = 1 << 22


def render_reference(scene, camera, step_factor=1.0, early_termination=0.99, mode="composite") -> np.ndarray:
    """Render ``scene`` through ``camera`` with the reference (float64, CPU) renderer.

    Parameters
    ----------
    scene : Scene
    camera : Camera
        Gives the rays (one per pixel, row 0 = top) and resolves headlights.
    step_factor : float, > 0
        Sampling step in units of the smallest world voxel edge of the active volumes
        of a segment.
    early_termination : float in (0, 1]
        A ray stops when its opacity ``1 - T`` reaches this; 1.0 disables it.
        Ignored in MIP mode.
    mode : "composite" | "mip"
        Emission-absorption compositing (Eq. 2.2) or maximum intensity projection.

    Returns
    -------
    (H, W, 4) float64
        Premultiplied RGBA: ``rgb = C``, ``alpha = 1 - T``. Colours are not clamped
        (Phong highlights may exceed 1). Over a background B the pixel is ``C + T B``.

    Raises
    ------
    SceneError
        Wrong argument types, unknown mode, ``step_factor <= 0``, ``early_termination``
        outside (0, 1]; what no renderer can draw (:func:`glvol.render.checks.check_renderable`).
    """
    if not isinstance(camera, Camera):
        raise SceneError(f"render_reference: camera must be a Camera, got {type(camera).__name__}")
    origins, directions = camera.rays()
    lights = [light.resolved(camera) for light in getattr(scene, "lights", [])]
    out = trace_rays(scene, origins, directions, lights, step_factor, early_termination, mode)
    return out.reshape(camera.height, camera.width, 4)


def _check_args(scene, step_factor, early_termination, mode):
    if not isinstance(scene, Scene):
        raise SceneError(f"render_reference: scene must be a Scene, got {type(scene).__name__}")
    if mode not in MODES:
        raise SceneError(f"render_reference: mode must be one of {MODES}, got {mode!r}")
    try:
        sf = float(step_factor)
    except (TypeError, ValueError):
        raise SceneError(f"render_reference: step_factor must be a number, got {step_factor!r}") from None
    if not (np.isfinite(sf) and sf > 0):
        raise SceneError(f"render_reference: step_factor must be finite and > 0, got {step_factor!r}")
    try:
        et = float(early_termination)
    except (TypeError, ValueError):
        raise SceneError(f"render_reference: early_termination must be a number, got {early_termination!r}") from None
    if not (0.0 < et <= 1.0):
        raise SceneError(f"render_reference: early_termination must lie in (0, 1] (1.0 disables it), got {early_termination!r}")
    return sf, et


def trace_rays(scene, origins, directions, lights=(), step_factor=1.0, early_termination=0.99, mode="composite"):
    """Reference radiance of arbitrary rays (the per-ray core of :func:`render_reference`).

    Parameters
    ----------
    scene : Scene
    origins : (..., 3) float, mm, world
    directions : (..., 3) float
        Normalized here.
    lights : list of Light
        Resolved lights (headlights already turned directional via ``Light.resolved``).
    step_factor, early_termination, mode
        As in :func:`render_reference`.

    Returns
    -------
    (N, 4) float64
        Premultiplied RGBA per ray (rays flattened in C order).
    """
    step_factor, early_termination = _check_args(scene, step_factor, early_termination, mode)
    check_renderable(scene)  # what no renderer can draw, refused as the GPU renderers refuse it
    lights = list(lights)
    for light in lights:
        if light.kind == "headlight":
            raise SceneError("trace_rays: resolve headlights first (Light.resolved(camera))")
    O, D = _as_rays(origins, directions)
    N = len(O)
    out = np.zeros((N, 4))
    leaves = scene.leaves()
    if not leaves or N == 0:
        return out
    NL = len(leaves)
    frags = ray_fragments(scene, O, D, geometry=[leaf_geometry(l) for l in leaves])
    tables = CSGTables(scene.items, leaves)
    gaps = build_gaps(frags, NL, tables)

    is_vol = np.array([l.is_volume for l in leaves])
    steps = np.array([l.world_step() if l.is_volume else np.inf for l in leaves])
    # A volume leaf uses only the surface of its material; its interior is the volume.
    mat_sigma = np.array([0.0 if l.is_volume else l.material.extinction for l in leaves])
    mat_color = np.array([l.material.color for l in leaves], dtype=np.float64)
    samplers = {i: VolumeSampler(l) for i, l in enumerate(leaves) if l.is_volume}
    separable = _separable_slots(scene, leaves, mode)

    L = gaps.t1 - gaps.t0
    vol_active = gaps.active & is_vol[None, :]
    any_vol = vol_active.any(axis=1)
    seg_mat_sigma = gaps.active.astype(np.float64) @ mat_sigma  # sum over active materials
    seg_mat_emit = gaps.active.astype(np.float64) @ (mat_sigma[:, None] * mat_color)
    usable = np.isfinite(gaps.t1) & (L > 0)
    if mode == "composite":
        seg = np.nonzero(usable & (any_vol | (seg_mat_sigma > 0)))[0]
    else:
        seg = np.nonzero(usable & any_vol)[0]
    seg_is_vol = any_vol[seg]
    n_samp = np.ones(len(seg), np.int64)
    if np.any(seg_is_vol):
        # Step of a segment: step_factor * the finest active volume (thesis 3.2.3).
        s = step_factor * np.min(np.where(vol_active[seg[seg_is_vol]], steps[None, :], np.inf), axis=1)
        n_samp[seg_is_vol] = np.maximum(np.ceil(L[seg[seg_is_vol]] / s), 1).astype(np.int64)

    surf = _surface_events(scene, leaves, tables, frags, gaps, O, D, lights) if mode == "composite" else None

    seg_ray = gaps.ray[seg]
    per_ray = np.bincount(seg_ray, weights=n_samp, minlength=N).astype(np.int64)
    if surf is not None:
        per_ray += np.bincount(surf["ray"], minlength=N)
    for r0, r1 in _ray_chunks(per_ray):
        lo, hi = np.searchsorted(seg_ray, [r0, r1])
        sl = slice(lo, hi)
        ctx = dict(gaps=gaps, seg=seg[sl], seg_is_vol=seg_is_vol[sl], n_samp=n_samp[sl], O=O, D=D,
                   lights=lights, samplers=samplers, vol_active=vol_active, separable=separable)
        if mode == "composite":
            ev = _segment_events(ctx, seg_mat_sigma, seg_mat_emit, L)
            if surf is not None:
                a, b = np.searchsorted(surf["ray"], [r0, r1])
                ev = [np.concatenate([x, surf[k][a:b]]) for x, k in zip(ev, ("ray", "slot", "key", "alpha", "trans", "color"))]
            out[r0:r1] = _composite(*ev, r0, r1, early_termination)
        else:
            out[r0:r1] = _mip(ctx, leaves, r0, r1)
    return out


def _ray_chunks(per_ray):
    """Split rays [0, N) into consecutive ranges with bounded events and table cells."""
    N = len(per_ray)
    chunks, start, total, biggest = [], 0, 0, 0
    for r in range(N):
        c = int(per_ray[r])
        nb = max(biggest, c)
        if r > start and (total + c > MAX_EVENTS_PER_CHUNK or (r - start + 1) * nb > MAX_TABLE_CELLS):
            chunks.append((start, r))
            start, total, nb = r, 0, c
        total += c
        biggest = nb
    chunks.append((start, N))
    return chunks


def _surface_events(scene, leaves, tables, frags, gaps, O, D, lights):
    """Surface hits to composite: visible surfaces whose top-level item changes value, once per group and item.

    In a group the surfaces go in leaf order (:func:`surface_order`), a leaf's own fragments in
    t order: the order of coincident fragments' t is a matter of rounding
    (docs/rendering-model.md, "Surfaces").

    Returns a dict of event arrays sorted by group (i.e. by ray, then t), then leaf order, or None.
    """
    if len(frags.t) == 0:
        return None
    opacity = np.array([l.material.surface.opacity for l in leaves])
    item = tables.item_of_leaf[frags.leaf]
    before = gaps.item_value[gaps.gap_before, item]
    after = gaps.item_value[gaps.gap_before + 1, item]
    f = np.nonzero((opacity[frags.leaf] > 0) & (before != after))[0]
    if len(f) == 0:
        return None
    # A top-level item's surface is drawn once per fragment group: coincident faces of
    # A u A draw one surface, not two (the item's first visible leaf in leaf order).
    rank = surface_order(scene, leaves)[frags.leaf]
    f = f[np.lexsort((f, rank[f], gaps.gap_before[f]))]
    _, first = np.unique(np.stack([gaps.gap_before[f], item[f]], axis=1), axis=0, return_index=True)
    f = f[np.sort(first)]
    ray = frags.ray[f]
    p = O[ray] + frags.t[f][:, None] * D[ray]
    color = np.zeros((len(f), 3))
    for li in np.unique(frags.leaf[f]):
        m = frags.leaf[f] == li
        s = leaves[li].material.surface
        base = np.broadcast_to(np.asarray(s.color, float), (int(m.sum()), 3))
        color[m] = phong(base, frags.normal[f[m]], -D[ray[m]], p[m], lights, s.phong)
    a = opacity[frags.leaf[f]]
    # slot 2g + 1: after the samples of gap g (the gap before the group), before gap g + 1.
    # key: the leaf's rank, which orders the surfaces of one group (one per item, so one per leaf).
    return dict(ray=ray, slot=2 * gaps.gap_before[f] + 1, key=rank[f].astype(np.float64), alpha=a, trans=1.0 - a,
                color=color)


def surface_order(scene, leaves) -> np.ndarray:
    """(n_leaves,) int64: the rank of each of ``leaves`` (``scene.leaves()``) in leaf order, the order
    in which the surfaces of one fragment group are composited: volume leaves first, then material
    leaves, each in scene order (the GPU's leaf indices, :func:`glvol.render.records.gpu_leaf_order`)."""
    index = {id(leaf): i for i, leaf in enumerate(leaves)}
    rank = np.empty(len(leaves), np.int64)
    rank[[index[id(leaf)] for leaf in gpu_leaf_order(scene)]] = np.arange(len(leaves))
    return rank


def _expand_samples(ctx):
    """Midpoint samples of the volume segments of a chunk.

    Returns
    -------
    sseg : (K,) int64
        Index into ``ctx['seg']`` of each sample's segment.
    t : (K,) float64, mm
    d : (K,) float64, mm
        Step length of the sample's segment, ``L / n``.
    """
    gaps, seg = ctx["gaps"], ctx["seg"]
    vs = np.nonzero(ctx["seg_is_vol"])[0]
    n = ctx["n_samp"][vs]
    K = int(n.sum())
    sseg = np.repeat(vs, n)
    first = np.zeros(len(vs), np.int64)
    first[1:] = np.cumsum(n)[:-1]
    i = np.arange(K) - np.repeat(first, n)
    g = seg[sseg]
    d = (gaps.t1[g] - gaps.t0[g]) / ctx["n_samp"][sseg]
    t = gaps.t0[g] + (i + 0.5) * d  # midpoints t0 + (i + 1/2) d
    return sseg, t, d


def _separable_slots(scene, leaves, mode) -> list:
    """The scene's AND groups as (leaf indices into ``leaves``, similarity) (glvol/scene/separable.py)."""
    groups = and_groups(scene.separable)
    refuse_mip(groups, mode)
    index = {id(l): i for i, l in enumerate(leaves)}
    return [([index[id(l)] for l in g.leaves], g.similarity) for g in groups]


def _sample_volumes(ctx, sseg, t, want_u=False):
    """Evaluate all active volumes at the samples, one map_coordinates call per leaf."""
    gaps, seg, O, D = ctx["gaps"], ctx["seg"], ctx["O"], ctx["D"]
    g = seg[sseg]
    ray = gaps.ray[g]
    p = O[ray] + t[:, None] * D[ray]
    view = -D[ray]
    K = len(t)
    sigma = np.zeros(K)
    emit = np.zeros((K, 3))
    us = {}
    grouped = {li: k for k, (members, _) in enumerate(ctx.get("separable", ())) for li in members}
    group_rgba = {}  # AND group -> (K, n, 4) straight TF RGBA of its leaves (NaN: not active)
    group_emit = {}  # AND group -> (K, 3) sum sigma_i s_i of the leaves' sample colours (shaded where they are)
    for li, sampler in ctx["samplers"].items():
        m = np.nonzero(ctx["vol_active"][g, li])[0]
        if len(m) == 0:
            continue
        c, s, u = sampler.sample(p[m], view[m], ctx["lights"])
        if want_u:
            us[li] = (m, u)
        if li in grouped and not want_u:
            k = grouped[li]
            members = ctx["separable"][k][0]
            rgba = group_rgba.setdefault(k, np.full((K, len(members), 4), np.nan))
            rgba[m, members.index(li)] = sampler.tf_rgba(u)
            group_emit.setdefault(k, np.zeros((K, 3)))[m] += s[:, None] * c
            continue
        sigma[m] += s
        emit[m] += s[:, None] * c
    # AND groups (thesis 8.1): where every leaf of the group is active, the leaves' TF colours and
    # opacities combine by glvol.tf.separable.combine (SeparableTF.evaluate's rule): one contribution,
    # opacity min alpha_i per the group's common unit distance, the extinction-weighted mean of the
    # sample colours (combine's colour where no leaf is shaded).
    for k, rgba in group_rgba.items():
        members, similarity = ctx["separable"][k]
        m = np.nonzero(~np.isnan(rgba[:, :, 3]).any(axis=1))[0]
        if len(m) == 0:
            continue
        out = combine(rgba[m], "and", similarity)
        unit = ctx["samplers"][members[0]].unit
        s = -np.log1p(-out[:, 3]) / unit
        tau = -np.log1p(-np.clip(rgba[m, :, 3], 0.0, 1.0 - OPAQUE_EPSILON)).sum(axis=1) / unit
        mixed = np.divide(group_emit[k][m], tau[:, None], out=np.zeros((len(m), 3)), where=(s > 0)[:, None])
        sigma[m] += s
        emit[m] += s[:, None] * mixed
    return ray, sigma, emit, us


def _segment_events(ctx, seg_mat_sigma, seg_mat_emit, L):
    """Volume-sample and material events of a chunk, as (ray, slot, key, alpha, trans, color)."""
    gaps, seg = ctx["gaps"], ctx["seg"]
    sseg, t, d = _expand_samples(ctx)
    ray, sigma, emit, _ = _sample_volumes(ctx, sseg, t)
    g = seg[sseg]
    # Active materials inside a volume segment add to every sample.
    sigma = sigma + seg_mat_sigma[g]
    emit = emit + seg_mat_emit[g]
    # Material-only segments: one exact step over the whole length L.
    ms = np.nonzero(~ctx["seg_is_vol"])[0]
    gm = seg[ms]
    ray = np.concatenate([ray, gaps.ray[gm]])
    slot = 2 * np.concatenate([g, gm])
    key = np.concatenate([t, 0.5 * (gaps.t0[gm] + gaps.t1[gm])])
    sigma = np.concatenate([sigma, seg_mat_sigma[gm]])
    emit = np.concatenate([emit, seg_mat_emit[gm]])
    d = np.concatenate([d, L[gm]])
    # Emission-absorption over a step of constant sigma and e (thesis Eq. 2.1 solved
    # exactly): a = 1 - exp(-sigma d), emitted colour e / sigma, so that
    # C += T a e / sigma. For material-only segments this is the exact integral.
    tau = sigma * d
    alpha = -np.expm1(-tau)
    trans = np.exp(-tau)
    color = np.divide(emit, sigma[:, None], out=np.zeros_like(emit), where=sigma[:, None] > 0)
    return ray, slot, key, alpha, trans, color


def _composite(ray, slot, key, alpha, trans, color, r0, r1, early_termination):
    """Front-to-back compositing of the events of rays [r0, r1) (thesis Eq. 2.2).

    ``C = sum_k T_k a_k c_k`` with ``T_k = prod_{j<k} (1 - a_j)`` over the events of the
    same ray, each event counted only while ``1 - T_k < early_termination``.

    Returns
    -------
    (r1 - r0, 4) float64 premultiplied RGBA.
    """
    nr = r1 - r0
    res = np.zeros((nr, 4))
    if len(ray) == 0:
        return res
    order = np.lexsort((key, slot))  # slots are increasing along each ray and across rays
    rl = ray[order] - r0
    alpha, trans, color = alpha[order], trans[order], color[order]
    counts = np.bincount(rl, minlength=nr)
    starts = np.zeros(nr, np.int64)
    starts[1:] = np.cumsum(counts)[:-1]
    pos = np.arange(len(rl)) - starts[rl]
    # Segmented cumulative product through a padded (rays x events) table: exact products,
    # zeros (opaque surfaces) are handled without logarithms.
    table = np.ones((nr, int(counts.max())))
    table[rl, pos] = trans
    t_after = np.cumprod(table, axis=1)
    t_before = np.ones_like(t_after)
    t_before[:, 1:] = t_after[:, :-1]
    tb = t_before[rl, pos]
    ta = t_after[rl, pos]
    counted = (1.0 - tb) < early_termination
    # Eq. 2.2 (front to back): C += T a c, T *= (1 - a), while 1 - T < early_termination.
    w = np.where(counted, tb * alpha, 0.0)
    for c in range(3):
        res[:, c] = np.bincount(rl, weights=w * color[:, c], minlength=nr)
    T = np.ones(nr)
    np.minimum.at(T, rl[counted], ta[counted])
    res[:, 3] = 1.0 - T
    return res


def _mip(ctx, leaves, r0, r1):
    """Maximum intensity projection of rays [r0, r1): max TF coordinate over all samples."""
    nr = r1 - r0
    res = np.zeros((nr, 4))
    sseg, t = _expand_samples(ctx)[:2]
    if len(t) == 0:
        return res
    ray, _, _, us = _sample_volumes(ctx, sseg, t, want_u=True)
    vol_ids = sorted(us)
    if not vol_ids:
        return res
    umax = np.full((nr, len(vol_ids)), -1.0)
    for k, li in enumerate(vol_ids):
        m, u = us[li]
        np.maximum.at(umax[:, k], ray[m] - r0, u)
    # Ties between volumes go to the first leaf; its TF colours the result.
    best = np.argmax(umax, axis=1)
    ub = umax[np.arange(nr), best]
    for k, li in enumerate(vol_ids):
        m = (best == k) & (ub >= 0)
        if np.any(m):
            rgba = ctx["samplers"][li].tf_rgba(ub[m])
            res[m, :3] = rgba[:, :3] * rgba[:, 3:4]
            res[m, 3] = rgba[:, 3]
    return res
