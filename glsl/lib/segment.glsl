// Ray casting of one homogeneous segment [t0, t1] (thesis 3.2.3): the active volumes are
// sampled at one common world step, the smallest step of the active volumes times
// stepFactor; active homogeneous materials are integrated exactly when no volume is active.
// Samples sit at the midpoints of n = ceil(L / step) equal sub-intervals of the segment.
//
// Reads defines: NUM_LEAVES, NUM_VOLUMES (leaves 0..NUM_VOLUMES-1 are volume leaves),
//   HAS_MATERIALS, HAS_VOLUME_SHADING, MODE_MIP, GRADIENT_EPSILON, ACTIVE_SLOTS (1..4: volumes
//   held in registers per segment, default 4), HAS_SHADOWS (0 | 1, default 0: volume samples lit
//   by light transport, lib/lighting.glsl; otherwise Phong), HAS_SCATTERING (with HAS_SHADOWS),
//   HAS_SEPARABLE (0 | 1, default 0: AND groups of volume leaves, lib/separable_tf.glsl).
// Uniforms: stepFactor, earlyTermination, maxSegmentSamples; with HAS_SHADOWS those of lighting.glsl.
#ifndef GLVOL_SEGMENT_GLSL
#define GLVOL_SEGMENT_GLSL

#include "lib/camera.glsl"
#include "lib/scene_records.glsl"
#include "lib/csg.glsl"
#include "lib/composite.glsl"
#include "lib/transfer_function.glsl"
#include "lib/volume_atlas.glsl"

#ifndef HAS_MATERIALS
#define HAS_MATERIALS 0
#endif
#ifndef HAS_VOLUME_SHADING
#define HAS_VOLUME_SHADING 0
#endif
#ifndef MODE_MIP
#define MODE_MIP 0
#endif
#ifndef GRADIENT_EPSILON
#define GRADIENT_EPSILON 1e-4
#endif
#ifndef HAS_SHADOWS
#define HAS_SHADOWS 0
#endif
#ifndef HAS_SEPARABLE
#define HAS_SEPARABLE 0
#endif
#if HAS_SEPARABLE
#include "lib/separable_tf.glsl"
#endif

// Gradient Phong shading without the lighting models (those shade in lib/lighting.glsl).
#define PHONG_VOLUME_SHADING (HAS_VOLUME_SHADING && !HAS_SHADOWS)
#if PHONG_VOLUME_SHADING
#include "lib/phong.glsl"
#endif

uniform float stepFactor;
uniform float earlyTermination;
uniform uint maxSegmentSamples;

#if HAS_SHADOWS
#include "lib/lighting.glsl"
#endif

bool rayTerminated(RayState s) { return 1.0 - s.transmittance >= earlyTermination; }

// Composites one sample; true when the ray has reached the early-termination opacity.
bool compositeSample(inout RayState s, float sigma, vec3 emission, float d) {
#if HAS_SEPARABLE
    separableResolve(sigma, emission);  // the AND groups' contributions to this sample
#endif
    compositeExtinction(s, sigma, emission, d);
    s.samples += 1u;
    return rayTerminated(s);
}

#ifndef ACTIVE_SLOTS
#define ACTIVE_SLOTS 4
#endif
#if ACTIVE_SLOTS < 1 || ACTIVE_SLOTS > 4
#error ACTIVE_SLOTS must lie in 1..4
#endif

#if NUM_VOLUMES > 0
// One active volume's ray in atlas space for the current segment.
struct VolumeRay {
    vec3 start;   // atlas coordinate of the first midpoint sample
    vec3 step;    // increment per sample
    vec4 tfMap;   // copy of the leaf's tfMap (no storage-buffer load per sample)
    int leaf;
    // Atlas coordinates of the first and last voxel centres: value fetches are clamped to them.
    vec3 voxelLo;
    vec3 voxelHi;
#if HAS_SEPARABLE
    int group;  // its AND group, -1: none (LeafRecord info.w - 1)
#endif
#if PHONG_VOLUME_SHADING
    // Copies of the leaf's shading fields: loading them from the storage buffer per sample
    // cost a quarter of a shaded frame on llvmpipe.
    int flags;
    vec3 texel;
    mat3 gradientToWorld;
    vec4 phong;
#endif
};

// The first ACTIVE_SLOTS (1..4) active volumes of a segment live in four named variables, so
// the compiler keeps them in registers: dynamically indexed private arrays (and arrays it
// fails to unroll) are several times slower per sample on SIMD CPU drivers. Further active
// volumes go to a dynamically indexed overflow array. The host sets ACTIVE_SLOTS to
// min(NUM_VOLUMES, 4) so unused slots cost nothing.
#define OVERFLOW_SLOTS (NUM_VOLUMES > ACTIVE_SLOTS ? NUM_VOLUMES - ACTIVE_SLOTS : 1)

// Common step (world mm) of the active volumes: the smallest voxel edge times stepFactor.
float activeVolumeStep(out int count) {
    count = 0;
    float step = 3.0e38;
    for (int v = 0; v < NUM_VOLUMES; ++v) {
        if (leafActive(v)) {
            ++count;
            step = min(step, leaves[v].atlasTexel.w);
        }
    }
    return step * stepFactor;
}

// Number of midpoint samples of a segment of length L; sets the sub-interval d.
uint segmentSampleCount(float L, float step, out float d) {
    uint n = uint(clamp(ceil(L / step), 1.0, float(maxSegmentSamples)));
    d = L / float(n);
    return n;
}

// Fills the register slots and the overflow array with the active volumes' rays for samples
// at t0 + (i + 0.5) d.
void setupVolumeRays(Ray ray, float t0, float d, out VolumeRay slot0, out VolumeRay slot1, out VolumeRay slot2,
                     out VolumeRay slot3, out VolumeRay extra[OVERFLOW_SLOTS]) {
    int k = 0;
    vec4 pFirst = vec4(ray.origin + (t0 + 0.5 * d) * ray.direction, 1.0);
    for (int v = 0; v < NUM_VOLUMES; ++v) {
        if (!leafActive(v)) continue;
        mat4 m = leaves[v].atlasFromWorld;
        VolumeRay vr;
        vr.start = (m * pFirst).xyz;
        vr.step = mat3(m) * (ray.direction * d);
        vr.tfMap = leaves[v].tfMap;
        vr.leaf = v;
        vr.voxelLo = leaves[v].atlasVoxelLo.xyz;
        vr.voxelHi = leaves[v].atlasVoxelHi.xyz;
#if HAS_SEPARABLE
        vr.group = leaves[v].info.w - 1;
#endif
#if PHONG_VOLUME_SHADING
        vr.flags = leaves[v].info.x;
        vr.texel = leaves[v].atlasTexel.xyz;
        vr.gradientToWorld = mat3(leaves[v].gradientToWorld);
        vr.phong = leaves[v].volumePhong;
#endif
        if (k == 0) slot0 = vr;
        else if (k == 1) slot1 = vr;
        else if (k == 2) slot2 = vr;
        else if (k == 3) slot3 = vr;
#if NUM_VOLUMES > ACTIVE_SLOTS
        else extra[k - ACTIVE_SLOTS] = vr;
#endif
        ++k;
    }
}
#endif

#if PHONG_VOLUME_SHADING && NUM_VOLUMES > 0
// Gradient Phong shading of a volume sample; flat regions (|grad w| < GRADIENT_EPSILON per voxel) stay unshaded.
vec3 shadeVolumeSample(VolumeRay vr, vec3 a, vec3 albedo, Ray ray, float t) {
    vec3 g = atlasGradient(a, vr.texel, vr.voxelLo, vr.voxelHi);
    if (length(g) < GRADIENT_EPSILON) return albedo;
    vec3 n = -normalize(vr.gradientToWorld * g);
    return phongShade(albedo, n, -ray.direction, ray.origin + t * ray.direction, vr.phong);
}
#endif

#if NUM_VOLUMES > 0
// Normalized value w of a volume at atlas point a, clamped to the slot's voxel centres: the
// clamp-to-edge of docs/rendering-model.md wherever a sample lies. The slot's one-voxel border
// gives the same value inside the box of whole voxels; a boundary mesh that reaches past the
// box would otherwise read the neighbouring slot (another volume) or the atlas's edge.
float volumeValue(VolumeRay vr, vec3 a) {
    return sampleAtlas(clamp(a, vr.voxelLo, vr.voxelHi));
}
#endif

#if !MODE_MIP
#if NUM_VOLUMES > 0
// Adds one volume's extinction and extinction-weighted emission at sample i. Gradient taps
// take the unclamped point (atlasGradient clamps each tap), as the reference's central
// differences of the clamped field do.
void accumulateVolumeSample(VolumeRay vr, uint i, Ray ray, float tMid, inout float sigma, inout vec3 emission) {
    vec3 a = vr.start + float(i) * vr.step;
#if HAS_SHADOWS
    float w = volumeValue(vr, a);
    vec4 tf = transferLookup(vr.tfMap, transferCoordinate(vr.tfMap, w));
    vec3 c = tf.rgb;
    if (tf.a > 0.0 && (leaves[vr.leaf].info.x & LEAF_EMISSION_ONLY) == 0) c = lightVolumeSample(vr.leaf, a, w, c, ray, tMid);
#else
    vec4 tf = transferLookup(vr.tfMap, transferCoordinate(vr.tfMap, volumeValue(vr, a)));
    vec3 c = tf.rgb;
#endif
#if PHONG_VOLUME_SHADING
    if (tf.a > 0.0 && (vr.flags & LEAF_VOLUME_SHADING) != 0) c = shadeVolumeSample(vr, a, c, ray, tMid);
#endif
#if HAS_SEPARABLE
    if (vr.group >= 0) { separableAdd(vr.group, tf.rgb, c, tf.a, vr.tfMap.w); return; }  // an AND group's leaf
#endif
    sigma += tf.a;
    emission += tf.a * c;
}
#endif

void integrateSegment(inout RayState s, Ray ray, float t0, float t1) {
    float L = t1 - t0;
    if (L <= 0.0) return;
    float sigmaMaterial = 0.0;
    vec3 emissionMaterial = vec3(0.0);
#if HAS_MATERIALS
    for (int i = NUM_VOLUMES; i < NUM_LEAVES; ++i) {
        if (leafActive(i)) {
            vec4 m = leaves[i].material;
            sigmaMaterial += m.a;
            emissionMaterial += m.a * m.rgb;
        }
    }
#endif
#if NUM_VOLUMES > 0
    int count;
    float step = activeVolumeStep(count);
    if (count > 0) {
        float d;
        uint n = segmentSampleCount(L, step, d);
        VolumeRay slot0, slot1, slot2, slot3;
        VolumeRay extra[OVERFLOW_SLOTS];
        setupVolumeRays(ray, t0, d, slot0, slot1, slot2, slot3, extra);
        // One loop per number of active volumes: each touches only the slots it needs, so a
        // SIMD driver that executes masked branches does not fetch for empty slots.
        if (count == 1) {
            for (uint i = 0u; i < n; ++i) {
                float sigma = sigmaMaterial;
                vec3 emission = emissionMaterial;
                accumulateVolumeSample(slot0, i, ray, t0 + (float(i) + 0.5) * d, sigma, emission);
                if (compositeSample(s, sigma, emission, d)) return;
            }
#if ACTIVE_SLOTS > 1
        } else if (count == 2) {
            for (uint i = 0u; i < n; ++i) {
                float sigma = sigmaMaterial;
                vec3 emission = emissionMaterial;
                float tMid = t0 + (float(i) + 0.5) * d;
                accumulateVolumeSample(slot0, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot1, i, ray, tMid, sigma, emission);
                if (compositeSample(s, sigma, emission, d)) return;
            }
#endif
#if ACTIVE_SLOTS > 2
        } else if (count == 3) {
            for (uint i = 0u; i < n; ++i) {
                float sigma = sigmaMaterial;
                vec3 emission = emissionMaterial;
                float tMid = t0 + (float(i) + 0.5) * d;
                accumulateVolumeSample(slot0, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot1, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot2, i, ray, tMid, sigma, emission);
                if (compositeSample(s, sigma, emission, d)) return;
            }
#endif
#if ACTIVE_SLOTS > 3
        } else {
            for (uint i = 0u; i < n; ++i) {
                float sigma = sigmaMaterial;
                vec3 emission = emissionMaterial;
                float tMid = t0 + (float(i) + 0.5) * d;
                accumulateVolumeSample(slot0, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot1, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot2, i, ray, tMid, sigma, emission);
                accumulateVolumeSample(slot3, i, ray, tMid, sigma, emission);
#if NUM_VOLUMES > ACTIVE_SLOTS
                for (int k = ACTIVE_SLOTS; k < count; ++k) accumulateVolumeSample(extra[k - ACTIVE_SLOTS], i, ray, tMid, sigma, emission);
#endif
                if (compositeSample(s, sigma, emission, d)) return;
            }
#endif
        }
        return;
    }
#endif
    compositeExtinction(s, sigmaMaterial, emissionMaterial, L);
}
#else
// Maximum intensity projection: the largest TF coordinate over all samples of all active volumes;
// a tie goes to the first leaf (docs/rendering-model.md, "MIP mode"), whatever the sample order.
struct MipState {
    float u;
    int leaf;
};

void mipVolumeSample(VolumeRay vr, uint i, inout MipState m) {
    float u = transferCoordinate(vr.tfMap, volumeValue(vr, vr.start + float(i) * vr.step));
    if (u > m.u || (u == m.u && vr.leaf < m.leaf)) { m.u = u; m.leaf = vr.leaf; }
}

void mipSegment(inout MipState m, inout RayState s, Ray ray, float t0, float t1) {
    float L = t1 - t0;
    if (L <= 0.0) return;
    int count;
    float step = activeVolumeStep(count);
    if (count == 0) return;
    float d;
    uint n = segmentSampleCount(L, step, d);
    VolumeRay slot0, slot1, slot2, slot3;
    VolumeRay extra[OVERFLOW_SLOTS];
    setupVolumeRays(ray, t0, d, slot0, slot1, slot2, slot3, extra);
    for (uint i = 0u; i < n; ++i) {
        mipVolumeSample(slot0, i, m);
#if ACTIVE_SLOTS > 1
        if (count > 1) mipVolumeSample(slot1, i, m);
#endif
#if ACTIVE_SLOTS > 2
        if (count > 2) mipVolumeSample(slot2, i, m);
#endif
#if ACTIVE_SLOTS > 3
        if (count > 3) mipVolumeSample(slot3, i, m);
#endif
#if NUM_VOLUMES > ACTIVE_SLOTS
        for (int k = ACTIVE_SLOTS; k < count; ++k) mipVolumeSample(extra[k - ACTIVE_SLOTS], i, m);
#endif
        s.samples += 1u;
    }
}

// (rgb * alpha, alpha) of the TF at the maximum; alpha = 1 - exp(-extinction units).
vec4 mipColor(MipState m) {
    if (m.leaf < 0) return vec4(0.0);
    vec4 entry = transferEntry(leaves[m.leaf].tfMap, m.u);
    float alpha = 1.0 - exp(-entry.a);
    return vec4(entry.rgb * alpha, alpha);
}
#endif

#endif
