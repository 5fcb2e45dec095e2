"""A bounding volume hierarchy over every triangle of a scene's leaf boundaries, for secondary rays.

Thesis 2.1 (Algorithm 1, the generic ray-tracing kernel) traces rays that leave the camera's
per-pixel fragment lists: shadow rays towards the lights (thesis 3.4, Eq. 3.5) and, later,
reflected and refracted rays (thesis 4.6). Their hits come from this BVH, built on the host in
world space over the boundary triangles of every leaf (GPU leaf order,
:func:`glvol.render.records.gpu_leaf_order`), uploaded as two storage buffers
(``layout.BVH_NODE``, ``layout.BVH_TRIANGLE``) and traversed in ``glsl/lib/ray_hits.glsl``,
which collects a ray's sorted hits into the record the fragment lists use
(docs/rendering-model.md, "Secondary rays").

Which package builds it. The ray-tracing packages on PyPI (trimesh's ray module through
embree / embreex, open3d's RaycastingScene, python-fcl) build their trees internally and export
no nodes; the BVH packages that do (lbvh, tibvh on Taichi, torchbvh on PyTorch) are small
one-author projects or pull in a GPU framework. So the build is written here: a binned
surface-area-heuristic (SAH) build (Wald 2007), level by level, each level one set of numpy
passes over the triangles of all nodes still open, so its cost is O(depth x triangles) numpy
work and no Python loop per node.

Records. A node is its box (float32, rounded outwards so it contains its triangles in float32)
and ``first`` / ``count``: an inner node's children are nodes ``first`` and ``first + 1``; a leaf
(``count`` has ``BVH_LEAF_BIT``) holds triangles ``first .. first + (count & ~BVH_LEAF_BIT) - 1``.
A triangle is ``v0``, ``e1 = v1 - v0``, ``e2 = v2 - v0`` in world mm with ``e1 x e2`` pointing
out of its leaf's region (the winding is swapped where ``world_from_object`` mirrors), its GPU
leaf index, its three unit world vertex normals (octahedral, as ``FragmentNode.normal``) and
``|e1 x e2|`` (the parallel-ray test).

Depth. The build never goes deeper than ``BVH_STACK_SIZE`` levels below the root (a node at
that depth becomes a leaf, however many triangles it has; :attr:`SceneBvh.capped_leaves` counts
them), so the traversal stack (``BVH_STACK_SIZE`` entries: one pending sibling per level) cannot
overflow on a tree built here; the kernel still checks and counts an overflow
(``glsl/lib/ray_hits.glsl``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..gl import layout
from ..scene.transform import transform_points
from .records import gpu_leaf_order

#: Bins per axis of the binned SAH.
SAH_BINS = 16
#: A node with at most this many triangles becomes a leaf.
LEAF_SIZE = 4
#: A node with more triangles is split even where the SAH prefers a leaf (bounded leaf cost).
MAX_LEAF_SIZE = 16
#: SAH cost of one traversal step relative to one triangle test.
TRAVERSAL_COST = 1.0
#: A leaf (set in BvhNode.count).
BVH_LEAF_BIT = layout.CONSTANTS["BVH_LEAF_BIT"]
#: Deepest level the build makes (the root is level 0); the GLSL stack holds one sibling per level.
MAX_DEPTH = layout.CONSTANTS["BVH_STACK_SIZE"]


def pack_normals(normals) -> np.ndarray:
    """(N,) uint32: unit vectors in the octahedral snorm16 encoding of ``packNormal``
    (``glsl/lib/fragment_record.glsl``): n / |n|_1, the lower hemisphere folded, 2 x packSnorm2x16."""
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    n = n / np.maximum(np.abs(n).sum(axis=1), 1e-20)[:, None]
    e = n[:, :2].copy()
    lower = n[:, 2] < 0
    fold = (1.0 - np.abs(e[lower][:, ::-1])) * np.where(e[lower] >= 0, 1.0, -1.0)
    e[lower] = fold
    q = np.round(np.clip(e, -1.0, 1.0) * 32767.0).astype(np.int64) & 0xFFFF
    return (q[:, 0] | (q[:, 1] << 16)).astype(np.uint32)


def unpack_normals(packed) -> np.ndarray:
    """(N, 3) float64 unit vectors of :func:`pack_normals` codes (``unpackNormal``)."""
    p = np.asarray(packed, np.uint32).astype(np.int64)
    e = np.stack([p & 0xFFFF, p >> 16], axis=1)
    e = np.where(e >= 0x8000, e - 0x10000, e).astype(np.float64)
    e = np.maximum(e / 32767.0, -1.0)
    n = np.concatenate([e, (1.0 - np.abs(e).sum(axis=1))[:, None]], axis=1)
    lower = n[:, 2] < 0
    n[lower, :2] = (1.0 - np.abs(n[lower][:, 1::-1])) * np.where(n[lower, :2] >= 0, 1.0, -1.0)
    return n / np.linalg.norm(n, axis=1)[:, None]


@dataclass(frozen=True)
class SceneTriangles:
    """World triangles of every leaf boundary, outward wound, in GPU leaf order."""

    vertices: np.ndarray  # (T, 3, 3) float32 world mm; (v1 - v0) x (v2 - v0) points out of the leaf
    normals: np.ndarray  # (T, 3, 3) float64 unit world vertex normals (outward)
    leaf: np.ndarray  # (T,) int64 GPU leaf index


def scene_triangles(scene) -> SceneTriangles:
    """The boundary triangles of ``scene``'s leaves in world space (``Leaf.world_from_object``).

    Vertex normals are mapped by the inverse transpose of ``world_from_object`` and normalized,
    as the fragment-list build pass does (``glsl/fraglist/build.vert``)."""
    verts, norms, leaf = [], [], []
    for i, l in enumerate(gpu_leaf_order(scene)):
        m = l.world_from_object
        v = transform_points(m, l.boundary.vertices)
        n = np.asarray(l.boundary.vertex_normals(), np.float64) @ np.linalg.inv(m[:3, :3])
        length = np.linalg.norm(n, axis=1)
        n = np.divide(n, length[:, None], out=np.zeros_like(n), where=length[:, None] > 0)
        faces = np.asarray(l.boundary.faces, np.int64)
        if np.linalg.det(m[:3, :3]) < 0:  # a mirroring placement turns the winding inwards
            faces = faces[:, [0, 2, 1]]
        verts.append(v[faces])
        norms.append(n[faces])
        leaf.append(np.full(len(faces), i, np.int64))
    if not verts:
        return SceneTriangles(np.zeros((0, 3, 3), np.float32), np.zeros((0, 3, 3)), np.zeros(0, np.int64))
    vertices = np.concatenate(verts).astype(np.float32)
    if not np.all(np.isfinite(vertices)):
        raise SceneError("a leaf boundary has world coordinates beyond float32; scale the scene into float32's range")
    return SceneTriangles(vertices, np.concatenate(norms), np.concatenate(leaf))


def _half_area(lo, hi) -> np.ndarray:
    """Half the surface area of boxes [lo, hi] (..., 3); 0 for empty or flat boxes."""
    d = np.maximum(hi - lo, 0.0)
    with np.errstate(invalid="ignore"):
        a = d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]
    return np.nan_to_num(a, nan=0.0, posinf=0.0)


@dataclass(frozen=True)
class BvhTree:
    """The node arrays of a build and the triangle order its leaves refer to."""

    lo: np.ndarray  # (N, 3) float64 node boxes
    hi: np.ndarray
    first: np.ndarray  # (N,) int64: left child (inner) or first triangle (leaf)
    count: np.ndarray  # (N,) int64: 0 (inner) or triangles (leaf)
    is_leaf: np.ndarray  # (N,) bool
    order: np.ndarray  # (T,) int64: triangle of each leaf slot
    depth: int  # deepest level (root 0)
    capped_leaves: int  # leaves made at MAX_DEPTH with more than MAX_LEAF_SIZE triangles


def build_tree(tri_lo, tri_hi, bins: int = SAH_BINS, leaf_size: int = LEAF_SIZE, max_leaf_size: int = MAX_LEAF_SIZE,
               max_depth: int = MAX_DEPTH) -> BvhTree:
    """Binned SAH build over boxes (T, 3) ``tri_lo`` / ``tri_hi`` (float64), level by level.

    Each open node bins its triangles' centroids into ``bins`` slabs per axis, evaluates the SAH
    cost ``TRAVERSAL_COST + (A_L N_L + A_R N_R) / A`` of the ``bins - 1`` planes between them and
    splits at the cheapest. It becomes a leaf at ``leaf_size`` triangles or fewer, where that
    cost is no better than the leaf's (``N``) and ``N <= max_leaf_size``, or at ``max_depth``.
    Centroids that coincide along every axis (no plane separates them) are split in half by
    index."""
    tri_lo, tri_hi = np.asarray(tri_lo, np.float64), np.asarray(tri_hi, np.float64)
    T = len(tri_lo)
    cap = max(2 * T - 1, 1)
    lo = np.full((cap, 3), np.inf)
    hi = np.full((cap, 3), -np.inf)
    first = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    is_leaf = np.zeros(cap, bool)
    if T == 0:
        is_leaf[0] = True
        return BvhTree(lo[:1], hi[:1], first[:1], count[:1], is_leaf[:1], np.zeros(0, np.int64), 0, 0)
    centroid = 0.5 * (tri_lo + tri_hi)
    order_out = []  # leaf triangle ranges, in leaf creation order
    placed = 0
    active = np.arange(T)  # triangles of the open nodes, grouped by node
    open_nodes = np.array([0])
    open_counts = np.array([T])
    next_node, depth, capped = 1, 0, 0
    while len(open_nodes):
        K = len(open_nodes)
        starts = np.concatenate([[0], np.cumsum(open_counts)[:-1]])
        seg = np.repeat(np.arange(K), open_counts)
        active_lo, active_hi = tri_lo[active], tri_hi[active]
        nlo = np.minimum.reduceat(active_lo, starts)
        nhi = np.maximum.reduceat(active_hi, starts)
        lo[open_nodes], hi[open_nodes] = nlo, nhi
        c = centroid[active]
        clo = np.minimum.reduceat(c, starts)
        chi = np.maximum.reduceat(c, starts)
        extent = chi - clo
        # Binned SAH per axis over the nodes that may split (more than leaf_size triangles, above
        # the depth limit): bins' counts and boxes, prefix and suffix sweeps.
        best_cost = np.full(K, np.inf)
        best_axis = np.zeros(K, np.int64)
        best_plane = np.zeros(K, np.int64)
        bin_of = np.zeros((len(active), 3), np.int64)
        may_split = (open_counts > leaf_size) & (depth < max_depth)
        ci = np.nonzero(may_split)[0]
        Kc = len(ci)
        tsel = np.nonzero(may_split[seg])[0]
        lseg = (np.cumsum(may_split) - 1)[seg[tsel]]  # candidate index of each selected triangle
        cc, alo, ahi, clo_c, ext_c = c[tsel], active_lo[tsel], active_hi[tsel], clo[ci], extent[ci]
        cost_c = np.full(Kc, np.inf)
        axis_c = np.zeros(Kc, np.int64)
        plane_c = np.zeros(Kc, np.int64)
        for axis in range(3 if Kc else 0):
            scale = np.divide(bins, ext_c[:, axis], out=np.zeros(Kc), where=ext_c[:, axis] > 0)
            b = np.clip(((cc[:, axis] - clo_c[lseg, axis]) * scale[lseg]).astype(np.int64), 0, bins - 1)
            bin_of[tsel, axis] = b
            key = lseg * bins + b
            n = np.bincount(key, minlength=Kc * bins).reshape(Kc, bins)
            # Bin boxes by one sort and segmented reductions (ufunc.at is several times slower).
            by_key = np.argsort(key, kind="stable")
            sorted_key = key[by_key]
            runs = np.concatenate([[0], np.flatnonzero(np.diff(sorted_key)) + 1])
            blo = np.full((Kc * bins, 3), np.inf)
            bhi = np.full((Kc * bins, 3), -np.inf)
            blo[sorted_key[runs]] = np.minimum.reduceat(alo[by_key], runs)
            bhi[sorted_key[runs]] = np.maximum.reduceat(ahi[by_key], runs)
            blo, bhi = blo.reshape(Kc, bins, 3), bhi.reshape(Kc, bins, 3)
            left_n = np.cumsum(n, axis=1)[:, :-1]
            right_n = np.cumsum(n[:, ::-1], axis=1)[:, ::-1][:, 1:]
            left_a = _half_area(np.minimum.accumulate(blo, axis=1), np.maximum.accumulate(bhi, axis=1))[:, :-1]
            right_a = _half_area(np.minimum.accumulate(blo[:, ::-1], axis=1),
                                 np.maximum.accumulate(bhi[:, ::-1], axis=1))[:, ::-1][:, 1:]
            cost = left_a * left_n + right_a * right_n
            cost = np.where((left_n > 0) & (right_n > 0) & (ext_c[:, axis] > 0)[:, None], cost, np.inf)
            plane = np.argmin(cost, axis=1)
            axis_cost = cost[np.arange(Kc), plane]
            better = axis_cost < cost_c
            cost_c = np.where(better, axis_cost, cost_c)
            axis_c = np.where(better, axis, axis_c)
            plane_c = np.where(better, plane, plane_c)
        best_cost[ci], best_axis[ci], best_plane[ci] = cost_c, axis_c, plane_c
        area = _half_area(nlo, nhi)
        sah = TRAVERSAL_COST + np.divide(best_cost, area, out=np.where(np.isfinite(best_cost), 0.0, np.inf),
                                         where=area > 0)
        has_split = np.isfinite(sah)
        make_leaf = (open_counts <= leaf_size) | (depth >= max_depth)
        make_leaf |= has_split & (sah >= open_counts) & (open_counts <= max_leaf_size)
        make_leaf |= ~has_split & (open_counts <= max_leaf_size)
        capped += int(np.count_nonzero((depth >= max_depth) & (open_counts > max_leaf_size)))
        # Leaves: their triangles go to the output order.
        for k in np.nonzero(make_leaf)[0]:
            node = open_nodes[k]
            first[node], count[node], is_leaf[node] = placed, open_counts[k], True
            order_out.append(active[starts[k]:starts[k] + open_counts[k]])
            placed += int(open_counts[k])
        split = ~make_leaf
        if not np.any(split):
            break
        # Sides: below the chosen plane goes left; coincident centroids split in half by index.
        rank = np.arange(len(active)) - starts[seg]
        by_plane = bin_of[np.arange(len(active)), best_axis[seg]] <= best_plane[seg]
        left = np.where(has_split[seg], by_plane, rank < open_counts[seg] // 2)
        keep = split[seg]
        sel = np.nonzero(keep)[0]
        sort = sel[np.argsort(seg[sel] * 2 + (~left[sel]).astype(np.int64), kind="stable")]
        left_counts = np.bincount(seg[sel][left[sel]], minlength=K)[split]
        split_nodes = open_nodes[split]
        children = next_node + 2 * np.arange(len(split_nodes))
        first[split_nodes] = children
        next_node += 2 * len(split_nodes)
        active = active[sort]
        open_nodes = np.stack([children, children + 1], axis=1).ravel()
        open_counts = np.stack([left_counts, open_counts[split] - left_counts], axis=1).ravel()
        depth += 1
    N = next_node
    return BvhTree(lo[:N], hi[:N], first[:N], count[:N], is_leaf[:N], np.concatenate(order_out), depth, capped)


def _outward_float32(lo, hi, pad):
    """Boxes as float32 that contain the float64 boxes widened by ``pad`` (rounded outwards)."""
    lo32 = (lo - pad).astype(np.float32)
    hi32 = (hi + pad).astype(np.float32)
    lo32 = np.where(lo32.astype(np.float64) > lo - pad, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32.astype(np.float64) < hi + pad, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32, hi32


@dataclass(eq=False)
class SceneBvh:
    """The BVH of a scene's boundary triangles as GPU records, with its build statistics.

    Build with :meth:`build`; :attr:`nodes` (``layout.BVH_NODE``) and :attr:`triangles`
    (``layout.BVH_TRIANGLE``) are the storage-buffer contents."""

    nodes: np.ndarray
    triangles: np.ndarray
    depth: int
    leaves: int
    largest_leaf: int
    capped_leaves: int
    build_seconds: float

    @classmethod
    def build(cls, scene) -> "SceneBvh":
        start = time.perf_counter()
        tris = scene_triangles(scene)
        v = tris.vertices.astype(np.float64)
        tree = build_tree(v.min(axis=1), v.max(axis=1))
        # Boxes widened by a few float32 ulps of the scene's largest coordinate: the float32
        # slab test of a ray through a face lying on a box face (an axis-aligned triangle's box
        # is flat) must not lose the face to rounding.
        scale = float(np.abs(v).max()) if len(v) else 1.0
        lo32, hi32 = _outward_float32(tree.lo, tree.hi, 4.0 * np.spacing(np.float32(max(scale, 1e-30))))
        empty = ~np.all(tree.lo <= tree.hi, axis=1)  # the empty scene's root: a box no ray meets
        lo32[empty], hi32[empty] = np.float32(1.0), np.float32(-1.0)
        nodes = np.zeros(len(tree.first), layout.BVH_NODE)
        nodes["lo"], nodes["hi"] = lo32, hi32
        nodes["first"] = tree.first
        nodes["count"] = np.where(tree.is_leaf, tree.count | BVH_LEAF_BIT, 0)
        ordered = v[tree.order]
        triangles = np.zeros(len(tree.order), layout.BVH_TRIANGLE)
        triangles["v0"] = ordered[:, 0]
        e1, e2 = ordered[:, 1] - ordered[:, 0], ordered[:, 2] - ordered[:, 0]
        triangles["e1"], triangles["e2"] = e1, e2
        triangles["leaf"] = tris.leaf[tree.order]
        for k in range(3):
            triangles[f"normal{k}"] = pack_normals(tris.normals[tree.order, k])
        triangles["cross_length"] = np.linalg.norm(np.cross(e1, e2), axis=1)
        leaf_counts = tree.count[tree.is_leaf]
        return cls(nodes, triangles, tree.depth, int(np.count_nonzero(tree.is_leaf)),
                   int(leaf_counts.max()) if len(leaf_counts) else 0, tree.capped_leaves, time.perf_counter() - start)

    @property
    def nbytes(self) -> int:
        """Bytes of the two storage buffers."""
        return self.nodes.nbytes + self.triangles.nbytes

    @staticmethod
    def estimate_bytes(triangle_count: int) -> int:
        """Upper bound of :attr:`nbytes` for ``triangle_count`` triangles (at most 2 T - 1 nodes)."""
        return max(2 * triangle_count - 1, 1) * layout.BVH_NODE.itemsize + triangle_count * layout.BVH_TRIANGLE.itemsize

    def stats(self) -> dict:
        return {"bvh_nodes": len(self.nodes), "bvh_triangles": len(self.triangles), "bvh_depth": self.depth,
                "bvh_leaves": self.leaves, "bvh_largest_leaf": self.largest_leaf,
                "bvh_capped_leaves": self.capped_leaves, "bvh_bytes": self.nbytes,
                "bvh_build_ms": self.build_seconds * 1e3}


@dataclass(eq=False)
class GpuBvh:
    """The BVH's storage buffers on the GPU (BINDING_BVH_NODES, BINDING_BVH_TRIANGLES) and the
    secondary-ray counters (BINDING_BVH_STATS, ``layout.BVH_STATS``)."""

    bvh: SceneBvh
    node_buffer: object
    triangle_buffer: object
    stats_buffer: object

    @classmethod
    def upload(cls, ctx, bvh: SceneBvh) -> "GpuBvh":
        nodes = ctx.buffer(bvh.nodes.tobytes())
        # A storage buffer of zero bytes cannot be created: the empty scene gets one unused triangle.
        tris = ctx.buffer(bvh.triangles.tobytes() if len(bvh.triangles) else bytes(layout.BVH_TRIANGLE.itemsize))
        stats = ctx.buffer(reserve=layout.BVH_STATS.itemsize)
        return cls(bvh, nodes, tris, stats)

    def reset_stats(self) -> None:
        """Clear the counters (at the start of a frame or query)."""
        self.stats_buffer.clear()

    def bind(self) -> None:
        """Bind the tree and the counters for the next dispatch."""
        self.node_buffer.bind_to_storage_buffer(layout.BINDINGS["BINDING_BVH_NODES"])
        self.triangle_buffer.bind_to_storage_buffer(layout.BINDINGS["BINDING_BVH_TRIANGLES"])
        self.stats_buffer.bind_to_storage_buffer(layout.BINDINGS["BINDING_BVH_STATS"])

    def read_stats(self) -> dict:
        """The counters of the dispatches since :meth:`reset_stats`: invocations whose secondary rays had
        more than MAX_RAY_HITS hits or overflowed the stack, and the most hits of such a ray."""
        s = np.frombuffer(self.stats_buffer.read(), layout.BVH_STATS)[0]
        return {"hit_overflow_invocations": int(s["stat_hit_overflow_invocations"]),
                "stack_overflow_invocations": int(s["stat_stack_overflow_invocations"]),
                "max_hits": int(s["stat_max_hits"])}

    @property
    def nbytes(self) -> int:
        return self.node_buffer.size + self.triangle_buffer.size + self.stats_buffer.size

    def release(self) -> None:
        for buffer in (self.node_buffer, self.triangle_buffer, self.stats_buffer):
            buffer.release()


@dataclass
class RayHits:
    """Sorted hits of a bundle of rays from the GPU (``glsl/bvh/ray_hits.comp``).

    ``t``, ``leaf``, ``is_back``, ``normal`` are (N, MAX_RAY_HITS) (valid where the column is
    below ``kept``); ``total`` counts every hit of the ray (beyond the kept ones too)."""

    t: np.ndarray
    leaf: np.ndarray
    is_back: np.ndarray
    normal: np.ndarray
    kept: np.ndarray
    total: np.ndarray
    hit_overflow_rays: int  # rays with more than MAX_RAY_HITS hits (their farthest dropped)
    stack_overflow_rays: int  # rays whose traversal stack overflowed (never for a tree built here)

    def for_ray(self, i: int) -> list:
        """``[(t, leaf, is_back), ...]`` of ray ``i``, sorted by t."""
        k = int(self.kept[i])
        return [(float(self.t[i, j]), int(self.leaf[i, j]), bool(self.is_back[i, j])) for j in range(k)]


def trace_hits(glctx, gpu_bvh: GpuBvh, origins, directions, t_max=None) -> RayHits:
    """Every hit of each ray ``origin + t direction`` (``t > GROUP_EPSILON_ABS``, below ``t_max``)
    with the scene's boundary triangles, sorted by t, computed on the GPU by the traversal the
    ray kernel uses (``collectRayHits`` in ``glsl/lib/ray_hits.glsl``).

    Parameters
    ----------
    glctx : GLContext
    gpu_bvh : GpuBvh
    origins, directions : (N, 3) float, world mm; directions are normalized here
    t_max : float or (N,) float, optional (default unbounded)
    """
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    length = np.linalg.norm(d, axis=1)
    if len(o) != len(d) or np.any(length == 0) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise SceneError("trace_hits: origins and directions must be finite (N, 3) arrays with non-zero directions")
    d = d / length[:, None]
    N = len(o)
    t_max = np.broadcast_to(np.asarray(3.0e38 if t_max is None else t_max, np.float64), (N,))
    K = layout.CONSTANTS["MAX_RAY_HITS"]
    glctx.make_current()
    ctx = glctx.ctx
    program, _ = glctx.programs.compute("bvh/ray_hits.comp", {})
    rays = np.zeros((max(N, 1), 8), np.float32)
    rays[:N, :3], rays[:N, 3] = o, np.minimum(t_max, 3.0e38)
    rays[:N, 4:7] = d
    ray_buffer = ctx.buffer(rays.tobytes())
    hit_buffer = ctx.buffer(reserve=max(N, 1) * K * layout.FRAGMENT_NODE.itemsize)
    count_buffer = ctx.buffer(reserve=max(N, 1) * 8)
    try:
        b = layout.BINDINGS
        gpu_bvh.reset_stats()
        gpu_bvh.bind()
        ray_buffer.bind_to_storage_buffer(b["BINDING_BVH_QUERY_RAYS"])
        hit_buffer.bind_to_storage_buffer(b["BINDING_BVH_QUERY_HITS"])
        count_buffer.bind_to_storage_buffer(b["BINDING_BVH_QUERY_COUNTS"])
        program["rayCount"].value = N
        groups = -(-N // layout.WORK_GROUPS["RAY_GROUP_SIZE"])
        if groups:
            program.run(group_x=groups)
        ctx.memory_barrier()
        hits = np.frombuffer(hit_buffer.read(), layout.FRAGMENT_NODE)[:N * K].reshape(N, K)
        counts = np.frombuffer(count_buffer.read(), np.uint32)[:2 * N].reshape(N, 2)
        s = gpu_bvh.read_stats()
    finally:
        for buffer in (ray_buffer, hit_buffer, count_buffer):
            buffer.release()
    meta = hits["meta"]
    kept = counts[:, 0].astype(np.int64)
    valid = np.arange(K)[None, :] < kept[:, None]
    normal = unpack_normals(hits["normal"].ravel()).reshape(N, K, 3)
    return RayHits(np.where(valid, hits["t"], np.inf), (meta & 0xFFFF).astype(np.int64), (meta & 0x80000000) != 0,
                   normal, kept, counts[:, 1].astype(np.int64), s["hit_overflow_invocations"],
                   s["stack_overflow_invocations"])
