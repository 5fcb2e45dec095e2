"""The scene BVH of secondary rays (glvol/render/bvh.py, glsl/lib/bvh.glsl, glsl/lib/ray_hits.glsl).

The GPU's hits (the traversal the ray kernel uses, through the query kernel glsl/bvh/ray_hits.comp)
are compared with the float64 reference's Möller–Trumbore over every triangle of every leaf
(glvol.reference.ray_fragments: no BVH, a conservative cull only), ray by ray: all hits, sorted,
with their leaf, facing and normal.
"""
from __future__ import annotations

import numpy as np
import pytest

from glvol.gl import layout
from glvol.gl.context import shared_context
from glvol.reference import ray_fragments
from glvol.render.bvh import (BVH_LEAF_BIT, MAX_DEPTH, GpuBvh, SceneBvh, build_tree, pack_normals, scene_triangles,
                              trace_hits, unpack_normals)
from glvol.render.records import gpu_leaf_order
from glvol.scene.material import Material
from glvol.scene.mesh import Mesh
from glvol.scene.scene import Leaf, Scene

T_TOLERANCE = 1e-3  # mm: float32 Möller–Trumbore against float64 at distances ~100 mm
NORMAL_TOLERANCE = 2e-3  # octahedral snorm16 normals, float32 interpolation


def _material(name, mesh, transform=None):
    return Leaf(material=Material(extinction=0.01), boundary=mesh, world_from_object=transform, name=name)


def random_mesh_scene(seed=0) -> Scene:
    """Overlapping spheres, a torus, a rotated and non-uniformly scaled box and a mirrored cylinder."""
    rng = np.random.default_rng(seed)
    items = [_material(f"sphere{i}", Mesh.sphere(rng.uniform(5, 15), center=rng.uniform(-20, 20, 3), subdivisions=2))
             for i in range(3)]
    items.append(_material("torus", Mesh.torus(18.0, 5.0, sections=24)))
    c, s = np.cos(0.7), np.sin(0.7)
    rotated = np.array([[c, -s, 0, 5], [s, c, 0, -3], [0, 0, 1, 2], [0, 0, 0, 1]]) @ np.diag([1.0, 2.0, 0.5, 1.0])
    items.append(_material("box", Mesh.box((-10, -10, -10), (10, 10, 10)), rotated))
    items.append(_material("mirrored", Mesh.cylinder(6.0, 30.0, sections=20), np.diag([-1.0, 1.0, 1.0, 1.0])))
    return Scene(items=items)


def random_rays(rng, n, spread=60.0, target=20.0):
    origins = rng.uniform(-spread, spread, (n, 3))
    directions = rng.uniform(-target, target, (n, 3)) - origins
    return origins, directions / np.linalg.norm(directions, axis=1)[:, None]


@pytest.fixture(scope="module")
def glctx():
    return shared_context()


def gpu_hits(glctx, scene, origins, directions, t_max=None):
    bvh = GpuBvh.upload(glctx.ctx, SceneBvh.build(scene))
    try:
        return trace_hits(glctx, bvh, origins, directions, t_max)
    finally:
        bvh.release()


def reference_hits(scene, origins, directions):
    """Per ray [(t, GPU leaf index, is_back, normal)] of the float64 reference, sorted by t."""
    frags = ray_fragments(scene, origins, directions)
    gpu_index = {id(leaf): i for i, leaf in enumerate(gpu_leaf_order(scene))}
    to_gpu = np.array([gpu_index[id(leaf)] for leaf in scene.leaves()])
    return [[(t, int(to_gpu[leaf]), back, n) for t, leaf, back, n in frags.for_ray(i)] for i in range(frags.n_rays)]


def mismatches(hits, reference, compare_normals=True) -> list:
    """Rays whose GPU hits differ from the reference's (count, t, leaf, facing, normal)."""
    bad = []
    for i, ref in enumerate(reference):
        got = hits.for_ray(i)
        same = len(got) == len(ref) and all(
            abs(g[0] - r[0]) <= T_TOLERANCE and g[1] == r[1] and g[2] == r[2]
            and (not compare_normals or np.linalg.norm(hits.normal[i, j] - r[3]) <= NORMAL_TOLERANCE)
            for j, (g, r) in enumerate(zip(got, ref)))
        if not same:
            bad.append((i, [(round(g[0], 5), g[1], g[2]) for g in got], [(round(r[0], 5), r[1], r[2]) for r in ref]))
    return bad


def test_bvh_hits_equal_the_brute_force_hits_on_random_meshes(glctx):
    scene = random_mesh_scene()
    origins, directions = random_rays(np.random.default_rng(1), 3000)
    hits = gpu_hits(glctx, scene, origins, directions)
    reference = reference_hits(scene, origins, directions)
    assert sum(len(r) for r in reference) > 3000  # the rays do meet the meshes
    assert mismatches(hits, reference) == []
    assert hits.hit_overflow_rays == 0 and hits.stack_overflow_rays == 0


def test_bvh_hits_below_t_max_are_the_nearest_hits(glctx):
    scene = random_mesh_scene(2)
    origins, directions = random_rays(np.random.default_rng(3), 500)
    hits = gpu_hits(glctx, scene, origins, directions, t_max=60.0)
    reference = [[h for h in ray if h[0] < 60.0] for ray in reference_hits(scene, origins, directions)]
    assert mismatches(hits, reference) == []


def test_rays_from_inside_a_leaf_see_its_back_faces_first(glctx):
    scene = Scene(items=[_material("sphere", Mesh.sphere(10.0, subdivisions=3))])
    rng = np.random.default_rng(4)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    hits = gpu_hits(glctx, scene, np.zeros((200, 3)), directions)
    assert np.all(hits.kept == 1) and np.all(hits.is_back[:, 0])
    assert np.allclose(hits.t[:, 0], 10.0, atol=0.1)  # the icosphere's faces lie within 0.1 mm of r


def tetrahedron_with_degenerate_triangle() -> Mesh:
    """A tetrahedron whose bottom face is split at the midpoint p of its edge AB: (A, B, p) has no area."""
    a, b, c, d = np.array([0.0, 0, 0]), np.array([20.0, 0, 0]), np.array([0.0, 20, 0]), np.array([5.0, 5, 20])
    p = 0.5 * (a + b)
    vertices = np.array([a, b, c, d, p])
    faces = [[0, 2, 4], [4, 2, 1], [0, 4, 1],  # bottom: (A, C, p), (p, C, B) and the degenerate (A, p, B)
             [0, 1, 3], [1, 2, 3], [2, 0, 3]]
    return Mesh(vertices, np.array(faces), name="degenerate")


def test_degenerate_triangles_give_no_hits_and_no_garbage(glctx):
    mesh = tetrahedron_with_degenerate_triangle()
    scene = Scene(items=[_material("tetra", mesh)])
    rng = np.random.default_rng(5)
    origins = rng.uniform([-5, -5, -30], [25, 25, -20], (1000, 3))
    targets = rng.uniform([0, 0, 0], [12, 12, 6], (1000, 3))
    directions = targets - origins
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    hits = gpu_hits(glctx, scene, origins, directions)
    reference = reference_hits(scene, origins, directions)
    assert np.all(np.isfinite(hits.t[hits.t < np.inf]))
    assert mismatches(hits, reference) == []


def test_rays_in_the_plane_of_a_face_do_not_hit_that_face(glctx):
    """A ray running inside the top face's plane z = 10 of a box crosses the box's side faces at
    their edge with the top face; the top face itself (parallel to the ray) gives no hit."""
    scene = Scene(items=[_material("box", Mesh.box((-10, -10, -10), (10, 10, 10)))])
    y = np.linspace(-9.5, 9.5, 40)
    origins = np.stack([np.full_like(y, -30.0), y, np.full_like(y, 10.0)], axis=1)
    directions = np.tile([1.0, 0.0, 0.0], (len(y), 1))
    hits = gpu_hits(glctx, scene, origins, directions)
    for i in range(len(y)):
        got = hits.for_ray(i)
        # Only the side faces x = -10 (front) and x = +10 (back), each once, or neither (the ray
        # grazes their edge): never the top face, never a single unpaired crossing.
        assert [(round(t, 3), back) for t, _, back in got] in ([(20.0, False), (40.0, True)], [])


def test_an_empty_scene_has_no_hits(glctx):
    scene = Scene(items=[])
    bvh = SceneBvh.build(scene)
    assert len(bvh.triangles) == 0 and len(bvh.nodes) == 1
    origins, directions = random_rays(np.random.default_rng(6), 64)
    hits = gpu_hits(glctx, scene, origins, directions)
    assert np.all(hits.kept == 0) and np.all(hits.total == 0)


def test_more_hits_than_kept_are_reported_and_the_nearest_kept(glctx):
    radii = np.linspace(2.0, 80.0, 40)  # 40 nested spheres: 80 hits on a ray from outside
    scene = Scene(items=[_material(f"s{i}", Mesh.sphere(r, subdivisions=1)) for i, r in enumerate(radii)])
    origins = np.array([[-200.0, 0.3, 0.2]])
    directions = np.array([[1.0, 0.0, 0.0]])
    hits = gpu_hits(glctx, scene, origins, directions)
    reference = reference_hits(scene, origins, directions)[0]
    K = layout.CONSTANTS["MAX_RAY_HITS"]
    assert len(reference) == 80 and hits.total[0] == 80 and hits.kept[0] == K
    assert hits.hit_overflow_rays == 1
    assert np.allclose(hits.t[0, :K], [r[0] for r in reference[:K]], atol=T_TOLERANCE)


def test_every_triangle_lies_in_exactly_one_leaf_whose_box_contains_it():
    scene = random_mesh_scene(7)
    bvh = SceneBvh.build(scene)
    tris = scene_triangles(scene)
    nodes = bvh.nodes
    leaf = (nodes["count"] & BVH_LEAF_BIT) != 0
    counts = (nodes["count"] & ~np.uint32(BVH_LEAF_BIT)).astype(np.int64)
    slots = np.concatenate([np.arange(f, f + c) for f, c in zip(nodes["first"][leaf].astype(np.int64), counts[leaf])])
    assert np.array_equal(np.sort(slots), np.arange(len(tris.leaf)))
    v0 = bvh.triangles["v0"]
    v1, v2 = v0 + bvh.triangles["e1"], v0 + bvh.triangles["e2"]
    owner = np.repeat(np.nonzero(leaf)[0], counts[leaf])[np.argsort(slots)]
    for v in (v0, v1, v2):
        assert np.all(v >= nodes["lo"][owner]) and np.all(v <= nodes["hi"][owner])


def test_inner_node_boxes_contain_their_children():
    bvh = SceneBvh.build(random_mesh_scene(8))
    nodes = bvh.nodes
    inner = np.nonzero((nodes["count"] & BVH_LEAF_BIT) == 0)[0]
    for child in (nodes["first"][inner], nodes["first"][inner] + 1):
        assert np.all(nodes["lo"][child] >= nodes["lo"][inner]) and np.all(nodes["hi"][child] <= nodes["hi"][inner])


def test_the_build_stops_at_its_depth_limit_and_counts_the_large_leaves_it_made():
    rng = np.random.default_rng(9)
    lo = rng.uniform(0, 100, (2000, 3))
    tree = build_tree(lo, lo + 1.0, max_depth=3)
    assert tree.depth == 3
    assert tree.capped_leaves == 8  # every node at depth 3 holds ~250 triangles
    assert build_tree(lo, lo + 1.0).depth <= MAX_DEPTH


def test_coincident_centroids_are_split_by_index():
    lo = np.zeros((100, 3))
    tree = build_tree(lo, lo + 1.0)
    assert tree.is_leaf.sum() > 1 and np.count_nonzero(tree.count[tree.is_leaf]) == tree.is_leaf.sum()
    assert np.array_equal(np.sort(tree.order), np.arange(100))


def test_packed_normals_round_trip_within_snorm16_resolution():
    rng = np.random.default_rng(10)
    n = rng.normal(size=(1000, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    assert np.max(np.linalg.norm(unpack_normals(pack_normals(n)) - n, axis=1)) < 1e-4
