#version 430
// Fragment-list build, fragment stage (thesis 3.2.1): every rasterized fragment of every
// leaf is appended to its pixel's linked list. Depth test, culling and colour writes are off
// and depth clamping is on, so nothing in front of the camera is lost to a near plane.
// Overflow: nodes beyond nodeCapacity are counted but not written; the host grows the pool
// and rebuilds the frame.
// Uniforms: leafIndex, flipWinding (the leaf transform mirrors), viewportWidth, nodeCapacity.

#include "lib/fragment_list.glsl"
#include "lib/camera.glsl"

in vec3 vWorld;
in vec3 vNormal;

uniform uint leafIndex;
uniform bool flipWinding;
uniform uint viewportWidth;
uniform uint nodeCapacity;

void main() {
    float t = cameraRayParameter(vWorld);
    if (fragmentAtRayOrigin(t)) discard;  // on the eye (plane) or behind an orthographic camera's eye plane
    uint index = atomicAdd(fragmentRequested, 1u);
    if (index >= nodeCapacity) return;
    // Outward-oriented meshes: a front-facing fragment is where the ray enters the leaf.
    bool back = gl_FrontFacing == flipWinding;
    uint pixel = uint(gl_FragCoord.y) * viewportWidth + uint(gl_FragCoord.x);
    uint previous = atomicExchange(fragmentHeads[pixel], index);
    fragmentNodes[index] = FragmentNode(t, packFragmentMeta(leafIndex, back), packNormal(vNormal), previous);
}
