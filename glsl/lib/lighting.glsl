// Light transport for volume samples (thesis 3.4, Eq. 3.4-3.5; docs/rendering-model.md,
// "Lighting models"): L1 = the light of each source attenuated along a shadow ray, T(x) =
// exp(-integral of sigma) (Eq. 3.5); L2 = L1 plus single scattering with the Henyey-Greenstein
// phase function (Eq. 3.4) and gradient-guided scatter samples. Boundary surfaces (lib/surface.glsl)
// receive shadows under both (lightSurface).
//
// Reads defines: NUM_LEAVES, NUM_VOLUMES, NUM_LIGHTS (> 0), HAS_MATERIALS, HAS_VOLUME_SHADING,
//   HAS_SCATTERING (0 | 1, default 0), GRADIENT_EPSILON; LEAF_EMISSION_ONLY (glvol.gl.layout);
//   TRACED_SHADOWS (0 | 1, default 0: shadow rays through the boundary meshes and CSG,
//   lib/traced_shadow.glsl, instead of the box method below; RenderOptions.shadow_geometry).
// Uniforms: shadowStepFactor (shadow-ray step in units of each volume's smallest voxel edge),
//   shadowLength (mm, longest shadow ray; 3e38 = unbounded), maxShadowSamples (per leaf
//   and shadow ray, a guard as maxSegmentSamples),
//   scatterG (HG asymmetry g, clamped to +-HG_G_LIMIT), scatterSamples (1..15, most scatter
//   samples per volume sample), scatterRadius (voxels, distance of the farthest scatter sample).
//
// Which leaves a shadow ray meets. The fragment lists describe the primary ray only, so a shadow
// ray cannot reuse them. Two methods, chosen by RenderOptions.shadow_geometry: "meshes"
// (TRACED_SHADOWS) walks the shadow ray's hits from the scene BVH with the CSG tree
// (lib/traced_shadow.glsl); "boxes", the default and the cheaper, is the analytic box method
// described here: each leaf is replaced by a box in its own frame,
// intersected with the shadow ray by a slab test --
//   * a volume leaf by its box of whole voxels (atlas coordinates [lo - texel/2, hi + texel/2]),
//   * a material leaf by the bounding box of its boundary mesh in its object frame (the record
//     carries object_from_world in atlasFromWorld and the box in atlasVoxelLo/Hi, texel 0).
// This is exact for volume leaves with their default box boundary and for box-shaped
// materials (also rotated ones); a leaf with another boundary mesh shadows as its box, and CSG
// is not evaluated along shadow rays (a cut-away part still casts its shadow). Emission-only
// leaves (LEAF_EMISSION_ONLY) neither receive nor cast shadows. Extinctions of overlapping leaves
// add (thesis 3.2.3), so the optical depth is the sum of one integral per leaf: each volume is
// marched over its own chord at its own step h (midpoint rule on a lattice anchored at the
// light-side end, n = ceil(len / h), the last cell partial), each material contributes sigma_t
// times its chord length exactly.
#ifndef GLVOL_LIGHTING_GLSL
#define GLVOL_LIGHTING_GLSL

#include "lib/camera.glsl"
#include "lib/scene_records.glsl"
#include "lib/transfer_function.glsl"
#include "lib/volume_atlas.glsl"

#ifndef HAS_SCATTERING
#define HAS_SCATTERING 0
#endif
#ifndef HAS_MATERIALS
#define HAS_MATERIALS 0
#endif
#ifndef GRADIENT_EPSILON
#define GRADIENT_EPSILON 1e-4
#endif
#ifndef TRACED_SHADOWS
#define TRACED_SHADOWS 0
#endif
#if NUM_LIGHTS < 1
#error lib/lighting.glsl needs NUM_LIGHTS >= 1
#endif

// Optical depth past which a shadow ray stops marching (T < 1e-5).
const float SHADOW_TAU_MAX = 11.5;
// A point light closer than this (mm) to the sample: zero-length shadow ray, T = 1.
const float SHADOW_MIN_LENGTH = 1e-6;

uniform float shadowStepFactor;
uniform float shadowLength;
uniform uint maxShadowSamples;

// Ray parameters [tEnter, tExit] (world mm along dir, |dir| = 1 in world) where the ray
// origin + t * dir, mapped by boxFromWorld, lies in the box [lo, hi]; tExit < tEnter: missed.
vec2 boxInterval(mat4 boxFromWorld, vec3 lo, vec3 hi, vec3 origin, vec3 dir) {
    vec3 o = (boxFromWorld * vec4(origin, 1.0)).xyz;
    vec3 d = mat3(boxFromWorld) * dir;
    // Axis-parallel components: 1e-30 keeps 1/d finite; o outside the slab then misses.
    vec3 inv = 1.0 / mix(d, vec3(1e-30), lessThan(abs(d), vec3(1e-30)));
    vec3 ta = (lo - o) * inv, tb = (hi - o) * inv;
    vec3 tNear = min(ta, tb), tFar = max(ta, tb);
    return vec2(max(max(tNear.x, tNear.y), tNear.z), min(min(tFar.x, tFar.y), tFar.z));
}

#if TRACED_SHADOWS
#include "lib/traced_shadow.glsl"
#endif

// Optical depth (dimensionless) from pWorld along toLight (unit) over [0, tMax] through every
// leaf that casts shadows (see the header for the method; TRACED_SHADOWS: lib/traced_shadow.glsl).
float shadowOpticalDepth(vec3 pWorld, vec3 toLight, float tMax) {
#if TRACED_SHADOWS
    return tracedShadowOpticalDepth(pWorld, toLight, tMax, shadowStepFactor, maxShadowSamples, SHADOW_TAU_MAX);
#else
    float tau = 0.0;
    for (int v = 0; v < NUM_VOLUMES; ++v) {
        if ((leaves[v].info.x & LEAF_EMISSION_ONLY) != 0) continue;
        vec3 halfTexel = 0.5 * leaves[v].atlasTexel.xyz;
        mat4 m = leaves[v].atlasFromWorld;
        vec2 span = boxInterval(m, leaves[v].atlasVoxelLo.xyz - halfTexel, leaves[v].atlasVoxelHi.xyz + halfTexel, pWorld, toLight);
        float t0 = max(span.x, 0.0), t1 = min(span.y, tMax);
        if (t1 <= t0) continue;
        // Samples on a lattice anchored at the light-side end t1: sample k at t1 - (k + 0.5) h,
        // the last one weighted by the remainder r in (0, h]. All points of one line towards the
        // light share the lattice, so T is exactly monotone along a shadow ray.
        float len = t1 - t0;
        float h = shadowStepFactor * leaves[v].atlasTexel.w;
        uint n = uint(clamp(ceil(len / h), 1.0, float(maxShadowSamples)));
        h = max(h, len / float(n));
        float r = len - float(n - 1u) * h;
        vec3 a = (m * vec4(pWorld + (t1 - 0.5 * h) * toLight, 1.0)).xyz;
        vec3 da = mat3(m) * (toLight * -h);
        vec4 tfMap = leaves[v].tfMap;
        float sigmaSum = 0.0;
        for (uint i = 0u; i + 1u < n; ++i) {
            sigmaSum += transferLookup(tfMap, transferCoordinate(tfMap, sampleAtlas(a + float(i) * da))).a;
            if ((i & 7u) == 7u && tau + sigmaSum * h > SHADOW_TAU_MAX) break;
        }
        float sigmaLast = transferLookup(tfMap, transferCoordinate(tfMap, sampleAtlas(a + float(n - 1u) * da))).a;
        tau += sigmaSum * h + sigmaLast * r;
        if (tau > SHADOW_TAU_MAX) return tau;
    }
#if HAS_MATERIALS
    for (int m = NUM_VOLUMES; m < NUM_LEAVES; ++m) {
        float sigma = leaves[m].material.a;
        if (sigma <= 0.0 || (leaves[m].info.x & LEAF_EMISSION_ONLY) != 0) continue;
        vec2 span = boxInterval(leaves[m].atlasFromWorld, leaves[m].atlasVoxelLo.xyz, leaves[m].atlasVoxelHi.xyz, pWorld, toLight);
        tau += sigma * max(min(span.y, tMax) - max(span.x, 0.0), 0.0);
    }
#endif
    return tau;
#endif
}

// Unit vector from pWorld towards light i and the shadow-ray length (mm) to it (shadowLength
// at most). A point light on the sample gives length 0 and the direction fallback.
vec3 lightDirection(int i, vec3 pWorld, vec3 fallback, out float tMax) {
    vec4 lp = lights[i].position;
    if (lp.w > 0.5) {
        vec3 toLight = lp.xyz - pWorld;
        float distance = length(toLight);
        tMax = min(distance, shadowLength);
        return distance > SHADOW_MIN_LENGTH ? toLight / distance : fallback;
    }
    tMax = shadowLength;
    return -lp.xyz;
}

// Transmittance T_i(x) in [0, 1] towards each light (Eq. 3.5), computed once per sample
// position and shared by all volumes active there (keyed by the sample's ray parameter).
float lightTransmittance[NUM_LIGHTS];
float lightCacheT = -1.0;

void updateLightTransmittance(vec3 pWorld, float tSample, vec3 fallback) {
    if (tSample == lightCacheT) return;
    lightCacheT = tSample;
    for (int i = 0; i < NUM_LIGHTS; ++i) {
        float tMax;
        vec3 toLight = lightDirection(i, pWorld, fallback, tMax);
        lightTransmittance[i] = tMax > SHADOW_MIN_LENGTH ? exp(-shadowOpticalDepth(pWorld, toLight, tMax)) : 1.0;
    }
}

#if HAS_SCATTERING
// |g| at or below 1 - 1e-3: the HG lobe for |g| -> 1 is a delta; the limit is kept finite.
const float HG_G_LIMIT = 0.999;
// Gradient (normalized value per voxel) at which a sample gets the most scatter samples.
const float SCATTER_GRADIENT_FULL = 0.05;
const float GOLDEN_ANGLE = 2.39996323;

uniform float scatterG;
uniform int scatterSamples;
uniform float scatterRadius;

// Henyey-Greenstein phase function (Eq. 3.4), 1/sr, for the cosine of the angle between the
// light's propagation direction and the scattered direction (the thesis writes + 2 g cos with
// the angle measured to the direction towards the light). Integrates to 1 over the sphere.
float henyeyGreenstein(float cosTheta, float g) {
    g = clamp(g, -HG_G_LIMIT, HG_G_LIMIT);
    float c = clamp(cosTheta, -1.0, 1.0);
    // 1 + g^2 - 2 g c as a sum of two non-negative terms: no cancellation at the lobe's peak.
    float denom = g >= 0.0 ? (1.0 - g) * (1.0 - g) + 2.0 * g * (1.0 - c) : (1.0 + g) * (1.0 + g) - 2.0 * g * (1.0 + c);
    denom = max(denom, 1e-12);
    return (1.0 - g * g) / (4.0 * 3.14159265358979 * denom * sqrt(denom));
}

// Local scattering estimate A in [0, 1] around atlas point a of leaf v: the weighted mean
// scattering opacity 1 - exp(-sigma h) (h: one voxel) of m gradient-guided scatter samples.
// Where the thesis is vague we chose: m = 1 + (scatterSamples - 1) * min(|g| / 0.05, 1), more
// samples where the density falls off sharply; the samples lie at radii r_k = scatterRadius
// (k + 1) / m voxels along directions spread (golden-angle spiral, half-angle ~27 deg) around
// -g, towards the less dense medium; weight w_k = (1e-3 + G_k) / (1 + r_k) with G_k the gradient
// magnitude at sample k estimated from the previous sample along the chain (one fetch per scatter
// sample instead of six).
float scatterEstimate(int v, vec3 a, vec3 gVoxel, float w0) {
    vec4 tfMap = leaves[v].tfMap;
    vec3 texel = leaves[v].atlasTexel.xyz;
    vec3 lo = leaves[v].atlasVoxelLo.xyz, hi = leaves[v].atlasVoxelHi.xyz;
    float h = leaves[v].atlasTexel.w;
    float gLength = length(gVoxel);
    int m = 1 + int(float(max(scatterSamples, 1) - 1) * min(gLength / SCATTER_GRADIENT_FULL, 1.0));
    vec3 u = gLength > GRADIENT_EPSILON ? -gVoxel / gLength : vec3(0.0, 0.0, 1.0);
    vec3 e1 = normalize(abs(u.x) < 0.9 ? cross(u, vec3(1.0, 0.0, 0.0)) : cross(u, vec3(0.0, 1.0, 0.0)));
    vec3 e2 = cross(u, e1);
    float weightSum = 0.0, scatterSum = 0.0;
    float wPrevious = w0, rPrevious = 0.0;
    for (int k = 0; k < m; ++k) {
        float r = scatterRadius * float(k + 1) / float(m);
        float phi = GOLDEN_ANGLE * float(k);
        vec3 dir = normalize(u + 0.5 * (cos(phi) * e1 + sin(phi) * e2));
        float w = sampleAtlas(clamp(a + texel * (r * dir), lo, hi));
        float gradient = abs(w - wPrevious) / max(r - rPrevious, 1e-6);
        float weight = (1e-3 + gradient) / (1.0 + r);
        float sigma = transferLookup(tfMap, transferCoordinate(tfMap, w)).a;
        scatterSum += weight * (1.0 - exp(-sigma * h));
        weightSum += weight;
        wPrevious = w;
        rPrevious = r;
    }
    return scatterSum / weightSum;
}
#endif

// The direct (diffuse + specular) Phong colour of one light; phong = (k_a, k_d, k_s, shininess),
// n faces toEye. The ambient term k_a albedo is not attenuated by the shadow.
vec3 phongDirect(vec3 albedo, vec3 n, vec3 toEye, vec3 toLight, vec4 phong) {
    vec3 h = normalize(toLight + toEye);
    return phong.y * max(dot(n, toLight), 0.0) * albedo + phong.z * pow(max(dot(n, h), 0.0), phong.w);
}

// Colour of a boundary surface point at ray parameter t receiving shadows (L1 and L2 alike;
// surfaces do not scatter): sum_l I_l (k_a c + T_l (k_d c max(n.l, 0) + k_s max(n.h, 0)^s)),
// two-sided n (docs/rendering-model.md, "Lighting models"). The shadow ray starts on the
// surface: its own leaf counts over its box from there (zero length where the ray leaves the
// box, the light's side of a box face; the box's chord for another boundary mesh).
vec3 lightSurface(vec3 albedo, vec3 n, Ray ray, float t, vec4 phong) {
    vec3 pWorld = ray.origin + t * ray.direction;
    vec3 toEye = -ray.direction;
    updateLightTransmittance(pWorld, t, toEye);
    if (dot(n, toEye) < 0.0) n = -n;
    vec3 result = vec3(0.0);
    for (int i = 0; i < NUM_LIGHTS; ++i) {
        float tMax;
        vec3 toLight = lightDirection(i, pWorld, toEye, tMax);
        result += lights[i].color.rgb * (phong.x * albedo + lightTransmittance[i] * phongDirect(albedo, n, toEye, toLight, phong));
    }
    return result;
}

// Colour of a lit volume sample of leaf v at atlas point a with normalized value w (albedo = TF
// colour), at ray parameter t: L1, or L2 with HAS_SCATTERING (docs/rendering-model.md,
// "Lighting models").
vec3 lightVolumeSample(int v, vec3 a, float w, vec3 albedo, Ray ray, float t) {
    vec3 pWorld = ray.origin + t * ray.direction;
    vec3 toEye = -ray.direction;
    updateLightTransmittance(pWorld, t, toEye);
#if HAS_VOLUME_SHADING || HAS_SCATTERING
    vec3 g = atlasGradient(a, leaves[v].atlasTexel.xyz, leaves[v].atlasVoxelLo.xyz, leaves[v].atlasVoxelHi.xyz);
#endif
#if HAS_VOLUME_SHADING
    bool shaded = (leaves[v].info.x & LEAF_VOLUME_SHADING) != 0 && length(g) >= GRADIENT_EPSILON;
    vec4 phong = leaves[v].volumePhong;
    vec3 n = shaded ? -normalize(mat3(leaves[v].gradientToWorld) * g) : toEye;
    if (dot(n, toEye) < 0.0) n = -n;
#endif
#if HAS_SCATTERING
    float scatter = scatterEstimate(v, a, g, w);
#endif
    vec3 result = vec3(0.0);
    for (int i = 0; i < NUM_LIGHTS; ++i) {
        float tMax;
        vec3 toLight = lightDirection(i, pWorld, toEye, tMax);
        vec3 intensity = lights[i].color.rgb;
        float T = lightTransmittance[i];
        vec3 local = T * albedo;
#if HAS_VOLUME_SHADING
        if (shaded) local = phong.x * albedo + T * phongDirect(albedo, n, toEye, toLight, phong);
#endif
#if HAS_SCATTERING
        // Single scattering towards the viewer: light propagates along -toLight, leaves along toEye.
        local += T * albedo * (4.0 * 3.14159265358979 * henyeyGreenstein(dot(-toLight, toEye), scatterG)) * scatter;
#endif
        result += intensity * local;
    }
    return result;
}

#endif
