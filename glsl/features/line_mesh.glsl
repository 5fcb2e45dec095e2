// GPU feature lines (thesis 4.6): the per-vertex curvature of a feature mesh, uploaded once
// (glvol/features/gpu_lines.py), and its faces (3 vertex indices each). The quantities are those of
// glvol.features.curvature.Curvature: unit normal, principal curvatures k1 >= k2 along the unit
// principal directions pdir1, pdir2 (pdir1 x pdir2 = normal), K = k1 k2, and the curvature-derivative
// tensor (C111, C112, C122, C222) in the (pdir1, pdir2) frame.

struct LineVertex {
    vec4 positionGaussian;  // xyz: position (mesh units), w: K
    vec4 normal;            // xyz: unit normal (zero at invalid vertices), w: 0
    vec4 pdir1K1;           // xyz: pdir1, w: k1
    vec4 pdir2K2;           // xyz: pdir2, w: k2
    vec4 dcurv;             // C111, C112, C122, C222
};

layout(std430, binding = BINDING_LINE_VERTICES) readonly buffer LineVertices { LineVertex lineVertices[]; };
layout(std430, binding = BINDING_LINE_FACES) readonly buffer LineFaces { uint lineFaces[]; };
