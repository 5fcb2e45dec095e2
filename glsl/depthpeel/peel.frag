#version 430
// Depth peeling, peel pass (one per layer): all leaves are rasterized again. At a pixel whose
// layer starts at tFront (PeelDepth.front), fragments nearer than tFront were crossed in
// earlier layers; those within the group tolerance of tFront (lib/fragment_record.glsl) form
// this layer's group and are appended to the group record, so coincident faces (A - A, A u A)
// are crossed together as in the fragment-list walk; the nearest of the fragments behind the
// group is the next layer's front (atomicMin into PeelDepth.next).
// Only fragments behind the group survive: the host's samples-passed query counts them, and
// zero means this layer was the last. (Stores and atomics before a discard take effect.)
// A group with more fragments than its record holds (PEEL_GROUP_CAPACITY) is still counted in
// full: the host then grows the records and repeats the frame, so no group is ever split.
// Reads defines: PEEL_GROUP_CAPACITY (depthpeel/peel_state.glsl).
// Uniforms: leafIndex, flipWinding, viewportWidth.

#include "depthpeel/peel_state.glsl"
#include "lib/camera.glsl"
#include "lib/fragment_record.glsl"

in vec3 vWorld;
in vec3 vNormal;

uniform uint leafIndex;
uniform bool flipWinding;
uniform uint viewportWidth;

void main() {
    uint pixel = uint(gl_FragCoord.y) * viewportWidth + uint(gl_FragCoord.x);
    uint frontKey = peelDepths[pixel].front;
    if (frontKey == PEEL_NONE) discard;  // no layer left: the ray ended or terminated early
    float t = cameraRayParameter(vWorld);
    if (fragmentAtRayOrigin(t)) discard;
    uint key = peelDepthKey(t);
    if (key < frontKey) discard;  // crossed in an earlier layer
    float tFront = uintBitsToFloat(frontKey);
    if (t - tFront <= groupTolerance(tFront)) {
        uint slot = atomicAdd(peelGroups[pixel].count, 1u);
        if (slot < uint(PEEL_GROUP_CAPACITY)) {
            bool back = gl_FrontFacing == flipWinding;
            peelGroups[pixel].t[slot] = t;
            peelGroups[pixel].meta[slot] = packFragmentMeta(leafIndex, back);
            peelGroups[pixel].normal[slot] = packNormal(vNormal);
        }
        discard;
    }
    atomicMin(peelDepths[pixel].next, key);
}
