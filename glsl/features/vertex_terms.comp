#version 430
// GPU feature lines, pass 1 (thesis 4.6): the view-dependent terms of every vertex once per frame
// (features/line_terms.glsl), as glvol.features.lines.view_terms; glsl/features/lines.comp reads them
// per face. Uniforms: vertexCount and those of features/line_terms.glsl.

layout(local_size_x = LINE_GROUP_SIZE) in;

#include "features/line_terms.glsl"
#include "features/line_terms_buffer.glsl"

uniform uint vertexCount;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= vertexCount) return;
    LineVertex x = lineVertices[i];
    vec3 v = toEye(x);
    float ndotv = dot(x.normal.xyz, v);
    vec2 u = tangentialView(x, v, ndotv);
    lineTerms[i] = vec4(ndotv, radialCurvature(x, u), radialDerivative(x, u, ndotv), 0.0);
}
