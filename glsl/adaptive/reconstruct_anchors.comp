#version 430
// Diamond-square reconstruction (thesis 4.3.4), pass 1 of 2: the anchor of every pixel
// (glsl/adaptive/reconstruct_anchor.glsl). A traced pixel's anchor is its colour; an untraced one of
// pattern level m >= 1 is the mean of its four parents (the corners of the square or diamond it
// is the centre of), when none of them is missing and one is known. Computed once here, each
// anchor is read by every cell that has it as a corner (pass 2, reconstruct.comp).
//
// Images: IMAGE_UNIT_ADAPTIVE_SOURCE (rgba32f traced colours), IMAGE_UNIT_ADAPTIVE_MASK (r32f ray
// state: 1 traced, 0 not traced, -1 background), IMAGE_UNIT_ADAPTIVE_ANCHORS (rgba32f anchor
// value), IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE (r32i packed states).
// Defines: COARSE_SPACING (pattern.glsl).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/pattern.glsl"
#include "adaptive/reconstruct_anchor.glsl"

layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_SOURCE) readonly uniform image2D tracedColor;
layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_MASK) readonly uniform image2D rayState;
layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_ANCHORS) writeonly uniform image2D anchorColor;
layout(r32i, binding = IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE) writeonly uniform iimage2D anchorStates;

ivec2 size;

bool insideImage(ivec2 q) { return all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, size)); }

// A traced pixel, background, outside the image, or not traced.
int tracedValue(ivec2 q, bool allowOutside, out vec4 value) {
    value = vec4(0.0);
    if (!insideImage(q)) return allowOutside ? ABSENT : MISSING;
    float state = imageLoad(rayState, q).r;
    if (state < -0.5) return ABSENT;
    if (state > 0.5) {
        value = imageLoad(tracedColor, q);
        return KNOWN;
    }
    return MISSING;
}

// The mean of the known parents of the level-m pixel q, unless one of them is missing.
int parentMean(ivec2 q, int m, bool allowOutside, out vec4 value) {
    value = vec4(0.0);
    int h = parentOffset(m);
    ivec2 offsets[4];
    if (m % 2 == 1) {  // a square centre: the square's corners
        offsets = ivec2[4](ivec2(-h, -h), ivec2(h, -h), ivec2(-h, h), ivec2(h, h));
    } else {           // a diamond centre: the diamond's corners
        offsets = ivec2[4](ivec2(-h, 0), ivec2(h, 0), ivec2(0, -h), ivec2(0, h));
    }
    vec4 sum = vec4(0.0);
    int present = 0;
    for (int j = 0; j < 4; ++j) {
        vec4 v;
        int s = tracedValue(q + offsets[j], allowOutside, v);
        if (s == MISSING) return MISSING;
        if (s == KNOWN) {
            sum += v;
            present += 1;
        }
    }
    if (present == 0) return MISSING;
    value = sum / float(present);
    return KNOWN;
}

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    size = imageSize(rayState);
    if (!insideImage(p)) return;
    float state = imageLoad(rayState, p).r;
    vec4 value = vec4(0.0);
    int code;
    if (state < -0.5) {
        code = packAnchor(ABSENT, ABSENT) | ANCHOR_BACKGROUND;
    } else if (state > 0.5) {
        value = imageLoad(tracedColor, p);
        code = packAnchor(KNOWN, KNOWN) | ANCHOR_TRACED;
    } else {
        int m = patternLevel(p);
        if (m == 0) {
            code = packAnchor(MISSING, MISSING);
        } else {
            // No parent outside the image in the first try means the same parents in the second.
            int inside = parentMean(p, m, false, value);
            int outside = inside == KNOWN ? KNOWN : parentMean(p, m, true, value);
            code = packAnchor(inside, outside);
        }
    }
    imageStore(anchorColor, p, value);
    imageStore(anchorStates, p, ivec4(code, 0, 0, 0));
}
