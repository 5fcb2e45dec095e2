#version 430
// Dual depth peeling, peel pass (one per pass, two layers each): all leaves are rasterized
// again. At a pixel, the unpeeled fragments are those with DualDepth.front <= key <= back;
// fragments outside were peeled by earlier passes. Of the unpeeled ones:
//   - those within the group tolerance of tFront (lib/fragment_record.glsl) form this pass's
//     front group (PeelGroup), exactly as in depthpeel/peel.frag;
//   - else those within the group tolerance below tBack form this pass's back chunk, pushed on
//     the pixel's back stack (DualBack): a chunk is only storage, it is regrouped front to back
//     by the layer kernel, so its tolerance decides how many passes it takes, never the image;
//   - the rest lie between: the nearest and farthest of them are the next pass's front and back
//     (atomicMin / atomicMax), and only they survive, so the host's samples-passed query counts
//     them and zero means this pass was the last.
// A front group or back stack with more fragments than its record holds is counted in full; the
// host grows the records and repeats the frame.
// Reads defines: PEEL_GROUP_CAPACITY, DUAL_BACK_CAPACITY (depthpeel/dual_state.glsl).
// Uniforms: leafIndex, flipWinding, viewportWidth.

#include "depthpeel/dual_state.glsl"
#include "lib/camera.glsl"
#include "lib/fragment_record.glsl"

in vec3 vWorld;
in vec3 vNormal;

uniform uint leafIndex;
uniform bool flipWinding;
uniform uint viewportWidth;

void main() {
    uint pixel = uint(gl_FragCoord.y) * viewportWidth + uint(gl_FragCoord.x);
    uint frontKey = dualDepths[pixel].front;
    if (frontKey == PEEL_NONE) discard;  // nothing left: the ray ended, terminated or was walked
    float t = cameraRayParameter(vWorld);
    if (fragmentAtRayOrigin(t)) discard;
    uint key = peelDepthKey(t);
    uint backKey = dualDepths[pixel].back;
    if (key < frontKey || key > backKey) discard;  // peeled by an earlier pass
    float tFront = uintBitsToFloat(frontKey);
    float tBack = uintBitsToFloat(backKey);
    bool back = gl_FrontFacing == flipWinding;
    if (t - tFront <= groupTolerance(tFront)) {
        uint slot = atomicAdd(peelGroups[pixel].count, 1u);
        if (slot < uint(PEEL_GROUP_CAPACITY)) {
            peelGroups[pixel].t[slot] = t;
            peelGroups[pixel].meta[slot] = packFragmentMeta(leafIndex, back);
            peelGroups[pixel].normal[slot] = packNormal(vNormal);
        }
        discard;
    }
    if (tBack - t <= groupTolerance(tBack)) {
        uint slot = atomicAdd(dualBacks[pixel].count, 1u);
        if (slot < uint(DUAL_BACK_CAPACITY)) {
            dualBacks[pixel].t[slot] = t;
            dualBacks[pixel].meta[slot] = packFragmentMeta(leafIndex, back);
            dualBacks[pixel].normal[slot] = packNormal(vNormal);
        }
        discard;
    }
    atomicMin(dualDepths[pixel].nextFront, key);
    atomicMax(dualDepths[pixel].nextBack, key);
}
