#version 430
// Falloff around features (thesis 4.3.1), pass 2 of 2: the nearest feature pixel within the
// window (pass 1's row candidates of the rows within falloffReach) spreads its priority p as
// p * max(0, 1 - d / falloffRadius) to an object pixel at distance d, unless the pixel's own line
// priority is higher. Background stays -1.
// Images: IMAGE_UNIT_ADAPTIVE_MASK (r32f line priority), IMAGE_UNIT_ADAPTIVE_SEEDS (rg32f row
// candidates), IMAGE_UNIT_ADAPTIVE_TARGET (r32f feature priority p_feat).
// Uniforms: falloffRadius (pixels; 0 = no falloff), falloffReach (floor of it).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/feature_code.glsl"

layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_MASK) readonly uniform image2D linePriorityImage;
layout(rg32f, binding = IMAGE_UNIT_ADAPTIVE_SEEDS) readonly uniform image2D rowNearest;
layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_TARGET) writeonly uniform image2D featurePriority;

uniform float falloffRadius;
uniform int falloffReach;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    ivec2 size = imageSize(featurePriority);
    if (any(greaterThanEqual(p, size))) return;
    float own = imageLoad(linePriorityImage, p).r;
    int best = NO_FEATURE;
    float bestPriority = 0.0;
    for (int dy = -falloffReach; dy <= falloffReach; ++dy) {
        int y = clamp(p.y + dy, 0, size.y - 1);
        vec2 row = imageLoad(rowNearest, ivec2(p.x, y)).xy;
        int d2 = min(int(row.x), NO_FEATURE - 1) + (y - p.y) * (y - p.y);
        if (row.y > 0.0 && nearerFeature(d2, row.y, best, bestPriority)) {
            best = d2;
            bestPriority = row.y;
        }
    }
    float spread = 0.0;
    if (best != NO_FEATURE && falloffRadius > 0.0) {
        spread = bestPriority * max(0.0, 1.0 - sqrt(float(best)) / falloffRadius);
    }
    imageStore(featurePriority, p, vec4(own < 0.0 ? -1.0 : max(own, spread)));
}
