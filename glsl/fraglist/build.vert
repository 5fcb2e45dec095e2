#version 430
// Fragment-list build, vertex stage: object -> world -> clip for one leaf's boundary mesh.
// Uniforms: worldFromObject, normalWorldFromObject (inverse transpose), clipFromWorld.

in vec3 inPosition;
in vec3 inNormal;

uniform mat4 worldFromObject;
uniform mat4 normalWorldFromObject;
uniform mat4 clipFromWorld;

out vec3 vWorld;
out vec3 vNormal;

void main() {
    vec4 pWorld = worldFromObject * vec4(inPosition, 1.0);
    vWorld = pWorld.xyz;
    // Unit world vertex normals, interpolated (docs/rendering-model.md, "Surfaces"): under a
    // non-uniform scaling the transformed normals differ in length, and interpolating them
    // unnormalized would weight the vertices by those lengths.
    vec3 nWorld = mat3(normalWorldFromObject) * inNormal;
    float length2 = dot(nWorld, nWorld);
    vNormal = length2 > 0.0 ? nWorld * inversesqrt(length2) : nWorld;
    gl_Position = clipFromWorld * pWorld;
}
