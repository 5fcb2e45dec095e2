#version 430
// Falloff around features (thesis 4.3.1), pass 1 of 2: decode the feature buffer and, per pixel,
// the nearest feature pixel of its own row within falloffReach pixels (the nearer, or as near and
// of higher priority). With pass 2 over the columns this is the exact nearest feature within a
// (2 reach + 1)^2 window: in each row the nearest column is the row's best candidate.
// Images: IMAGE_UNIT_ADAPTIVE_SOURCE (rgba8 feature buffer), IMAGE_UNIT_ADAPTIVE_MASK (r32f line
// priority, written), IMAGE_UNIT_ADAPTIVE_SEEDS (rg32f per pixel: squared column distance, priority).
// Uniforms: falloffReach (pixels).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/feature_code.glsl"

layout(rgba8, binding = IMAGE_UNIT_ADAPTIVE_SOURCE) readonly uniform image2D featureColor;
layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_MASK) writeonly uniform image2D linePriorityImage;
layout(rg32f, binding = IMAGE_UNIT_ADAPTIVE_SEEDS) writeonly uniform image2D rowNearest;

uniform int falloffReach;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    ivec2 size = imageSize(featureColor);
    if (any(greaterThanEqual(p, size))) return;
    imageStore(linePriorityImage, p, vec4(linePriority(imageLoad(featureColor, p).rgb)));
    int best = NO_FEATURE;
    float bestPriority = 0.0;
    for (int dx = -falloffReach; dx <= falloffReach; ++dx) {
        // Clamped to the edge: the edge pixel is a candidate at its own distance (no branch per lane).
        int x = clamp(p.x + dx, 0, size.x - 1);
        float priority = linePriority(imageLoad(featureColor, ivec2(x, p.y)).rgb);
        int d2 = (x - p.x) * (x - p.x);
        if (priority > 0.0 && nearerFeature(d2, priority, best, bestPriority)) {
            best = d2;
            bestPriority = priority;
        }
    }
    imageStore(rowNearest, p, vec4(float(best), bestPriority, 0.0, 0.0));
}
