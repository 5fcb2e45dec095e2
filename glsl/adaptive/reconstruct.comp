#version 430
// Diamond-square reconstruction (thesis 4.3.4), pass 2 of 2: the pixels no ray was traced for.
//
// Per untraced object pixel p of pattern level m, from the finest lattice k = m down to 0:
// take the cell of lattice k that contains p (a square, bilinear; or a diamond, bilinear in
// rotated coordinates; glsl/adaptive/pattern.glsl) and interpolate the anchors at its corners
// (pass 1, reconstruct_anchors.comp: traced colours, or missing anchors interpolated from the
// coarser level first). The first cell whose corners are all known gives p's value; every
// pixel does this on its own, so there is no dependency chain between levels.
//
// A complete cell of lattice k >= 2 has a corner of level k that is traced or background, or
// built from parents of which one has level k - 1 and is traced or background; all of them lie
// within COARSE_SPACING pixels of p. So the search starts at k = min(m, L + 1), L being the
// finest level of a traced or background pixel in the 3 x 3 coarse tiles around p (tileLevels,
// from the host): where only the coarsest level is traced, 2 lattices are tried instead of m + 1.
//
// Background pixels (no ray meets the scene) stay 0 and are left out of the weights, as are,
// in a second try, corners outside the image (the first try refuses them, so cells inside the
// image stay exact for affine images). A pixel with no complete cell takes the colour of its
// nearest traced pixel. When the coarsest level is traced (searchNearby), such pixels are few
// (thin structures next to the background) and the nearest one is searched here within
// COARSE_SPACING pixels; a pixel still without one is marked unresolved and counted, and the host
// runs jump flooding over the whole image for it (reconstruct_nearest.comp) only in the frames
// that need it.
//
// Images: IMAGE_UNIT_ADAPTIVE_ANCHORS (rgba32f), IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE (r32i),
// IMAGE_UNIT_ADAPTIVE_MASK (r32i per coarse tile: L), IMAGE_UNIT_ADAPTIVE_TARGET (rgba32f
// output), IMAGE_UNIT_ADAPTIVE_UNRESOLVED (r32f, 1 where no cell was complete). Buffer BINDING_ADAPTIVE_UNRESOLVED: uint count of those pixels.
// Uniforms: searchNearby (bool, the coarsest level is traced). Defines: COARSE_SPACING (pattern.glsl).

layout(local_size_x = ADAPTIVE_TILE, local_size_y = ADAPTIVE_TILE) in;

#include "adaptive/pattern.glsl"
#include "adaptive/reconstruct_anchor.glsl"

layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_ANCHORS) readonly uniform image2D anchorColor;
layout(r32i, binding = IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE) readonly uniform iimage2D anchorStates;
layout(r32i, binding = IMAGE_UNIT_ADAPTIVE_MASK) readonly uniform iimage2D tileLevels;
layout(rgba32f, binding = IMAGE_UNIT_ADAPTIVE_TARGET) writeonly uniform image2D reconstructed;
layout(r32f, binding = IMAGE_UNIT_ADAPTIVE_UNRESOLVED) writeonly uniform image2D unresolved;
layout(std430, binding = BINDING_ADAPTIVE_UNRESOLVED) buffer UnresolvedCount { uint unresolvedCount; };

uniform bool searchNearby;

ivec2 size;

bool insideImage(ivec2 q) { return all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, size)); }

int anchorValue(ivec2 q, bool allowOutside, out vec4 value) {
    value = vec4(0.0);
    if (!insideImage(q)) return allowOutside ? ABSENT : MISSING;
    int state = anchorState(imageLoad(anchorStates, q).r, allowOutside);
    if (state == KNOWN) value = imageLoad(anchorColor, q);
    return state;
}

bool interpolateCell(ivec2 p, int k, bool allowOutside, out vec4 color) {
    ivec2 corner[4];
    float weight[4];
    latticeCell(p, k, corner, weight);
    vec4 sum = vec4(0.0);
    float total = 0.0;
    color = vec4(0.0);
    for (int j = 0; j < 4; ++j) {
        if (weight[j] <= 0.0) continue;
        vec4 v;
        int s = anchorValue(corner[j], allowOutside, v);
        if (s == MISSING) return false;
        if (s == KNOWN) {
            sum += weight[j] * v;
            total += weight[j];
        }
    }
    if (total <= 0.0) return false;
    color = sum / total;
    return true;
}

// The nearest traced pixel within COARSE_SPACING (Euclidean; ties to the smaller (y, x), as in
// jump flooding): none farther can be nearer, since every pixel outside the window is farther.
bool nearestTracedNearby(ivec2 p, out vec4 color) {
    const int R = COARSE_SPACING;
    int best = R * R + 1;
    ivec2 found = ivec2(-1);
    for (int dy = -R; dy <= R; ++dy) {
        for (int dx = -R; dx <= R; ++dx) {
            ivec2 q = p + ivec2(dx, dy);
            int d2 = dx * dx + dy * dy;
            if (d2 < best && insideImage(q) && (imageLoad(anchorStates, q).r & ANCHOR_TRACED) != 0) {
                best = d2;      // scanning y, then x, upwards: the first of equal distances wins
                found = q;
            }
        }
    }
    color = found.x >= 0 ? imageLoad(anchorColor, found) : vec4(0.0);
    return found.x >= 0;
}

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    size = imageSize(anchorStates);
    if (!insideImage(p)) return;
    int own = imageLoad(anchorStates, p).r;
    vec4 color = vec4(0.0);
    bool resolved = (own & ANCHOR_BACKGROUND) != 0;
    if ((own & ANCHOR_TRACED) != 0) {
        color = imageLoad(anchorColor, p);
        resolved = true;
    }
    ivec2 tile = p >> coarseShift();
    ivec2 tiles = imageSize(tileLevels);
    int finest = 0;
    for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
            finest = max(finest, imageLoad(tileLevels, clamp(tile + ivec2(dx, dy), ivec2(0), tiles - 1)).r);
        }
    }
    int kStart = min(patternLevel(p), finest + 1);
    for (int attempt = 0; attempt < 2 && !resolved; ++attempt) {
        for (int k = kStart; k >= 0 && !resolved; --k) {
            resolved = interpolateCell(p, k, attempt == 1, color);
        }
    }
    if (!resolved && searchNearby) resolved = nearestTracedNearby(p, color);
    if (!resolved) atomicAdd(unresolvedCount, 1u);
    imageStore(reconstructed, p, resolved ? color : vec4(0.0));
    imageStore(unresolved, p, vec4(resolved ? 0.0 : 1.0));
}
