#version 430
// dD/dx of one view from the tangent pass (docs/drr.md, "Tangent mode"): the generated tangent kernel
// of drr/drr.comp (glsl/generated/drr/drr_tangent_<mode>.comp) wrote I_p, w_p and, per pose
// parameter x_k (t_x, t_y, t_z, phi, theta, psi), dI_p/dx_k and dw_p/dx_k; with the sums of
// drr/ncc_sums.comp known, the chain rule through the weighted NCC (thesis 5.3, Eq. 5.4) is a sum
// over the pixels,
//   dD/dx_k = sum_p (dD/dI_p dI_p/dx_k + dD/dw_p dw_p/dx_k),
// with the closed-form seeds of drr/ncc_seed.comp (a = I_p - mean_i, b = J_p - mean_j):
//   dD/dI_p = w_p (coef_j b + coef_i a),  dD/dw_p = w_p > 0 ? coef_j a b + (coef_i a^2 + coef_jj b^2) / 2 : 0.
// Each work group writes ncc_partials[group * DRR_DIRECTIONS + k] (grid-stride loop, shared-memory
// tree sum); the host adds the rows in float64.
// Uniforms: pixel_count, mean_i, mean_j, coef_i, coef_j, coef_jj, weight_tangent_offset (index of
// dw_0/dx_0 in tangents[]; a multiple of 64 floats, the 256-byte binding alignment).
// Bindings: those of drr/ncc.glsl, BINDING_DRR_SEED (tangents[]: dI_p/dx_k at p * DRR_DIRECTIONS + k,
// then dw_p/dx_k from weight_tangent_offset), BINDING_NCC_PARTIALS (written).
// Defines: NCC_GROUP_SIZE (a power of two).
layout(local_size_x = NCC_GROUP_SIZE) in;

#include "drr/ncc.glsl"

const int DRR_DIRECTIONS = 6;  // the pose parameters, in the tangent kernel's direction order

uniform float mean_i;
uniform float mean_j;
uniform float coef_i;
uniform float coef_j;
uniform float coef_jj;
uniform int weight_tangent_offset;

layout(std430, binding = BINDING_DRR_SEED) readonly buffer DrrTangents { float tangents[]; };
layout(std430, binding = BINDING_NCC_PARTIALS) writeonly buffer NccPartials { float ncc_partials[]; };

shared float tangent_scratch[DRR_DIRECTIONS][NCC_GROUP_SIZE];

void main()
{
    float sums[DRR_DIRECTIONS] = float[DRR_DIRECTIONS](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    uint stride = gl_NumWorkGroups.x * uint(NCC_GROUP_SIZE);
    for (uint p = gl_GlobalInvocationID.x; p < uint(pixel_count); p += stride) {
        float w = omega[p];
        if (w > 0.0) {
            float a = drr[p] - mean_i;
            float b = target[p] - mean_j;
            float d_image = w * (coef_j * b + coef_i * a);
            float d_weight = coef_j * a * b + 0.5 * (coef_i * a * a + coef_jj * b * b);
            uint row = p * uint(DRR_DIRECTIONS);
            uint weight_row = uint(weight_tangent_offset) + row;
            for (int k = 0; k < DRR_DIRECTIONS; ++k) {
                sums[k] += d_image * tangents[row + uint(k)] + d_weight * tangents[weight_row + uint(k)];
            }
        }
    }

    uint lid = gl_LocalInvocationIndex;
    for (int k = 0; k < DRR_DIRECTIONS; ++k) {
        tangent_scratch[k][lid] = sums[k];
    }
    memoryBarrierShared();
    barrier();
    for (uint half_size = uint(NCC_GROUP_SIZE) / 2u; half_size > 0u; half_size /= 2u) {
        if (lid < half_size) {
            for (int k = 0; k < DRR_DIRECTIONS; ++k) {
                tangent_scratch[k][lid] += tangent_scratch[k][lid + half_size];
            }
        }
        memoryBarrierShared();
        barrier();
    }
    if (lid == 0u) {
        for (int k = 0; k < DRR_DIRECTIONS; ++k) {
            ncc_partials[gl_WorkGroupID.x * uint(DRR_DIRECTIONS) + uint(k)] = tangent_scratch[k][0];
        }
    }
}
