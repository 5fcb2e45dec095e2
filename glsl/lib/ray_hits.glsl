// A secondary ray's sorted hits with the scene's boundary triangles (thesis 2.1, Algorithm 1;
// docs/rendering-model.md, "Secondary rays"): the BVH (lib/bvh.glsl) is traversed with an explicit
// stack and every hit is kept in rayHits, a per-invocation array of FragmentNode, the record of
// the per-pixel fragment lists (lib/fragment_list.glsl): t, meta (leaf index, back bit), normal
// (the interpolated unit world vertex normal, octahedral); next, which links nothing here, is the
// index of the triangle hit in bvhTriangles (its exact face normal: optics with flat faces). So the walk over
// fragment groups (lib/fragment_record.glsl groupTolerance, lib/csg.glsl) reads a secondary ray's
// list as it reads a pixel's.
//
// The rules are the primary rays' (docs/rendering-model.md, "Segments and the active set"):
//   * a hit at t <= GROUP_EPSILON_ABS is no hit (fragmentAtRayOrigin): a ray that starts on a face
//     (a shadow ray from a surface point) starts on the side its direction points to;
//   * the inside state at t = 0 is (#back - #front) per leaf over the whole ray, as loadFragments
//     derives it (with RAY_HITS_INSIDE_STATE);
//   * a ray through an edge or vertex shared by several triangles of one leaf hits each of them:
//     a hit with the meta of a kept hit within the group tolerance of it is that crossing again
//     and is dropped (the float64 reference's _deduplicate).
// Only the MAX_RAY_HITS nearest hits are kept (insertion sort, as the K cap of the fragment
// lists); an invocation with a ray of more counts in statHitOverflowInvocations, and the ray's
// farthest hits are lost. A traversal stack deeper than BVH_STACK_SIZE (impossible for a tree of
// glvol/render/bvh.py, which stops at that depth) drops the subtree and counts in
// statStackOverflowInvocations: never silent.
//
// Reads defines: MAX_RAY_HITS, BVH_STACK_SIZE, BINDING_BVH_STATS (glvol.gl.layout);
//   RAY_HITS_INSIDE_STATE (0 | 1, default 0: also set insideCount of lib/csg.glsl, NUM_LEAVES).
#ifndef GLVOL_RAY_HITS_GLSL
#define GLVOL_RAY_HITS_GLSL

#include "lib/bvh.glsl"
#include "lib/fragment_list.glsl"
#include "lib/fragment_record.glsl"

#ifndef RAY_HITS_INSIDE_STATE
#define RAY_HITS_INSIDE_STATE 0
#endif
#if RAY_HITS_INSIDE_STATE
#include "lib/csg.glsl"
#endif

layout(std430, binding = BINDING_BVH_STATS) coherent buffer BvhStats {
    uint statHitOverflowInvocations;    // invocations with a secondary ray of more than MAX_RAY_HITS hits
    uint statStackOverflowInvocations;  // invocations with a secondary ray whose traversal stack overflowed
    uint statMaxHits;                   // most hits of an overflowing ray
    uint statPad;
};

// Each invocation (a pixel of the ray kernel, a ray of the query kernel) counts once.
bool rayHitsOverflowed = false;
bool rayStackOverflowed = false;

FragmentNode rayHits[MAX_RAY_HITS];
uint rayHitCount;  // kept hits, rayHits[0 .. rayHitCount - 1] in t order

// The interpolated unit normal of a hit (vertex normals weighted by the barycentrics), or the
// face normal where they cancel.
uint hitNormal(BvhTriangle tri, vec2 uv) {
    vec3 n = (1.0 - uv.x - uv.y) * unpackNormal(tri.normal0) + uv.x * unpackNormal(tri.normal1) + uv.y * unpackNormal(tri.normal2);
    if (dot(n, n) < 1e-24) n = cross(tri.e1, tri.e2);
    return packNormal(normalize(n));
}

// Adds one hit (of bvhTriangles[triangle]) unless it repeats a kept one; returns true where it is a
// crossing of its own.
bool addRayHit(float t, uint meta, BvhTriangle tri, uint triangle, vec2 uv) {
    for (uint j = 0u; j < rayHitCount; ++j) {
        if (rayHits[j].meta == meta && abs(rayHits[j].t - t) <= groupTolerance(min(t, rayHits[j].t))) return false;
    }
    int j;
    if (rayHitCount < uint(MAX_RAY_HITS)) {
        j = int(rayHitCount++);
    } else if (t < rayHits[MAX_RAY_HITS - 1].t) {
        j = MAX_RAY_HITS - 1;
    } else {
        return true;
    }
    while (j > 0 && rayHits[j - 1].t > t) {
        rayHits[j] = rayHits[j - 1];
        --j;
    }
    rayHits[j] = FragmentNode(t, meta, hitNormal(tri, uv), triangle);
    return true;
}

// Collects the hits of origin + t dir (|dir| = 1, t > GROUP_EPSILON_ABS) whose box entry lies
// below tKeep into rayHits, sorted; returns the number of crossings found (kept or not). With
// RAY_HITS_INSIDE_STATE, insideCount is the inside state at t = 0 (pass tKeep = 3e38: every hit
// of the ray counts).
uint collectRayHits(vec3 origin, vec3 dir, float tKeep) {
    rayHitCount = 0u;
    uint total = 0u;
#if RAY_HITS_INSIDE_STATE
    for (int i = 0; i < NUM_LEAVES; ++i) insideCount[i] = 0;
#endif
    // Axis-parallel components: 1e-30 keeps 1/d finite (lib/lighting.glsl boxInterval).
    vec3 invDir = 1.0 / mix(dir, vec3(1e-30), lessThan(abs(dir), vec3(1e-30)));
    uint stack[BVH_STACK_SIZE];
    int top = 0;
    bool stackOverflow = false;
    uint node = 0u;
    vec2 span = bvhBoxInterval(bvhNodes[0], origin, invDir);
    bool visiting = span.x <= span.y && span.y >= 0.0 && span.x <= tKeep;
    while (visiting) {
        BvhNode n = bvhNodes[node];
        if (bvhIsLeaf(n)) {
            uint count = bvhLeafTriangles(n);
            for (uint k = 0u; k < count; ++k) {
                BvhTriangle tri = bvhTriangles[n.first + k];
                float t;
                vec2 uv;
                bool back;
                if (!bvhTriangleHit(tri, origin, dir, t, uv, back) || fragmentAtRayOrigin(t) || t >= tKeep) continue;
                uint meta = packFragmentMeta(tri.leaf, back);
                if (addRayHit(t, meta, tri, n.first + k, uv)) {
                    ++total;
#if RAY_HITS_INSIDE_STATE
                    insideCount[tri.leaf] += back ? 1 : -1;
#endif
                }
            }
        } else {
            vec2 a = bvhBoxInterval(bvhNodes[n.first], origin, invDir);
            vec2 b = bvhBoxInterval(bvhNodes[n.first + 1u], origin, invDir);
            bool hitA = a.x <= a.y && a.y >= 0.0 && a.x <= tKeep;
            bool hitB = b.x <= b.y && b.y >= 0.0 && b.x <= tKeep;
            if (hitA || hitB) {
                // The nearer child first (fewer displaced hits in the insertion sort).
                bool aFirst = hitA && (!hitB || a.x <= b.x);
                node = aFirst ? n.first : n.first + 1u;
                if (hitA && hitB) {
                    if (top < BVH_STACK_SIZE) stack[top++] = aFirst ? n.first + 1u : n.first;
                    else stackOverflow = true;
                }
                continue;
            }
        }
        if (top == 0) break;
        node = stack[--top];
    }
    if (total > uint(MAX_RAY_HITS)) {
        if (!rayHitsOverflowed) atomicAdd(statHitOverflowInvocations, 1u);
        rayHitsOverflowed = true;
        atomicMax(statMaxHits, total);
    }
    if (stackOverflow && !rayStackOverflowed) {
        atomicAdd(statStackOverflowInvocations, 1u);
        rayStackOverflowed = true;
    }
    return total;
}

#endif
