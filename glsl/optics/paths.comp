#version 430
// Optical paths through mirror and glass leaves (thesis 2.1, Algorithm 1; 4.6): one invocation per
// ray follows the tree of reflected and refracted branches depth first with an explicit stack.
// Each branch finds its hits through the scene BVH (lib/ray_hits.glsl, with the inside state at its
// origin), walks them to the first boundary of a leaf with optics (other leaves do not bend rays),
// is attenuated by Beer-Lambert in the medium it crosses and splits there:
//   * mirror: one reflected branch of weight reflectance x w (the rest is absorbed);
//   * dielectric: a reflected branch of weight R w and a refracted one of (1 - R) w, R the exact
//     Fresnel reflectance (FRESNEL_SCHLICK: Schlick's) for eta = n_before / n_after; total internal
//     reflection (R = 1) has no refracted branch.
// The medium at a point is the dielectric leaf with the highest GPU leaf index among those whose
// boundary contains it (nested glass: the inner body after the outer one), vacuum (n = 1) outside
// all. A child branch starts on the interface: hits within the group tolerance of its origin are
// no hits (lib/fragment_record.glsl), so it starts on the side its direction points to and its
// inside state says which medium it is in.
// A branch ends when it leaves the scene (PATH_ESCAPED), when a child would pass depth maxDepth (the
// child's weight ends as PATH_DEPTH_LIMIT: the caller's fallback colour, never garbage), when a
// child's largest weight channel is below minWeight (dropped, summed), or when the stack is full
// (dropped, counted in stackOverflows). escaped + depthLimited + dropped + absorbed = the ray's
// unit weight in every channel.
//
// Reads defines: NUM_LEAVES, FRESNEL_SCHLICK (0 | 1), OPTICS_* and PATH_* (glvol.gl.layout).
// Uniforms: rayCount, maxDepth (< OPTICS_STACK_SIZE), minWeight.

layout(local_size_x = RAY_GROUP_SIZE) in;

#define RAY_HITS_INSIDE_STATE 1
#include "lib/ray_hits.glsl"
#include "lib/optics.glsl"

#ifndef FRESNEL_SCHLICK
#define FRESNEL_SCHLICK 0
#endif

struct LeafOptics {
    int kind;         // OPTICS_NONE, OPTICS_DIELECTRIC, OPTICS_MIRROR
    float ior;        // dielectric: index of refraction
    float reflectance;  // mirror: reflected share
    int smoothNormals;  // 1: the interpolated vertex normal bends the ray; 0: the triangle's face normal
    vec4 absorption;  // dielectric: Beer-Lambert coefficients (1/mm), rgb
};

struct PathOutput {
    vec4 originDepth;     // xyz: where the branch starts (world mm); w: its depth
    vec4 directionKind;   // xyz: its unit direction; w: PATH_ESCAPED or PATH_DEPTH_LIMIT
    vec4 weight;          // rgb weight
};

struct PathSums {
    vec4 escaped;
    vec4 depthLimited;
    vec4 dropped;
    vec4 absorbed;
    uint outputs;         // terminal branches (escaped or at the depth limit), written or not
    uint branches;        // branches traced
    uint stackOverflows;  // children dropped for a full stack
    uint hitOverflows;    // branches with more than MAX_RAY_HITS hits
};

layout(std430, binding = BINDING_OPTICS_LEAVES) readonly buffer OpticsLeaves {
    LeafOptics leafOptics[NUM_LEAVES];
};

layout(std430, binding = BINDING_OPTICS_RAYS) readonly buffer OpticsRays {
    vec4 opticsRays[];  // origin, direction per ray (two vec4)
};

layout(std430, binding = BINDING_OPTICS_OUTPUTS) writeonly buffer OpticsOutputs {
    PathOutput pathOutputs[];  // PATH_OUTPUTS per ray
};

layout(std430, binding = BINDING_OPTICS_SUMS) writeonly buffer OpticsSums {
    PathSums pathSums[];
};

uniform uint rayCount;
uniform int maxDepth;
uniform float minWeight;

struct Branch {
    vec3 origin;
    int depth;
    vec3 direction;
    vec3 weight;
};

Branch branchStack[OPTICS_STACK_SIZE];

// The medium of the current inside state: the dielectric leaf of highest index that holds it.
int currentMedium() {
    for (int leaf = NUM_LEAVES - 1; leaf >= 0; --leaf) {
        if (insideCount[leaf] > 0 && leafOptics[leaf].kind == OPTICS_DIELECTRIC) return leaf;
    }
    return -1;
}

float mediumIndex(int medium) { return medium < 0 ? 1.0 : leafOptics[medium].ior; }

vec3 mediumAbsorption(int medium) { return medium < 0 ? vec3(0.0) : leafOptics[medium].absorption.rgb; }

void main() {
    uint id = gl_GlobalInvocationID.x;
    if (id >= rayCount) return;
    PathSums sums = PathSums(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0), 0u, 0u, 0u, 0u);
    int top = 0;
    branchStack[top++] = Branch(opticsRays[2u * id].xyz, 0, normalize(opticsRays[2u * id + 1u].xyz), vec3(1.0));
    while (top > 0) {
        Branch b = branchStack[--top];
        ++sums.branches;
        if (collectRayHits(b.origin, b.direction, 3.0e38) > uint(MAX_RAY_HITS)) ++sums.hitOverflows;
        int medium = currentMedium();
        // Walk the hits group by group to the first group holding an optical boundary, each
        // stretch between groups attenuated by the medium it lies in (Beer-Lambert).
        uint i = 0u;
        int interfaceHit = -1;
        float tLast = 0.0;
        while (i < rayHitCount && interfaceHit < 0) {
            float tGroup = rayHits[i].t;
            vec3 kept = b.weight * beerLambert(mediumAbsorption(medium), tGroup - tLast);
            sums.absorbed.rgb += b.weight - kept;
            b.weight = kept;
            float tolerance = groupTolerance(tGroup);
            while (i < rayHitCount && rayHits[i].t - tGroup <= tolerance) {
                uint meta = rayHits[i].meta;
                int leaf = int(fragmentLeaf(meta));
                insideCount[leaf] += fragmentIsBack(meta) ? -1 : 1;
                if (interfaceHit < 0 && leafOptics[leaf].kind != OPTICS_NONE) interfaceHit = int(i);
                tLast = rayHits[i].t;
                ++i;
            }
            // A non-optical boundary may still change the medium (glass ending inside a region).
            if (interfaceHit < 0) medium = currentMedium();
        }
        if (interfaceHit < 0) {
            // Escaped (beyond the last hit every leaf is outside: no medium left).
            if (sums.outputs < uint(PATH_OUTPUTS)) {
                pathOutputs[id * uint(PATH_OUTPUTS) + sums.outputs] =
                    PathOutput(vec4(b.origin, float(b.depth)), vec4(b.direction, float(PATH_ESCAPED)), vec4(b.weight, 0.0));
            }
            ++sums.outputs;
            sums.escaped.rgb += b.weight;
            continue;
        }
        FragmentNode hit = rayHits[interfaceHit];
        vec3 arriving = b.weight;
        int leaf = int(fragmentLeaf(hit.meta));
        BvhTriangle tri = bvhTriangles[hit.next];
        vec3 nOut = leafOptics[leaf].smoothNormals != 0 ? unpackNormal(hit.normal) : normalize(cross(tri.e1, tri.e2));
        vec3 n = fragmentIsBack(hit.meta) ? -nOut : nOut;  // faces the incident side
        if (dot(n, b.direction) > 0.0) n = -n;  // an interpolated normal tilted past the ray
        vec3 p = b.origin + hit.t * b.direction;
        vec3 childWeight[2];
        vec3 childDirection[2];
        int children = 0;
        if (leafOptics[leaf].kind == OPTICS_MIRROR) {
            childWeight[0] = arriving * leafOptics[leaf].reflectance;
            childDirection[0] = reflectDirection(b.direction, n);
            sums.absorbed.rgb += arriving - childWeight[0];
            children = 1;
        } else {
            float eta = mediumIndex(medium) / mediumIndex(currentMedium());  // insideCount is past the group
            float cosI = -dot(b.direction, n);
#if FRESNEL_SCHLICK
            float R = fresnelSchlick(cosI, eta);
#else
            float R = fresnelDielectric(cosI, eta);
#endif
            vec3 t;
            bool refracted = refractDirection(b.direction, n, eta, t);
            childWeight[0] = arriving * (refracted ? R : 1.0);
            childDirection[0] = reflectDirection(b.direction, n);
            children = 1;
            if (refracted && R < 1.0) {
                childWeight[1] = arriving - childWeight[0];
                childDirection[1] = t;
                children = 2;
            }
        }
        for (int c = 0; c < children; ++c) {
            Branch child = Branch(p, b.depth + 1, childDirection[c], childWeight[c]);
            if (child.depth > maxDepth) {
                if (sums.outputs < uint(PATH_OUTPUTS)) {
                    pathOutputs[id * uint(PATH_OUTPUTS) + sums.outputs] =
                        PathOutput(vec4(p, float(child.depth)), vec4(child.direction, float(PATH_DEPTH_LIMIT)), vec4(child.weight, 0.0));
                }
                ++sums.outputs;
                sums.depthLimited.rgb += child.weight;
            } else if (max(max(child.weight.r, child.weight.g), child.weight.b) < minWeight) {
                sums.dropped.rgb += child.weight;
            } else if (top >= OPTICS_STACK_SIZE) {
                sums.dropped.rgb += child.weight;
                ++sums.stackOverflows;
            } else {
                branchStack[top++] = child;
            }
        }
    }
    pathSums[id] = sums;
}
