#version 430
// Per-work-group partial sums for NCC over Omega (thesis 5.3, Eq. 5.4), GPU parallel reduction.
// With a = I - mean_i, b = J - mean_j and Omega's weight w (omega[], 1 but on the rim, 0 off
// Omega; docs/drr.md), each work group writes
//   ncc_partials[group * NCC_SUM_COUNT + (0..5)] = (sum w, sum w a, sum w b, sum w a^2, sum w b^2, sum w a b)
// of the pixels it covers (grid-stride loop); the host adds the rows in float64. Run with
// mean_i = mean_j = 0 for sum w and the means, then with the means for the centred sums
// (two passes: no cancellation in float32).
// Uniforms: pixel_count, mean_i, mean_j. Bindings: those of drr/ncc.glsl, BINDING_NCC_PARTIALS.
// Defines: NCC_GROUP_SIZE, NCC_SUM_COUNT.
layout(local_size_x = NCC_GROUP_SIZE) in;

#include "drr/ncc.glsl"

uniform float mean_i;
uniform float mean_j;

layout(std430, binding = BINDING_NCC_PARTIALS) writeonly buffer NccPartials { float ncc_partials[]; };

shared float ncc_scratch[NCC_SUM_COUNT][NCC_GROUP_SIZE];

void main()
{
    // this invocation's sums over pixels p = global id + m * (invocations in the dispatch)
    float sums[NCC_SUM_COUNT] = float[NCC_SUM_COUNT](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    uint stride = gl_NumWorkGroups.x * uint(NCC_GROUP_SIZE);
    for (uint p = gl_GlobalInvocationID.x; p < uint(pixel_count); p += stride) {
        float w = omega[p];
        float a = drr[p] - mean_i;
        float b = target[p] - mean_j;
        sums[0] += w;
        sums[1] += w * a;
        sums[2] += w * b;
        sums[3] += w * a * a;
        sums[4] += w * b * b;
        sums[5] += w * a * b;
    }

    // tree sum over the work group (NCC_GROUP_SIZE is a power of two)
    uint lid = gl_LocalInvocationIndex;
    for (int c = 0; c < NCC_SUM_COUNT; ++c) {
        ncc_scratch[c][lid] = sums[c];
    }
    memoryBarrierShared();
    barrier();
    for (uint half_size = uint(NCC_GROUP_SIZE) / 2u; half_size > 0u; half_size /= 2u) {
        if (lid < half_size) {
            for (int c = 0; c < NCC_SUM_COUNT; ++c) {
                ncc_scratch[c][lid] += ncc_scratch[c][lid + half_size];
            }
        }
        memoryBarrierShared();
        barrier();
    }
    if (lid == 0u) {
        for (int c = 0; c < NCC_SUM_COUNT; ++c) {
            ncc_partials[gl_WorkGroupID.x * uint(NCC_SUM_COUNT) + uint(c)] = ncc_scratch[c][0];
        }
    }
}
