// Per-pixel state of the depth-peeling baseline (thesis 3.3; glvol/render/depthpeel.py), carried
// from layer to layer in three storage buffers indexed by pixel = y * width + x (GL window rows).
// Each frame starts from a zero-filled PeelRays and PeelGroups and a PeelDepths filled with
// PEEL_NONE (4-byte clear patterns, fast on every driver).
//
// Reads defines: BINDING_PEEL_RAYS, BINDING_PEEL_DEPTHS, BINDING_PEEL_GROUPS, PEEL_NONE (layout
//   constants), NUM_LEAVES, PEEL_GROUP_CAPACITY (fragments a group record holds; the host grows
//   it and repeats the frame when a group had more, glvol/render/depthpeel.py).
//
// PeelRay, std430, written by the layer kernel (stride: 32 + 4 NUM_LEAVES bytes rounded up to 16):
//   colorTransmittance  vec4  rgb: premultiplied radiance C so far; a: transmittance T
//   tPrevious           float world mm: where the next segment starts (last crossed fragment)
//   layers              uint  layers this pixel has crossed; while 0 the three fields above and
//                             the MIP fields are ignored (C = 0, T = 1, t = 0, no maximum)
//   mipU                float MIP: largest TF coordinate so far
//   mipLeaf             int   MIP: leaf of that maximum
//   inside              int[NUM_LEAVES]  inside counters of lib/csg.glsl; the count pass
//                       accumulates (#back - #front) over the whole ray into them
// PeelDepth, 2 words:
//   front  uint  depth key of this layer's nearest fragment (PEEL_NONE: no layer)
//   next   uint  atomicMin of the keys of the fragments behind this layer's group
// PeelGroup, 1 + 3 PEEL_GROUP_CAPACITY words:
//   count   uint                        fragments within the group tolerance of front (may exceed
//                                       the capacity: then only the first ones arrived are stored)
//   t       float[PEEL_GROUP_CAPACITY]  their t (world mm), in arrival order
//   meta    uint[PEEL_GROUP_CAPACITY]   their packed leaf and facing (lib/fragment_record.glsl)
//   normal  uint[PEEL_GROUP_CAPACITY]   their packed outward normals
// A depth key is the bit pattern of t >= 0 with the sign bit cleared: non-negative floats order
// like their bits, so atomicMin on keys finds the nearest t exactly (no depth-buffer rounding).
#ifndef GLVOL_PEEL_STATE_GLSL
#define GLVOL_PEEL_STATE_GLSL

#ifndef PEEL_GROUP_CAPACITY
#error PEEL_GROUP_CAPACITY (fragments per group record) comes from the host: glvol/render/depthpeel.py
#endif

struct PeelRay {
    vec4 colorTransmittance;
    float tPrevious;
    uint layers;
    float mipU;
    int mipLeaf;
    int inside[NUM_LEAVES];
};

struct PeelDepth {
    uint front;
    uint next;
};

struct PeelGroup {
    uint count;
    float t[PEEL_GROUP_CAPACITY];
    uint meta[PEEL_GROUP_CAPACITY];
    uint normal[PEEL_GROUP_CAPACITY];
};

layout(std430, binding = BINDING_PEEL_RAYS) coherent buffer PeelRays {
    PeelRay peelRays[];
};

layout(std430, binding = BINDING_PEEL_DEPTHS) coherent buffer PeelDepths {
    PeelDepth peelDepths[];
};

layout(std430, binding = BINDING_PEEL_GROUPS) coherent buffer PeelGroups {
    PeelGroup peelGroups[];
};

uint peelDepthKey(float t) { return floatBitsToUint(t) & 0x7FFFFFFFu; }

#endif
