// GPU feature lines: this frame's view-dependent terms per vertex (glsl/features/vertex_terms.comp),
// read by glsl/features/lines.comp: (n . v, II(w, w), D_w k_r, 0).

layout(std430, binding = BINDING_LINE_TERMS) buffer LineTerms { vec4 lineTerms[]; };
