// The scene BVH of secondary rays (thesis 2.1, Algorithm 1): every boundary triangle of every leaf
// in world space, built on the host by glvol/render/bvh.py (binned SAH), read here.
//
// Reads defines: BINDING_BVH_NODES, BINDING_BVH_TRIANGLES, BVH_LEAF_BIT (glvol.gl.layout).
//
// BvhNode, std430 (glvol.gl.layout.BVH_NODE; tests/test_records.py):
//   lo, hi   vec3  the node's box, world mm (float32, rounded outwards: it contains its triangles)
//   first    uint  inner node: its children are nodes first and first + 1;
//                  leaf: its first triangle
//   count    uint  0 for an inner node; BVH_LEAF_BIT | triangles for a leaf (a leaf may be empty)
// BvhTriangle, std430 (glvol.gl.layout.BVH_TRIANGLE):
//   v0, e1, e2      vec3  world mm, e1 = v1 - v0, e2 = v2 - v0; e1 x e2 points out of its leaf
//   leaf            uint  GPU leaf index
//   normal0..2      uint  unit world vertex normals, octahedral (lib/fragment_record.glsl)
//   crossLength     float |e1 x e2| (twice the area)
#ifndef GLVOL_BVH_GLSL
#define GLVOL_BVH_GLSL

struct BvhNode {
    vec3 lo;
    uint first;
    vec3 hi;
    uint count;
};

struct BvhTriangle {
    vec3 v0;
    uint leaf;
    vec3 e1;
    uint normal0;
    vec3 e2;
    uint normal1;
    uint normal2;
    float crossLength;
    uint pad0;
    uint pad1;
};

layout(std430, binding = BINDING_BVH_NODES) readonly buffer BvhNodes {
    BvhNode bvhNodes[];
};

layout(std430, binding = BINDING_BVH_TRIANGLES) readonly buffer BvhTriangles {
    BvhTriangle bvhTriangles[];
};

// The closed barycentric test is widened by this much so a ray through an edge shared by two
// triangles is never lost to float32 rounding in both (the duplicate is dropped, ray_hits.glsl).
const float BVH_BARYCENTRIC_SLACK = 1e-6;
// A ray with |cos(ray, face normal)| below this runs in the triangle's plane: no hit (the
// adjacent faces account for the crossing; the float64 reference skips such faces too).
const float BVH_PARALLEL_COSINE = 1e-6;

// Entry and exit parameters of the ray origin + t dir (invDir = 1 / dir per component) in the
// node's box; tEnter > tExit: missed. The exit is widened by 2 ulps (Ize 2013): the slab test's
// own rounding must not lose a face that lies on the box.
vec2 bvhBoxInterval(BvhNode node, vec3 origin, vec3 invDir) {
    vec3 ta = (node.lo - origin) * invDir, tb = (node.hi - origin) * invDir;
    vec3 tNear = min(ta, tb), tFar = max(ta, tb);
    return vec2(max(max(tNear.x, tNear.y), tNear.z), min(min(tFar.x, tFar.y), tFar.z) * 1.00000024);
}

// Moller-Trumbore (thesis 2.1): true where the ray meets the triangle at t with barycentrics
// (u, v) of vertices 1 and 2; back is set where the ray leaves the leaf (dir . (e1 x e2) > 0).
bool bvhTriangleHit(BvhTriangle tri, vec3 origin, vec3 dir, out float t, out vec2 uv, out bool back) {
    vec3 p = cross(dir, tri.e2);
    float det = dot(tri.e1, p);  // = -dir . (e1 x e2)
    t = 0.0;
    uv = vec2(0.0);
    back = det < 0.0;
    if (!(abs(det) > BVH_PARALLEL_COSINE * tri.crossLength)) return false;
    float inv = 1.0 / det;
    vec3 s = origin - tri.v0;
    float u = dot(s, p) * inv;
    if (u < -BVH_BARYCENTRIC_SLACK || u > 1.0 + BVH_BARYCENTRIC_SLACK) return false;
    vec3 q = cross(s, tri.e1);
    float v = dot(dir, q) * inv;
    if (v < -BVH_BARYCENTRIC_SLACK || u + v > 1.0 + BVH_BARYCENTRIC_SLACK) return false;
    t = dot(tri.e2, q) * inv;
    uv = vec2(u, v);
    return true;
}

bool bvhIsLeaf(BvhNode node) { return (node.count & BVH_LEAF_BIT) != 0u; }

uint bvhLeafTriangles(BvhNode node) { return node.count & ~BVH_LEAF_BIT; }

#endif
