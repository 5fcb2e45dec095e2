// Per-pixel state of dual depth peeling (Bavoil & Myers 2008; glvol/render/dualpeel.py), beside
// the single-sided peeling state it extends (depthpeel/peel_state.glsl: PeelRay, the ray between
// passes; PeelGroup, this pass's front group). Indexed by pixel = y * width + x (GL window rows).
// Each frame starts from a DualDepths filled with (PEEL_NONE, DUAL_NO_BACK, PEEL_NONE,
// DUAL_NO_BACK) and a zero-filled DualBacks.
//
// Reads defines: BINDING_DUAL_DEPTHS, BINDING_DUAL_BACKS (layout constants), DUAL_BACK_CAPACITY
//   (fragments a back stack holds; the host grows it and repeats the frame when a pixel peeled
//   more back fragments, glvol/render/dualpeel.py), and those of depthpeel/peel_state.glsl.
//
// DualDepth, 4 words: the unpeeled fragments of a pixel are those with front <= key <= back.
//   front      uint  depth key of the nearest unpeeled fragment (PEEL_NONE: nothing left to peel)
//   back       uint  depth key of the farthest unpeeled fragment
//   nextFront  uint  atomicMin of the keys between this pass's front group and back chunk
//   nextBack   uint  atomicMax of the same keys (DUAL_NO_BACK: none)
// DualBack, 1 + 3 DUAL_BACK_CAPACITY words: every back chunk peeled so far, in peeling order
//   (back to front, unsorted within a chunk); the layer kernel walks them front to back, merged
//   with the last front group, once the front and the back meet.
//   count   uint                       back fragments peeled (may exceed the capacity: then only the
//                                      first ones arrived are stored and the frame is repeated)
//   t       float[DUAL_BACK_CAPACITY]  their t (world mm)
//   meta    uint[DUAL_BACK_CAPACITY]   their packed leaf and facing (lib/fragment_record.glsl)
//   normal  uint[DUAL_BACK_CAPACITY]   their packed outward normals
#ifndef GLVOL_DUAL_STATE_GLSL
#define GLVOL_DUAL_STATE_GLSL

#include "depthpeel/peel_state.glsl"

#ifndef DUAL_BACK_CAPACITY
#error DUAL_BACK_CAPACITY (fragments per back stack) comes from the host: glvol/render/dualpeel.py
#endif

// The atomicMax identity of a back key: below every key of a fragment that is not at the ray origin.
#define DUAL_NO_BACK 0u

struct DualDepth {
    uint front;
    uint back;
    uint nextFront;
    uint nextBack;
};

struct DualBack {
    uint count;
    float t[DUAL_BACK_CAPACITY];
    uint meta[DUAL_BACK_CAPACITY];
    uint normal[DUAL_BACK_CAPACITY];
};

layout(std430, binding = BINDING_DUAL_DEPTHS) coherent buffer DualDepths {
    DualDepth dualDepths[];
};

layout(std430, binding = BINDING_DUAL_BACKS) coherent buffer DualBacks {
    DualBack dualBacks[];
};

#endif
