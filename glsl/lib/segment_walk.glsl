// Crossing one group of coincident fragments during the segment walk (thesis 3.2.3, Fig. 3.5;
// docs/rendering-model.md, "Segments and the active set" and "Surfaces"). Shared by the
// fragment-list ray kernel (glsl/fraglist/raycast.comp) and the depth-peeling layer kernel
// (glsl/depthpeel/layer.comp): both walk segment, group, segment, ... and differ only in where
// the next group comes from (a sorted per-pixel list, or one peeled layer).
//
// A group has no size limit: the kernel streams its fragments through the calls below, so
// nothing per fragment is stored here:
//   beginGroup();                                  // the item values before the group
//   for each fragment: crossFragment(meta);        // the inside counters (any order)
//   endGroupCrossing();                            // CSG for the next segment
//   for each leaf in the group, in leaf order, its first fragment (t ascending):
//       groupSurface(s, ray, t, meta, normal);     // HAS_SURFACES only
// Surfaces go in leaf order because the order of coincident fragments' t is a matter of float
// rounding (and of the rasterizer's delivery order where the t are equal).
//
// Reads defines: NUM_LEAVES, HAS_CSG, NUM_CSG_NODES, HAS_SURFACES (0 | 1, default 0),
//   MODE_MIP (0 | 1, default 0), NUM_LIGHTS (with HAS_SURFACES).
// Reads and writes insideCount (lib/csg.glsl); composites surfaces into a RayState.
#ifndef GLVOL_SEGMENT_WALK_GLSL
#define GLVOL_SEGMENT_WALK_GLSL

#include "lib/camera.glsl"
#include "lib/composite.glsl"
#include "lib/csg.glsl"
#include "lib/fragment_record.glsl"

#ifndef HAS_SURFACES
#define HAS_SURFACES 0
#endif
#ifndef MODE_MIP
#define MODE_MIP 0
#endif
#if HAS_SURFACES
#include "lib/surface.glsl"
#endif

#define GROUP_SURFACES (HAS_SURFACES && !MODE_MIP)

#if GROUP_SURFACES
// Value of each leaf's top-level item before the group; an item whose surface was drawn in this
// group is set to its value after it, so each item draws at most one surface per group.
bool itemBefore[NUM_LEAVES];
#endif

void beginGroup() {
#if GROUP_SURFACES
    for (int leaf = 0; leaf < NUM_LEAVES; ++leaf) itemBefore[leaf] = itemValue(leaf);
#endif
}

// A front fragment adds 1 to its leaf's inside counter, a back fragment subtracts 1.
void crossFragment(uint meta) {
    insideCount[fragmentLeaf(meta)] += fragmentIsBack(meta) ? -1 : 1;
}

// After the group's last fragment: the CSG tree for the next segment.
void endGroupCrossing() {
    evaluateCsg();
}

#if GROUP_SURFACES
// One fragment of the group, after endGroupCrossing, the group's leaves in leaf order: each
// top-level item whose value changed across the group draws one surface, at its first leaf (in
// leaf order) that has a visible surface.
void groupSurface(inout RayState s, Ray ray, float t, uint meta, uint normal) {
    int leaf = int(fragmentLeaf(meta));
    if (itemValue(leaf) == itemBefore[leaf] || leaves[leaf].surface.a <= 0.0) return;
    compositeSurface(s, leaf, t, unpackNormal(normal), ray);
    int item = itemKey(leaf);
    for (int other = 0; other < NUM_LEAVES; ++other) {
        if (itemKey(other) == item) itemBefore[other] = itemValue(other);
    }
}
#endif

#endif
