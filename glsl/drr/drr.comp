#version 430
// DRR by Alg. 3 (thesis 5.2, Eq. 5.3), one invocation per detector pixel, in the glvol.ad
// subset (docs/ad.md): glvol.ad.adjoint() of this file is the fused DRR adjoint (thesis 5.4).
//
//   I(u, v) = d * sum_k mu(p_voxel(s_k)),  s_k = (k + 1/2) d,  s_in <= s_k < s_out
//   p_voxel(s) = voxelFromVolume0 * (R^T (source + s w_hat(u, v) - c - t) + c)
//   R = R_psi R_theta R_phi (thesis 5.2), t = (t_x, t_y, t_z), c = centre_world
//
// (the C R^-1 T^-1 C^-1 H of Alg. 3 lines 3-4, then the volume placement and voxels).
// [s_in, s_out) is the ray clipped to the volume box [-1/2, n - 1/2]^3 (voxel coordinates)
// and to [0, |source -> pixel|]; it is computed from voxelFromWorld, the same pose as a
// non-differentiated matrix, so the sample set Omega_(u,v) is piecewise constant in x and
// its derivative is 0 (as for any branch in glvol.ad). That is the exact derivative because
// the volume is the CT with its air border (AttenuationVolume.with_air_border): mu is 0 on
// the box faces, a sample entering or leaving the range adds 0, I is continuous in x.
// mu is a single-channel float texture, LINEAR filtering, CLAMP_TO_EDGE, texel (i, j, k) =
// voxel (i, j, k).
//
// omega[] is the weight of pixel (u, v) in Omega, the sums of Eq. 5.4 (thesis 5.3; docs/drr.md,
// "Volumes that end in tissue"): smoothstep(0, omega_rim, depth), depth the
// distance (voxels) from the middle of the ray's chord through the CT's own box [omega_box_lo,
// omega_box_hi] (inside the sampled box, without the air border) to its nearest face, 0 for rays
// that miss it; from the differentiable ray, so that a pixel enters Omega with weight 0 and the
// adjoint (seeded with dE/d omega) has its derivative.
//
// Uniforms: mu (sampler3D, mm^-1), width, height (pixels), source_world (mm),
// worldFromPixel (M of CArm.ray_matrix: M (u, v, 1) = source -> detector point, mm),
// centre_world (mm), voxelFromVolume0 (inverse volume_from_voxel * inverse
// world_from_volume0), voxelFromWorld (the pose's full voxel-from-world, clipping only),
// step_mm (d), omega_rim (voxels of depth over which Omega's weight ramps to 1), omega_box_lo,
// omega_box_hi (the CT's box, voxels of the sampled volume),
// t_x, t_y, t_z (mm), phi, theta, psi (rad; differentiable).
// Bindings: BINDING_DRR_IMAGE (drr[], I per pixel; between the CT's box and the sampled box it
// holds the air border's ramp), BINDING_DRR_MASK (omega[], weight in [0, 1], > 0 exactly in Omega).
// Defines: TILE_SIZE (work group TILE_SIZE x TILE_SIZE pixels).
layout(local_size_x = TILE_SIZE, local_size_y = TILE_SIZE) in;

// ad: differentiate t_x, t_y, t_z, phi, theta, psi
// ad: output drr, omega

uniform sampler3D mu;
uniform int width;
uniform int height;
uniform vec3 source_world;
uniform mat3 worldFromPixel;
uniform vec3 centre_world;
uniform mat4 voxelFromVolume0;
uniform mat4 voxelFromWorld;
uniform float step_mm;
uniform float omega_rim;
uniform vec3 omega_box_lo;
uniform vec3 omega_box_hi;
uniform float t_x;
uniform float t_y;
uniform float t_z;
uniform float phi;
uniform float theta;
uniform float psi;

layout(std430, binding = BINDING_DRR_IMAGE) writeonly buffer DrrImage { float drr[]; };
layout(std430, binding = BINDING_DRR_MASK) writeonly buffer DrrMask { float omega[]; };

#include "drr/pose.glsl"

// [s_in, s_out] (mm along the ray) of the ray o + s w (voxel coordinates, w per mm) inside the box
// [box_lo, box_hi] and [0, ray_length]; s_out <= s_in when it misses. Slabs: a direction
// component within 1e-12 of 0 is pushed to +-1e-12 voxel/mm (parallel for any ray shorter than
// 1e9 voxels), so that the slab distances stay finite and so does their adjoint, whose 1 / w^2
// multiplies a zero seed in every slab that is not the clipping one.
vec2 box_interval(vec3 o, vec3 w, vec3 box_lo, vec3 box_hi, float ray_length)
{
    vec3 w_safe = w + (2.0 * step(vec3(0.0), w) - 1.0) * step(abs(w), vec3(1e-12)) * 1e-12;
    vec3 t_lo = (box_lo - o) / w_safe;
    vec3 t_hi = (box_hi - o) / w_safe;
    vec3 t_near = min(t_lo, t_hi);
    vec3 t_far = max(t_lo, t_hi);
    return vec2(max(max(max(t_near.x, t_near.y), t_near.z), 0.0), min(min(min(t_far.x, t_far.y), t_far.z), ray_length));
}

void main()
{
    ivec2 pixel = ivec2(gl_GlobalInvocationID.xy);
    if (pixel.x >= width || pixel.y >= height) return;
    int index = pixel.y * width + pixel.x;

    // ray of pixel (column i, row j): centre (i + 1/2, j + 1/2), world frame, mm
    vec3 to_detector = worldFromPixel * vec3(float(pixel.x) + 0.5, float(pixel.y) + 0.5, 1.0);
    float ray_length = length(to_detector);
    vec3 w_world = to_detector / ray_length;

    // clip against the box [-1/2, n - 1/2]^3 with the non-differentiated pose
    vec3 box_hi = vec3(textureSize(mu, 0)) - 0.5;
    vec3 o_clip = (voxelFromWorld * vec4(source_world, 1.0)).xyz;
    vec3 w_clip = mat3(voxelFromWorld) * w_world;
    vec2 clip = box_interval(o_clip, w_clip, vec3(-0.5), box_hi, ray_length);
    float s_in = clip.x;
    float s_out = clip.y;

    // Omega_(u,v): samples k with s_in <= (k + 1/2) d < s_out
    float inside = 0.0;
    int k_first = 0;
    int k_end = 0;
    if (s_out > s_in) {
        inside = 1.0;
        k_first = int(ceil(s_in / step_mm - 0.5));
        k_end = int(ceil(s_out / step_mm - 0.5));
    }

    // the differentiable ray: p_tex(s) = o_tex + s * w_tex (Alg. 3 lines 3-4)
    mat3 r = pose_rotation(phi, theta, psi);
    vec3 t = vec3(t_x, t_y, t_z);
    mat3 voxel_linear = mat3(voxelFromVolume0);
    vec3 voxel_offset = voxelFromVolume0[3].xyz;
    vec3 inv_size = 1.0 / vec3(textureSize(mu, 0));
    vec3 o_voxel = voxel_linear * (transpose(r) * (source_world - centre_world - t) + centre_world) + voxel_offset;
    vec3 w_voxel = voxel_linear * (transpose(r) * w_world);
    vec3 o_tex = (o_voxel + 0.5) * inv_size;
    vec3 w_tex = w_voxel * inv_size;

    // Omega's weight: how deep the middle of the ray's chord lies inside the CT's box (voxels; it
    // grows no faster than the ray moves, whatever the angle to the faces), through a smoothstep
    // over omega_rim, so that its derivative is continuous where the rim starts and ends
    vec2 chord = box_interval(o_voxel, w_voxel, omega_box_lo, omega_box_hi, ray_length);
    vec3 p_middle = o_voxel + 0.5 * (chord.x + chord.y) * w_voxel;
    vec3 depths = min(p_middle - omega_box_lo, omega_box_hi - p_middle);
    float rim = clamp(min(min(depths.x, depths.y), depths.z) / omega_rim, 0.0, 1.0);
    float weight = rim * rim * (3.0 - 2.0 * rim);

    // Eq. 5.3: the sum of trilinear samples of mu, step d
    float mu_sum = 0.0;
    for (int k = k_first; k < k_end; ++k) {
        float s = (float(k) + 0.5) * step_mm;
        mu_sum += texture(mu, o_tex + s * w_tex).r;
    }
    drr[index] = step_mm * mu_sum;
    omega[index] = inside * weight;
}
