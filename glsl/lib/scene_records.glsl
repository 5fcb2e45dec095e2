// Per-leaf and per-light records uploaded once per scene (thesis 3.2, Fig. 3.1).
//
// Reads defines: BINDING_LEAVES, BINDING_LIGHTS, NUM_LEAVES, NUM_LIGHTS; the LEAF_* flags
//   (glvol.gl.layout.LEAF_FLAGS).
//
// LeafRecord, std430: glvol.gl.layout.LEAF_RECORD, packed by glvol/render/records.py
// (tests/test_records.py checks that the two layouts agree):
//   atlasFromWorld   mat4  world mm -> normalized volume-atlas texture coordinate
//   gradientToWorld  mat4  upper 3x3: transpose of the linear part of voxel_from_world
//   tfMap            vec4  u = clamp(w * x + y, 0, 1) maps the normalized voxel value w to
//                          the TF coordinate; z: TF table row (an integer);
//                          w: 1 / unit_distance (1/mm)
//   atlasTexel       vec4  xyz: one texel in atlas coordinates; w: world sampling step (mm)
//   material         vec4  rgb emitted colour, a: extinction sigma_t (1/mm)
//   surface          vec4  rgb surface colour, a: surface opacity
//   surfacePhong     vec4  k_a, k_d, k_s, shininess of the surface
//   volumePhong      vec4  k_a, k_d, k_s, shininess of gradient shading
//   atlasVoxelLo     vec4  xyz: atlas coordinate of the centre of voxel (0, 0, 0)
//   atlasVoxelHi     vec4  xyz: atlas coordinate of the centre of voxel (n - 1): gradient taps
//                          are clamped to [lo, hi] (clamp-to-edge, docs/rendering-model.md)
//   (material leaves: atlasFromWorld = object_from_world and atlasVoxelLo/Hi the bounding box
//    of the boundary mesh in the object frame, atlasTexel.xyz = 0: the box shadow rays test,
//    lib/lighting.glsl)
//   info             ivec4 x: flags (LEAF_VOLUME_SHADING, LEAF_SURFACE, LEAF_VOLUME, LEAF_EMISSION_ONLY),
//                          y: parent CSG node (-1: top level),
//                          z: root CSG node of its top-level item (-1: the leaf is the item),
//                          w: 1 + the volume leaf's separable AND group (0: none; lib/separable_tf.glsl)
// LightRecord, std140 uniform block (glvol.gl.layout.LIGHT_RECORD): vec4 position (w = 1) or
//   direction it shines along (w = 0); vec4 colour * intensity.
#ifndef GLVOL_SCENE_RECORDS_GLSL
#define GLVOL_SCENE_RECORDS_GLSL

#ifndef NUM_LIGHTS
#define NUM_LIGHTS 0
#endif

struct LeafRecord {
    mat4 atlasFromWorld;
    mat4 gradientToWorld;
    vec4 tfMap;
    vec4 atlasTexel;
    vec4 material;
    vec4 surface;
    vec4 surfacePhong;
    vec4 volumePhong;
    vec4 atlasVoxelLo;
    vec4 atlasVoxelHi;
    ivec4 info;
};

layout(std430, binding = BINDING_LEAVES) readonly buffer LeafRecords {
    LeafRecord leaves[NUM_LEAVES];
};

struct LightRecord {
    vec4 position;
    vec4 color;
};

#if NUM_LIGHTS > 0
// A uniform block, not a storage buffer: every invocation reads the same few records, and
// per-sample storage-buffer loads are gathers on SIMD CPU drivers.
layout(std140, binding = BINDING_LIGHTS) uniform LightRecords {
    LightRecord lights[NUM_LIGHTS];
};
#endif

#endif
