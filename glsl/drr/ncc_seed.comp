#version 430
// Adjoint seeds of the DRR kernel for one view: dE/dI_p and dE/dw_p of E = D(NCC(I, J)) over
// Omega with its weights w_p (thesis 5.3, Eq. 5.4 weighted: every sum over Omega counts pixel
// p w_p times; docs/drr.md), in closed form given the sums of drr/ncc_sums.comp:
//   d NCC / d I_p = w_p ((J_p - mean_j) / sqrt(S_II S_JJ) - NCC (I_p - mean_i) / S_II)
//   d NCC / d w_p = a b / sqrt(S_II S_JJ) - NCC (a^2 / S_II + b^2 / S_JJ) / 2,  a = I_p - mean_i, b = J_p - mean_j
// (the means move with w_p too, but the weighted sums of a and b are 0), 0 off Omega, so with
// D = 1 - NCC (log target) or NCC + 1 (raw target) and sign = dD/dNCC (host):
//   seeds[p] = d_drr[p] = w_p (coef_j b + coef_i a)
//   seeds[weight_seed_offset + p] = d_omega[p] = w_p > 0 ? coef_j a b + (coef_i a^2 + coef_jj b^2) / 2 : 0
// with coef_j = sign / sqrt(S_II S_JJ), coef_i = -sign NCC / S_II, coef_jj = -sign NCC / S_JJ.
// The host binds the two halves of the buffer to the adjoint's seeds d_drr and d_omega.
// Uniforms: pixel_count, mean_i, mean_j, coef_i, coef_j, coef_jj, weight_seed_offset (floats;
// a multiple of 64, the 256-byte alignment of a storage-buffer binding). Bindings: drr/ncc.glsl's
// and BINDING_DRR_SEED (seeds[], written). Defines: NCC_GROUP_SIZE.
layout(local_size_x = NCC_GROUP_SIZE) in;

#include "drr/ncc.glsl"

uniform float mean_i;
uniform float mean_j;
uniform float coef_i;
uniform float coef_j;
uniform float coef_jj;
uniform int weight_seed_offset;

layout(std430, binding = BINDING_DRR_SEED) writeonly buffer DrrSeed { float seeds[]; };

void main()
{
    uint p = gl_GlobalInvocationID.x;
    if (p >= uint(pixel_count)) return;
    float w = omega[p];
    float a = drr[p] - mean_i;
    float b = target[p] - mean_j;
    seeds[p] = w * (coef_j * b + coef_i * a);
    seeds[uint(weight_seed_offset) + p] = w > 0.0 ? coef_j * a * b + 0.5 * (coef_i * a * a + coef_jj * b * b) : 0.0;
}
