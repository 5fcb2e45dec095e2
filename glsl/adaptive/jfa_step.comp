#version 430
// Jump flooding, one step of length jumpStep: each pixel keeps the nearest of its own seed and
// the seeds of the eight pixels jumpStep away.
// Images: IMAGE_UNIT_ADAPTIVE_SEEDS (rg32i, read), IMAGE_UNIT_ADAPTIVE_TARGET (rg32i, written).
// Uniforms: jumpStep (pixels).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/jump_flood.glsl"

layout(rg32i, binding = IMAGE_UNIT_ADAPTIVE_SEEDS) readonly uniform iimage2D seedsIn;
layout(rg32i, binding = IMAGE_UNIT_ADAPTIVE_TARGET) writeonly uniform iimage2D seedsOut;

uniform int jumpStep;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    ivec2 size = imageSize(seedsIn);
    if (any(greaterThanEqual(p, size))) return;
    ivec2 best = imageLoad(seedsIn, p).xy;
    for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
            // A neighbour outside the image is clamped to the edge: that pixel's seed is a seed too,
            // so an extra candidate cannot make the answer worse, and no lane branches off.
            ivec2 q = clamp(p + jumpStep * ivec2(dx, dy), ivec2(0), size - 1);
            ivec2 candidate = imageLoad(seedsIn, q).xy;
            if (closerSeed(p, candidate, best)) best = candidate;
        }
    }
    imageStore(seedsOut, p, ivec4(best, 0, 0));
}
