#version 430
// Diamond-square reconstruction (thesis 4.3.4), the fallback: a pixel that no complete cell covers
// and no traced pixel within COARSE_SPACING (pass 2 marked it) takes the colour of its nearest
// traced pixel; with no traced pixel at all, 0. Run only when pass 2 counted such pixels.
//
// Images: IMAGE_UNIT_ADAPTIVE_ANCHORS (rgba32f; a traced pixel's anchor is its colour),
// IMAGE_UNIT_ADAPTIVE_SEEDS (rg32i nearest traced pixel, jump flooding), IMAGE_UNIT_ADAPTIVE_UNRESOLVED
// (r32f), IMAGE_UNIT_ADAPTIVE_TARGET (rgba32f output, written where unresolved).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/jump_flood.glsl"

layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_ANCHORS) readonly uniform image2D anchorColor;
layout(rg32i, binding = IMAGE_UNIT_ADAPTIVE_SEEDS) readonly uniform iimage2D nearestTraced;
layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_UNRESOLVED) readonly uniform image2D unresolved;
layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_TARGET) writeonly uniform image2D reconstructed;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(p, imageSize(unresolved))) || imageLoad(unresolved, p).r < 0.5) return;
    ivec2 seed = imageLoad(nearestTraced, p).xy;
    imageStore(reconstructed, p, hasSeed(seed) ? imageLoad(anchorColor, seed) : vec4(0.0));
}
