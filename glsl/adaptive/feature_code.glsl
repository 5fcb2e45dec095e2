// Feature buffer colours (thesis 4.3.1): red = background (-1), white = featureless object (0),
// grey to black = a feature with priority 1 - luminance (black = 1, a primary feature).
#ifndef GLVOL_ADAPTIVE_FEATURE_CODE_GLSL
#define GLVOL_ADAPTIVE_FEATURE_CODE_GLSL

float linePriority(vec3 c) {
    bool background = c.r > 0.5 && c.g < 0.5 && c.b < 0.5;
    return background ? -1.0 : 1.0 - (c.r + c.g + c.b) / 3.0;
}

// A nearer feature, or as near and of higher priority: the one whose priority spreads (ties do
// not depend on the order of the candidates).
bool nearerFeature(int distance2, float priority, int bestDistance2, float bestPriority) {
    return distance2 < bestDistance2 || (distance2 == bestDistance2 && priority > bestPriority);
}

const int NO_FEATURE = 0x3fffffff;  // squared distance of "no feature within reach"

#endif
