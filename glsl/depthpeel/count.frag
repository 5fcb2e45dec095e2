#version 430
// Depth peeling, count pass (once per frame, before the layers): every fragment of every leaf
// adds +1 (back-facing, exiting) or -1 (front-facing, entering) to its pixel's inside counter
// of that leaf, so the counters start at (#back - #front) over the whole ray, the inside state
// at t = 0 (lib/csg.glsl; the fragment-list kernel derives the same from its whole list), and
// a camera inside an object needs no special case. The same pass peels the first layer: the
// nearest fragment's depth key goes to PeelDepth.front by atomicMin.
// Uniforms: leafIndex, flipWinding (the leaf transform mirrors), viewportWidth.

#include "depthpeel/peel_state.glsl"
#include "lib/camera.glsl"
#include "lib/fragment_record.glsl"

in vec3 vWorld;

uniform uint leafIndex;
uniform bool flipWinding;
uniform uint viewportWidth;

void main() {
    float t = cameraRayParameter(vWorld);
    if (fragmentAtRayOrigin(t)) discard;  // on the eye (plane) or behind an orthographic camera's eye plane
    bool back = gl_FrontFacing == flipWinding;
    uint pixel = uint(gl_FragCoord.y) * viewportWidth + uint(gl_FragCoord.x);
    atomicAdd(peelRays[pixel].inside[leafIndex], back ? 1 : -1);
    atomicMin(peelDepths[pixel].front, peelDepthKey(t));
}
