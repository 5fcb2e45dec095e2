// One ray-boundary fragment, independent of where it is stored (the fragment-list pool or the
// depth-peeling group record), the tolerance that groups coincident fragments and the rule for
// fragments at the ray origin (thesis 3.2.2; docs/rendering-model.md, "Segments and the active set").
//
// Reads defines: GROUP_EPSILON_ABS (world mm, default 1e-4), GROUP_EPSILON_REL (default 1e-6).
//
// Packed fields:
//   meta    uint   bits 0-15 leaf index, bit 31 set for a back-facing (exiting) fragment
//   normal  uint   outward world normal, octahedral, 2 x snorm16 (packSnorm2x16)
#ifndef GLVOL_FRAGMENT_RECORD_GLSL
#define GLVOL_FRAGMENT_RECORD_GLSL

#ifndef GROUP_EPSILON_ABS
#define GROUP_EPSILON_ABS 1e-4
#endif
#ifndef GROUP_EPSILON_REL
#define GROUP_EPSILON_REL 1e-6
#endif

const uint FRAGMENT_BACK_BIT = 0x80000000u;

uint packFragmentMeta(uint leaf, bool back) {
    return (leaf & 0xFFFFu) | (back ? FRAGMENT_BACK_BIT : 0u);
}

uint fragmentLeaf(uint meta) { return meta & 0xFFFFu; }

bool fragmentIsBack(uint meta) { return (meta & FRAGMENT_BACK_BIT) != 0u; }

// Octahedral normal encoding: the unit sphere folded onto [-1, 1]^2.
vec2 octWrap(vec2 v) {
    return (1.0 - abs(v.yx)) * vec2(v.x >= 0.0 ? 1.0 : -1.0, v.y >= 0.0 ? 1.0 : -1.0);
}

uint packNormal(vec3 n) {
    n /= max(abs(n.x) + abs(n.y) + abs(n.z), 1e-20);
    vec2 e = n.z >= 0.0 ? n.xy : octWrap(n.xy);
    return packSnorm2x16(e);
}

vec3 unpackNormal(uint encoded) {
    vec2 e = unpackSnorm2x16(encoded);
    vec3 n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    if (n.z < 0.0) n.xy = octWrap(n.xy);
    return normalize(n);
}

// Fragments at t belong to the group that starts at tGroup (its first fragment) when
// t - tGroup <= tolerance, with tolerance = GROUP_EPSILON_ABS + GROUP_EPSILON_REL |tGroup|:
// coincident faces of different leaves (A - A, A u A) are crossed together, however many. The
// tolerance is anchored at the group's first fragment, not chained from fragment to fragment,
// so a group spans at most one tolerance. Both renderers classify with this one expression.
float groupTolerance(float tGroup) {
    return GROUP_EPSILON_ABS + GROUP_EPSILON_REL * abs(tGroup);
}

// A fragment within the group tolerance of the ray origin (t <= GROUP_EPSILON_ABS) is no
// fragment: the eye (or the orthographic eye plane) lies on that boundary, where the rasterizer
// sees the face edge-on and may or may not produce it. Such fragments are neither counted in the
// inside state nor drawn, so the ray starts on the side its direction points to.
bool fragmentAtRayOrigin(float t) {
    return t <= groupTolerance(0.0);
}

#endif
