// Value and gradient of texture(sampler3D, vec3) together, for the tangent kernels of glvol.ad
// (glvol/ad/tangent.py): vec4(d value / d p_tex (x, y, z), value) of a single-channel (R) volume,
// the gradient in value units per texture-coordinate unit. The tangent kernel calls one of them,
// chosen by TangentOptions.volume_gradient, in place of the primal's texture() call.
// Reads: no uniforms, bindings or defines; uses glsl/ad/volume_gradient.glsl (included before it).
// Assumes LINEAR filtering and CLAMP_TO_EDGE.
#ifndef GLVOL_AD_VALUE_GRADIENT_GLSL
#define GLVOL_AD_VALUE_GRADIENT_GLSL

// "trilinear": the trilinear interpolant and its exact derivative from the same 8 texels (the
// value is the interpolant with float weights, as texture() computes it on llvmpipe; clamped
// outside the texel centres like CLAMP_TO_EDGE, where the gradient is 0).
vec4 ad_value_gradient_trilinear(sampler3D volume, vec3 p_tex)
{
    ivec3 size = textureSize(volume, 0);
    vec3 p_voxel = p_tex * vec3(size) - 0.5;
    vec3 cell = floor(p_voxel);
    vec3 f = p_voxel - cell;
    ivec3 i0 = clamp(ivec3(cell), ivec3(0), size - 1);
    ivec3 i1 = clamp(ivec3(cell) + 1, ivec3(0), size - 1);
    float c000 = texelFetch(volume, ivec3(i0.x, i0.y, i0.z), 0).r;
    float c100 = texelFetch(volume, ivec3(i1.x, i0.y, i0.z), 0).r;
    float c010 = texelFetch(volume, ivec3(i0.x, i1.y, i0.z), 0).r;
    float c110 = texelFetch(volume, ivec3(i1.x, i1.y, i0.z), 0).r;
    float c001 = texelFetch(volume, ivec3(i0.x, i0.y, i1.z), 0).r;
    float c101 = texelFetch(volume, ivec3(i1.x, i0.y, i1.z), 0).r;
    float c011 = texelFetch(volume, ivec3(i0.x, i1.y, i1.z), 0).r;
    float c111 = texelFetch(volume, ivec3(i1.x, i1.y, i1.z), 0).r;
    // along x first, then y, then z; each derivative is the difference of the lower-order lerps
    float x00 = mix(c000, c100, f.x);
    float x10 = mix(c010, c110, f.x);
    float x01 = mix(c001, c101, f.x);
    float x11 = mix(c011, c111, f.x);
    float y0 = mix(x00, x10, f.y);
    float y1 = mix(x01, x11, f.y);
    float gx = mix(mix(c100 - c000, c110 - c010, f.y), mix(c101 - c001, c111 - c011, f.y), f.z);
    float gy = mix(x10 - x00, x11 - x01, f.z);
    float gz = y1 - y0;
    return vec4(vec3(gx, gy, gz) * vec3(size), mix(y0, y1, f.z));
}

// "gather": the same value and exact derivative as "trilinear" from 2 textureGather calls (each the
// 2 x 2 texels of one slice) of a 2D-array copy of the volume (layer k = slice z = k, NEAREST,
// CLAMP_TO_EDGE; bound by the host as ad_layers_<sampler>), instead of 8 texel fetches. Each gather
// is taken at the middle of the cell's four texel centres, so the footprint is the cell whatever
// the rounding; gather order (GL 4.3, 8.9.4): x = (i0, j1), y = (i1, j1), z = (i1, j0), w = (i0, j0).
vec4 ad_value_gradient_gather(sampler2DArray layers, vec3 p_tex)
{
    vec3 size = vec3(textureSize(layers, 0));
    vec3 p_voxel = p_tex * size - 0.5;
    vec3 cell = floor(p_voxel);
    vec3 f = p_voxel - cell;
    vec2 centre = (cell.xy + 1.0) / size.xy;
    vec4 lo = textureGather(layers, vec3(centre, clamp(cell.z, 0.0, size.z - 1.0)));
    vec4 hi = textureGather(layers, vec3(centre, clamp(cell.z + 1.0, 0.0, size.z - 1.0)));
    float x00 = mix(lo.w, lo.z, f.x);
    float x10 = mix(lo.x, lo.y, f.x);
    float x01 = mix(hi.w, hi.z, f.x);
    float x11 = mix(hi.x, hi.y, f.x);
    float y0 = mix(x00, x10, f.y);
    float y1 = mix(x01, x11, f.y);
    float gx = mix(mix(lo.z - lo.w, lo.y - lo.x, f.y), mix(hi.z - hi.w, hi.y - hi.x, f.y), f.z);
    float gy = mix(x10 - x00, x11 - x01, f.z);
    float gz = y1 - y0;
    return vec4(vec3(gx, gy, gz) * size, mix(y0, y1, f.z));
}

// "precomputed": one RGBA fetch of a texture with RGB = the gradient of the volume
// (glvol.ad.volume_gradient) and A = the volume itself (glvol.ad.value_gradient), both under the
// same trilinear filter: A is texture(volume, p).r, RGB the "precomputed" adjoint's gradient.
vec4 ad_value_gradient_precomputed(sampler3D value_gradient, vec3 p_tex)
{
    return texture(value_gradient, p_tex);
}

// "central": the filtered value and central differences one voxel apart (7 fetches).
vec4 ad_value_gradient_central(sampler3D volume, vec3 p_tex)
{
    return vec4(ad_volume_gradient_central(volume, p_tex), texture(volume, p_tex).r);
}

#endif
