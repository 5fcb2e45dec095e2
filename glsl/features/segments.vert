#version 430
// GPU feature lines: draws the segments of glsl/features/lines.comp straight from their storage
// buffer (glDrawArraysIndirect with the command of glsl/features/line_commands.comp, LINES or
// POINTS): vertex 2 s + e is endpoint e of segment s, object -> world -> clip as
// glsl/adaptive/feature_mesh.vert. Uniforms: worldFromObject, clipFromWorld.

#include "features/line_records.glsl"

uniform mat4 worldFromObject;
uniform mat4 clipFromWorld;

void main() {
    LineSegment s = lineSegments[gl_VertexID / 2];
    vec3 p = (gl_VertexID & 1) == 0 ? s.p0 : s.p1;
    gl_Position = clipFromWorld * (worldFromObject * vec4(p, 1.0));
}
