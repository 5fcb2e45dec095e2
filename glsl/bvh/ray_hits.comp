#version 430
// BVH query kernel (glvol.render.bvh.trace_hits): one invocation per ray, the sorted hits of
// collectRayHits (lib/ray_hits.glsl) written out, for tests and host-side queries.
//
// Uniforms: rayCount.

layout(local_size_x = RAY_GROUP_SIZE) in;

#include "lib/ray_hits.glsl"

struct QueryRay {
    vec4 originMaxT;   // xyz: origin (world mm), w: keep hits below this t
    vec4 direction;    // xyz: unit direction
};

layout(std430, binding = BINDING_BVH_QUERY_RAYS) readonly buffer QueryRays {
    QueryRay queryRays[];
};

layout(std430, binding = BINDING_BVH_QUERY_HITS) writeonly buffer QueryHits {
    FragmentNode queryHits[];  // MAX_RAY_HITS per ray
};

layout(std430, binding = BINDING_BVH_QUERY_COUNTS) writeonly buffer QueryCounts {
    uvec2 queryCounts[];  // (kept, total) per ray
};

uniform uint rayCount;

void main() {
    uint id = gl_GlobalInvocationID.x;
    if (id >= rayCount) return;
    QueryRay r = queryRays[id];
    uint total = collectRayHits(r.originMaxT.xyz, r.direction.xyz, r.originMaxT.w);
    for (uint i = 0u; i < rayHitCount; ++i) queryHits[id * uint(MAX_RAY_HITS) + i] = rayHits[i];
    queryCounts[id] = uvec2(rayHitCount, total);
}
