// Buffers shared by the NCC kernels (thesis 5.3, Eq. 5.4): the DRR I and its mask Omega as
// written by drr/drr.comp, and the X-ray image J, one float per pixel, row-major.
// Reads uniform pixel_count (pixels of the view); bindings BINDING_DRR_IMAGE (drr[]),
// BINDING_DRR_MASK (omega[], Omega's weight: 1.0 in Omega but for its rim, in (0, 1) on the rim,
// 0.0 off Omega; docs/drr.md), BINDING_DRR_TARGET (target[]).
// Defines: NCC_GROUP_SIZE (invocations per work group).
#ifndef GLVOL_DRR_NCC_GLSL
#define GLVOL_DRR_NCC_GLSL

uniform int pixel_count;

layout(std430, binding = BINDING_DRR_IMAGE) readonly buffer DrrImage { float drr[]; };
layout(std430, binding = BINDING_DRR_MASK) readonly buffer DrrMask { float omega[]; };
layout(std430, binding = BINDING_DRR_TARGET) readonly buffer DrrTarget { float target[]; };

#endif
