// Volume atlas sampling (thesis 3.2.5): all volumes in one normalized 16-bit 3D texture,
// each in its own slot with one duplicated border voxel, so hardware trilinear filtering
// clamps at the volume edge inside the box of whole voxels. Callers clamp points that may lie
// beyond it to the slot's voxel centres (lib/segment.glsl, volumeValue).
//
// Reads defines: UNIT_VOLUME_ATLAS, UNIT_GRADIENT_ATLAS (layout), HAS_GRADIENTS (0 | 1, default 1:
//   atlasGradient is compiled; the ray kernel sets it only when shading or scattering needs
//   gradients), PRECOMPUTED_GRADIENTS (0 | 1, default 0: atlasGradient fetches the RGB16F
//   gradient atlas, glvol.render.atlas.GradientAtlas, instead of taking central differences).
#ifndef GLVOL_VOLUME_ATLAS_GLSL
#define GLVOL_VOLUME_ATLAS_GLSL

layout(binding = UNIT_VOLUME_ATLAS) uniform sampler3D volumeAtlas;

// Normalized voxel value w in [0, 1] at atlas coordinate a.
float sampleAtlas(vec3 a) {
    return texture(volumeAtlas, a).r;
}

#ifndef HAS_GRADIENTS
#define HAS_GRADIENTS 1
#endif

#ifndef PRECOMPUTED_GRADIENTS
#define PRECOMPUTED_GRADIENTS 0
#endif

#if HAS_GRADIENTS && PRECOMPUTED_GRADIENTS
layout(binding = UNIT_GRADIENT_ATLAS) uniform sampler3D gradientAtlas;

// Gradient of w in voxel units (dw per voxel), one fetch: the central differences at the voxel
// centres, precomputed from the same 16-bit values and interpolated trilinearly, at a clamped to
// the slot's voxel centres [lo, hi] (beyond them: the edge voxel's gradient, never the next slot).
vec3 atlasGradient(vec3 a, vec3 texel, vec3 lo, vec3 hi) {
    return texture(gradientAtlas, clamp(a, lo, hi)).xyz;
}
#elif HAS_GRADIENTS
// Central-difference gradient of w in voxel units (dw per voxel), one texel apart. Taps are
// clamped to the slot's voxel centres [lo, hi]: a sample in the outer half voxel would
// otherwise reach past the one-voxel border into the neighbouring slot.
vec3 atlasGradient(vec3 a, vec3 texel, vec3 lo, vec3 hi) {
    return 0.5 * vec3(
        sampleAtlas(clamp(a + vec3(texel.x, 0.0, 0.0), lo, hi)) - sampleAtlas(clamp(a - vec3(texel.x, 0.0, 0.0), lo, hi)),
        sampleAtlas(clamp(a + vec3(0.0, texel.y, 0.0), lo, hi)) - sampleAtlas(clamp(a - vec3(0.0, texel.y, 0.0), lo, hi)),
        sampleAtlas(clamp(a + vec3(0.0, 0.0, texel.z), lo, hi)) - sampleAtlas(clamp(a - vec3(0.0, 0.0, texel.z), lo, hi)));
}
#endif

#endif
