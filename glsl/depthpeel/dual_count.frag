#version 430
// Dual depth peeling, count pass (once per frame): as depthpeel/count.frag, every fragment adds
// +1 (back-facing) or -1 (front-facing) to its pixel's inside counter of its leaf, the inside
// state at t = 0; and the same pass peels both ends of the first pass: the nearest fragment's
// depth key by atomicMin (DualDepth.front) and the farthest one's by atomicMax (DualDepth.back),
// the min/max blending of (-depth, depth) of Bavoil & Myers, on exact float keys.
// Uniforms: leafIndex, flipWinding, viewportWidth.

#include "depthpeel/dual_state.glsl"
#include "lib/camera.glsl"
#include "lib/fragment_record.glsl"

in vec3 vWorld;

uniform uint leafIndex;
uniform bool flipWinding;
uniform uint viewportWidth;

void main() {
    float t = cameraRayParameter(vWorld);
    if (fragmentAtRayOrigin(t)) discard;
    bool back = gl_FrontFacing == flipWinding;
    uint pixel = uint(gl_FragCoord.y) * viewportWidth + uint(gl_FragCoord.x);
    atomicAdd(peelRays[pixel].inside[leafIndex], back ? 1 : -1);
    uint key = peelDepthKey(t);
    atomicMin(dualDepths[pixel].front, key);
    atomicMax(dualDepths[pixel].back, key);
}
