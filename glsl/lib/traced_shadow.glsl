// Shadow rays through the scene's boundary meshes and CSG (thesis 3.4, Eq. 3.5; docs/rendering-model.md,
// "Lighting models", shadow_geometry = "meshes"): the shadow ray's sorted hits come from the BVH
// (lib/ray_hits.glsl) into the fragment record, and the ray is walked group by group as a camera
// ray is -- the inside counters of lib/csg.glsl, groups of coincident hits crossed together
// (groupTolerance), evaluateCsg after each group -- so a leaf shadows only where it is active:
// inside its boundary mesh and every CSG node above it. In each segment [t0, t1] of the shadow ray:
//   * an active volume leaf (not emission-only) adds the midpoint rule on n = ceil((t1 - t0) / h)
//     cells of h = shadowStepFactor x its world step, anchored at the segment's light-side end
//     t1 (the last cell partial, weighted by its length): the box method's lattice, with the
//     box chord replaced by the segment, so a box-bounded volume without CSG shadows as before;
//   * an active material leaf (not emission-only) adds sigma_t (t1 - t0), exact.
// Volume values are clamped to the voxel centres (clamp-to-edge, docs/rendering-model.md): a
// boundary mesh may reach past the volume's box.
//
// The camera ray's inside state (insideCount, csgValue, csgActive) is saved and restored around
// each shadow ray: the walk of the camera ray goes on unchanged.
//
// Reads defines: NUM_LEAVES, NUM_VOLUMES, HAS_MATERIALS (0 | 1, default 0), MAX_RAY_HITS,
//   LEAF_EMISSION_ONLY. The step factor, the sample guard and the optical depth at which a ray
//   stops are arguments (lib/lighting.glsl passes shadowStepFactor, maxShadowSamples, SHADOW_TAU_MAX).
#ifndef GLVOL_TRACED_SHADOW_GLSL
#define GLVOL_TRACED_SHADOW_GLSL

#ifndef HAS_MATERIALS
#define HAS_MATERIALS 0
#endif
#define RAY_HITS_INSIDE_STATE 1
#include "lib/ray_hits.glsl"
#include "lib/csg.glsl"
#include "lib/fragment_record.glsl"
#include "lib/scene_records.glsl"
#include "lib/transfer_function.glsl"
#include "lib/volume_atlas.glsl"

// Optical depth of the active leaves over [t0, t1] of the shadow ray pWorld + t toLight; each
// volume at stepFactor x its world step, at most maxSamples samples, its march cut off once the
// total passes tauMax.
float shadowSegmentDepth(vec3 pWorld, vec3 toLight, float t0, float t1, float stepFactor, uint maxSamples, float tauMax) {
    float len = t1 - t0;
    if (len <= 0.0) return 0.0;
    float tau = 0.0;
    for (int v = 0; v < NUM_VOLUMES; ++v) {
        if (!leafActive(v) || (leaves[v].info.x & LEAF_EMISSION_ONLY) != 0) continue;
        float h = stepFactor * leaves[v].atlasTexel.w;
        uint n = uint(clamp(ceil(len / h), 1.0, float(maxSamples)));
        h = max(h, len / float(n));
        float r = len - float(n - 1u) * h;
        mat4 m = leaves[v].atlasFromWorld;
        vec3 a = (m * vec4(pWorld + (t1 - 0.5 * h) * toLight, 1.0)).xyz;
        vec3 da = mat3(m) * (toLight * -h);
        vec3 lo = leaves[v].atlasVoxelLo.xyz, hi = leaves[v].atlasVoxelHi.xyz;
        vec4 tfMap = leaves[v].tfMap;
        float sigmaSum = 0.0;
        for (uint i = 0u; i + 1u < n; ++i) {
            sigmaSum += transferLookup(tfMap, transferCoordinate(tfMap, sampleAtlas(clamp(a + float(i) * da, lo, hi)))).a;
            if ((i & 7u) == 7u && tau + sigmaSum * h > tauMax) break;
        }
        float sigmaLast = transferLookup(tfMap, transferCoordinate(tfMap, sampleAtlas(clamp(a + float(n - 1u) * da, lo, hi)))).a;
        tau += sigmaSum * h + sigmaLast * r;
    }
#if HAS_MATERIALS
    for (int m = NUM_VOLUMES; m < NUM_LEAVES; ++m) {
        float sigma = leaves[m].material.a;
        if (sigma > 0.0 && leafActive(m) && (leaves[m].info.x & LEAF_EMISSION_ONLY) == 0) tau += sigma * len;
    }
#endif
    return tau;
}

// Optical depth from pWorld along toLight (unit) over [0, tMax] through the active leaves
// (arguments as shadowSegmentDepth; the walk stops once the depth passes tauMax).
float tracedShadowOpticalDepth(vec3 pWorld, vec3 toLight, float tMax, float stepFactor, uint maxSamples, float tauMax) {
    int cameraInside[NUM_LEAVES];
    for (int i = 0; i < NUM_LEAVES; ++i) cameraInside[i] = insideCount[i];
    collectRayHits(pWorld, toLight, 3.0e38);  // every hit: the inside state at t = 0
    evaluateCsg();
    float tau = 0.0;
    float t0 = 0.0;
    uint i = 0u;
    // Beyond the last hit every leaf is outside (closed meshes): nothing more to integrate.
    while (i < rayHitCount && tau <= tauMax) {
        float tGroup = rayHits[i].t;
        tau += shadowSegmentDepth(pWorld, toLight, t0, min(tGroup, tMax), stepFactor, maxSamples, tauMax);
        if (tGroup >= tMax) break;
        float tolerance = groupTolerance(tGroup);
        while (i < rayHitCount && rayHits[i].t - tGroup <= tolerance) {
            uint meta = rayHits[i].meta;
            insideCount[fragmentLeaf(meta)] += fragmentIsBack(meta) ? -1 : 1;
            t0 = rayHits[i].t;
            ++i;
        }
        evaluateCsg();
    }
    for (int k = 0; k < NUM_LEAVES; ++k) insideCount[k] = cameraInside[k];
    evaluateCsg();
    return tau;
}

#endif
