// CASTRAY of Algorithm 4 (thesis 6.3) with the ray accumulation functions of 6.2.2: the straight
// segment C from a surface element's centre x0 to the output point x1, its blocking integral and,
// for the kinds that need them, its target chord and its BVV sample volumes.
//
// C has length L and direction u = (x1 - x0) / L; it is cut into N = ceil(L / step_mm) equal steps
// of l = L / N and sampled at the step midpoints s_k = (k + 1/2) l, k = 0 ... N - 1 (Alg. 4 line 21):
//   B = l sum_k b(s_k) (1 - I_T(s_k))      ~ int_C b ds        (Eq. 6.2, 6.6, 6.9; I_T only with clear_target)
//   T = l sum_k I_T(s_k)                   ~ int_C I_T ds      (Eq. 6.9)
//   V = l sum_k b(s_k) (1 - I_T) (r_k / L)^2, r_k = L - s_k    (Eq. 6.13-6.14 divided by |cos a| dS)
// Which surface part the element is for x1 (Eq. 6.4, 6.5, Fig. 6.5), with cos a = n . u:
//   front, dT+: cos a > 0 and no I_T on C farther than self_skip_mm from x0;
//   back,  dT-: cos a < 0 and no I_T on C', the same lattice continued behind x0 (k < 0, s_k < 0) up to
//               the target's box, farther than self_skip_mm from x0.
// Only the samples that can read nonzero are taken: b within one voxel of its grid ([-1, size]), I_T
// inside target_box_lo .. target_box_hi (the same sums as over every k, less the zeros).
//
// With ACCESS_SKIP_EMPTY (the fast method) both loops jump over samples that read 0 for certain
// (access/skip.glsl): the same sums, fewer iterations.
//
// Uniforms: step_mm (gamma), svv_epsilon (eps of Eq. 6.2), self_skip_mm, clear_target,
// target_box_lo, target_box_hi (voxel coordinates of the target grid outside which I_T = 0), and
// those of access/fields.glsl and access/skip.glsl. Defines: those of access/kinds.glsl,
// ACCESS_SKIP_EMPTY (default 0).
#ifndef GLVOL_ACCESS_RAY_GLSL
#define GLVOL_ACCESS_RAY_GLSL

#include "access/kinds.glsl"
#include "access/fields.glsl"
#include "access/elements.glsl"
#include "access/skip.glsl"

uniform float step_mm;
uniform float svv_epsilon;
uniform float self_skip_mm;
uniform bool clear_target;
uniform vec3 target_box_lo;
uniform vec3 target_box_hi;

// Sample indices further than this from 0 are never needed (a line parallel to a box face).
const float ACCESS_FAR_SAMPLE = 16777216.0;

// What one ray brings to its output voxel.
struct RayValues {
    float cos_alpha;     // n . u: > 0 for dT+, < 0 for dT-
    float b_integral;    // B, mm
    float target_chord;  // T, mm (IVBV only)
    float bvv_integral;  // V, mm (BVV only)
};

// [first, stop) of the sample indices k < n with t.x <= (k + 1/2) l <= t.y (first may be negative:
// C' behind x0)
ivec2 sample_range(vec2 t, float l, int n)
{
    float first = clamp(ceil(t.x / l - 0.5), -ACCESS_FAR_SAMPLE, float(n));
    float stop = clamp(floor(t.y / l - 0.5) + 1.0, first, float(n));
    return ivec2(int(first), int(stop));
}

#if ACCESS_BVV
// (r_k / L)^2 of Eq. 6.14 at sample k of n: r_k = L - s_k is the sample's distance from x1, the apex
// of the pyramid whose base is the back-facing element
float bvv_weight(int k, int n)
{
    float r = 1.0 - (float(k) + 0.5) / float(n);
    return r * r;
}
#endif

// The ray from element e to x1; false when e belongs to no surface part the program needs
bool cast_ray(SurfaceElement e, vec3 x1_world, out RayValues ray)
{
    ray = RayValues(0.0, 0.0, 0.0, 0.0);
    vec3 x0_world = e.pointArea.xyz;
    vec3 d = x1_world - x0_world;
    float L = length(d);
    if (!(L > 0.0)) return false;
    vec3 u = d / L;
    float cos_alpha = dot(e.normal.xyz, u);
    ray.cos_alpha = cos_alpha;
    bool front = cos_alpha > 0.0;
#if ACCESS_FRONT && ACCESS_BACK
    if (cos_alpha == 0.0) return false;
#elif ACCESS_FRONT
    if (!front) return false;
#else
    if (!(cos_alpha < 0.0)) return false;
#endif
    int n = max(1, int(ceil(L / step_mm)));
    float l = L / float(n);

    // the target along C and C' (Eq. 6.4, 6.5, 6.9): self-occlusion ends the ray, T counts the chord
    FieldLine t_line = target_line(x0_world, u);
    vec2 t_range = line_box(t_line, target_box_lo, target_box_hi);
    if (front) t_range.x = max(t_range.x, 0.0);  // C' matters for back elements only
    ivec2 kt = sample_range(t_range, l, n);
    float inside = 0.0;
    bool hidden = false;  // (no return inside a loop: a driver once lost the later rays of the invocation)
    for (int k = kt.x; k < kt.y; ++k) {
        float s = (float(k) + 0.5) * l;
#if ACCESS_SKIP_EMPTY
        int zeros = zero_samples(occupancy_free, occupancy_free_voxel_mm, t_line, s, l);
        if (zeros > 0) { k += zeros - 1; continue; }  // I_T = 0 there: nothing to count or to hide
#endif
        if (!target_at(t_line, s)) continue;
        // the line from x1 through x0 goes on into T (x0 not in dT-), or T lies between x0 and x1 (not in dT+)
        hidden = s < -self_skip_mm || (front && s > self_skip_mm);
        if (hidden) break;
        if (s > 0.0) inside += 1.0;
    }
    if (hidden) return false;
#if ACCESS_IVBV
    ray.target_chord = inside * l;
#endif
    bool cut = clear_target && inside > 0.0;  // samples in the target do not block (AccessCase.clear_target)

    // ACCUMULATEVALUE at every sample of C that can read b != 0
    FieldLine b_line = blocking_line(x0_world, u);
    vec2 b_range = line_box(b_line, vec3(-1.0), vec3(textureSize(blocking, 0)));
    b_range.x = max(b_range.x, 0.0);
    ivec2 kb = sample_range(b_range, l, n);
    float b_sum = 0.0;
#if ACCESS_BVV
    float bvv_sum = 0.0;
#endif
#if ACCESS_VISIBILITY_ONLY
    float visible_limit = svv_epsilon / l;  // a front ray with b_sum >= this is blocked (Eq. 6.2)
#endif
#if ACCESS_SKIP_EMPTY
    bool after_zero = true;  // the free radius is looked up only after a sample that read 0
#endif
    for (int k = kb.x; k < kb.y; ++k) {
        float s = (float(k) + 0.5) * l;
#if ACCESS_SKIP_EMPTY
        if (after_zero) {
            int zeros = zero_samples(blocking_free, blocking_free_voxel_mm, b_line, s, l);
            if (zeros > 0) { k += zeros - 1; continue; }  // b = 0 there: every sum stays as it is
        }
#endif
        if (cut && k >= kt.x && k < kt.y && target_at(t_line, s)) continue;
        float b = blocking_at(b_line, s);
#if ACCESS_SKIP_EMPTY
        after_zero = b == 0.0;
#endif
        b_sum += b;
#if ACCESS_BVV
        bvv_sum += b * bvv_weight(k, n);
#endif
#if ACCESS_VISIBILITY_ONLY
        if (front && b_sum >= visible_limit) break;
#endif
    }
    ray.b_integral = b_sum * l;
#if ACCESS_BVV
    ray.bvv_integral = bvv_sum * l;
#endif
    return true;
}

#endif
