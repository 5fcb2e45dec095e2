// View-dependent per-vertex terms of the feature lines (thesis 4.6; glvol.features.lines.view_terms):
// v the unit vector to the eye (orthographic: the constant -viewDirection), n . v for the contours,
// w = v - (n . v) n, II(w, w) = k1 u1^2 + k2 u2^2 (the radial curvature times |w|^2: same zero set) and
// D_w k_r = C(w, w, w) / |w|^2 + 2 K (n . v) (DeCarlo et al. 2003), C(w, w, w) / |w|^2 taken as 0
// where |w|^2 <= tangentEps.
// Uniforms: eye, viewDirection (object frame), perspective, tangentEps.
#include "features/line_mesh.glsl"

uniform vec3 eye;
uniform vec3 viewDirection;
uniform bool perspective;
uniform float tangentEps;

vec3 toEye(LineVertex x) {
    return perspective ? normalize(eye - x.positionGaussian.xyz) : -viewDirection;
}

// (u1, u2): the tangential part w of v in the (pdir1, pdir2) frame.
vec2 tangentialView(LineVertex x, vec3 v, float ndotv) {
    vec3 w = v - ndotv * x.normal.xyz;
    return vec2(dot(w, x.pdir1K1.xyz), dot(w, x.pdir2K2.xyz));
}

float radialCurvature(LineVertex x, vec2 u) {
    return x.pdir1K1.w * u.x * u.x + x.pdir2K2.w * u.y * u.y;
}

float radialDerivative(LineVertex x, vec2 u, float ndotv) {
    vec4 C = x.dcurv;
    float cwww = C.x * u.x * u.x * u.x + 3.0 * C.y * u.x * u.x * u.y + 3.0 * C.z * u.x * u.y * u.y
               + C.w * u.y * u.y * u.y;
    float w2 = dot(u, u);
    return (w2 > tangentEps ? cwww / w2 : 0.0) + 2.0 * x.positionGaussian.w * ndotv;
}
