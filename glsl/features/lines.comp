#version 430
// GPU feature lines, pass 2 (thesis 4.6): one invocation per face of a feature mesh extracts, from the
// per-vertex terms of glsl/features/vertex_terms.comp, the kinds of kindMask (bit LINE_*): contours
// n . v = 0 (strength 1), and on the zero set of k_r with both endpoints front-facing (n . v > 0),
// suggestive contours (D_w k_r fs^2 > suggestiveThreshold) and suggestive highlights (-D_w k_r fs^2 >
// highlightThreshold), D_w k_r the mean of its two endpoint values: exactly
// glvol.features.lines.FeatureLines (the host reference). Segments are appended to kind k's region of
// lineSegments; past lineCapacity they are counted, not kept.
// Uniforms: faceCount, lineCapacity, kindMask, featureSize, suggestiveThreshold, highlightThreshold.

layout(local_size_x = LINE_GROUP_SIZE) in;

#include "features/line_mesh.glsl"
#include "features/line_terms_buffer.glsl"
#include "features/line_records.glsl"
#include "features/zero_crossing.glsl"

uniform uint faceCount;
uniform uint lineCapacity;
uniform uint kindMask;
uniform float featureSize;
uniform float suggestiveThreshold;
uniform float highlightThreshold;

void append(uint kind, Crossing c, vec3 p[3], uint face, float strength) {
    uint i = atomicAdd(lineRequested[kind], 1u);
    if (i >= lineCapacity) return;
    lineSegments[kind * lineCapacity + i] = LineSegment(crossingPoint(c, 0, p), face, crossingPoint(c, 1, p), strength);
}

bool wanted(uint kind) { return (kindMask & (1u << kind)) != 0u; }

void main() {
    uint face = gl_GlobalInvocationID.x;
    if (face >= faceCount) return;
    uvec3 corner = uvec3(lineFaces[3u * face], lineFaces[3u * face + 1u], lineFaces[3u * face + 2u]);
    vec4 t[3] = vec4[3](lineTerms[corner.x], lineTerms[corner.y], lineTerms[corner.z]);
    vec3 ndotv = vec3(t[0].x, t[1].x, t[2].x);
    Crossing c = zeroCrossing(ndotv);
    Crossing r = zeroCrossing(vec3(t[0].y, t[1].y, t[2].y));
    bool front = r.found && crossingValue(r, 0, ndotv) > 0.0 && crossingValue(r, 1, ndotv) > 0.0;
    bool anyLine = (wanted(LINE_CONTOURS) && c.found)
                || ((wanted(LINE_SUGGESTIVE_CONTOURS) || wanted(LINE_SUGGESTIVE_HIGHLIGHTS)) && front);
    if (!anyLine) return;
    vec3 p[3] = vec3[3](lineVertices[corner.x].positionGaussian.xyz, lineVertices[corner.y].positionGaussian.xyz,
                        lineVertices[corner.z].positionGaussian.xyz);
    if (wanted(LINE_CONTOURS) && c.found) append(LINE_CONTOURS, c, p, face, 1.0);
    if (!front) return;
    vec3 dwkr = vec3(t[0].z, t[1].z, t[2].z);
    float strength = 0.5 * (crossingValue(r, 0, dwkr) + crossingValue(r, 1, dwkr)) * featureSize * featureSize;
    if (wanted(LINE_SUGGESTIVE_CONTOURS) && strength > suggestiveThreshold)
        append(LINE_SUGGESTIVE_CONTOURS, r, p, face, strength);
    if (wanted(LINE_SUGGESTIVE_HIGHLIGHTS) && -strength > highlightThreshold)
        append(LINE_SUGGESTIVE_HIGHLIGHTS, r, p, face, -strength);
}
