// Empty-space skipping for the path-safety rays (the fast method; beyond the thesis): where a field
// reads exactly 0, a ray may jump over its samples without changing any sum (adding 0.0 to a float
// sum leaves it unchanged to the bit), so the result equals Algorithm 4's.
//
// Each field f (b, o) has a *free radius* texture R32F on f's own grid (glvol.access.empty): at voxel
// centre v, R(v) = d(v) - diag, d(v) the world distance (mm) from v to the nearest voxel centre where
// f != 0 and diag the voxel diagonal. A trilinear read of f at q touches only voxel centres within
// diag of q, so f(q) = 0 wherever |q - v| < R(v). At a sample p the radius is taken at the nearest
// voxel centre v of p (clamped into the grid) less |p - v|, bounded by ||p - v||_voxel times the
// grid's largest axis length (free_voxel_mm: the largest singular value of world_from_voxel).
//
// Uniforms: blocking_free, occupancy_free (sampler3D; read with texelFetch, so filtering does not
// matter), blocking_free_voxel_mm, occupancy_free_voxel_mm. No bindings. Defines: ACCESS_SKIP_EMPTY
// (default 0: the header declares nothing).
#ifndef GLVOL_ACCESS_SKIP_GLSL
#define GLVOL_ACCESS_SKIP_GLSL

#include "access/fields.glsl"

#ifndef ACCESS_SKIP_EMPTY
#define ACCESS_SKIP_EMPTY 0
#endif

#if ACCESS_SKIP_EMPTY
layout(binding = UNIT_ACCESS_BLOCKING_FREE) uniform sampler3D blocking_free;
layout(binding = UNIT_ACCESS_OCCUPANCY_FREE) uniform sampler3D occupancy_free;
uniform float blocking_free_voxel_mm;
uniform float occupancy_free_voxel_mm;

// The radius (mm) around the point at s on a line within which the field of ``free_field`` reads 0
// (<= 0: none known)
float free_radius(sampler3D free_field, float voxel_mm, FieldLine line, float s)
{
    vec3 p = line.o_voxel + s * line.w_voxel;
    vec3 v = clamp(floor(p + 0.5), vec3(0.0), vec3(textureSize(free_field, 0) - 1));
    return texelFetch(free_field, ivec3(v), 0).r - voxel_mm * length(p - v);
}

// How many samples of spacing l from the one at s on read 0 for certain (0: the sample must be read)
int zero_samples(sampler3D free_field, float voxel_mm, FieldLine line, float s, float l)
{
    float r = free_radius(free_field, voxel_mm, line, s);
    // the samples s + j l, j = 0 ... J - 1, lie within r when (J - 1) l < r
    return r > 0.0 ? max(1, int(ceil(r / l))) : 0;
}
#endif

#endif
