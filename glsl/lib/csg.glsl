// Inside state of every leaf and CSG evaluation for the current segment (thesis 3.2.3, Fig. 3.5).
//
// Reads defines: NUM_LEAVES, HAS_CSG (0 | 1), NUM_CSG_NODES (with HAS_CSG), BINDING_CSG,
//   CSG_OP_UNION, CSG_OP_INTERSECTION, CSG_OP_DIFFERENCE (glvol.gl.layout.CSG_OP_CODES).
//
// insideCount[i] > 0 while the segment lies inside leaf i's boundary. The ray kernel starts it
// at (#back - #front) over the pixel's whole fragment list, which is the inside state at t = 0
// for closed meshes, so a camera inside an object needs no special case.
//
// CSG records (glvol/render/records.py; CsgNode is glvol.gl.layout.CSG_NODE, checked by
// tests/test_records.py): nodes in post-order (children before parents), each with its op
// (difference: the first child and none of the others), its children csgChildren[firstChild ..
// firstChild + childCount - 1] and its parent node (-1: a top-level item).
//   csgChildren[e] >= 0 is a leaf index, < 0 the node -1 - e.
#ifndef GLVOL_CSG_GLSL
#define GLVOL_CSG_GLSL

#include "lib/scene_records.glsl"

#ifndef HAS_CSG
#define HAS_CSG 0
#endif

int insideCount[NUM_LEAVES];

bool leafInside(int leaf) { return insideCount[leaf] > 0; }

#if HAS_CSG
struct CsgNode {
    int op;
    int firstChild;
    int childCount;
    int parent;
};

layout(std430, binding = BINDING_CSG) readonly buffer CsgRecords {
    CsgNode csgNodes[NUM_CSG_NODES];
    int csgChildren[];
};

bool csgValue[NUM_CSG_NODES];   // the node's region contains the segment
bool csgActive[NUM_CSG_NODES];  // ... and so do all its ancestors

void evaluateCsg() {
    for (int n = 0; n < NUM_CSG_NODES; ++n) {
        CsgNode node = csgNodes[n];
        bool anyChild = false, allChildren = true, first = false, others = false;
        for (int c = 0; c < node.childCount; ++c) {
            int entry = csgChildren[node.firstChild + c];
            bool v = entry >= 0 ? leafInside(entry) : csgValue[-1 - entry];
            anyChild = anyChild || v;
            allChildren = allChildren && v;
            if (c == 0) first = v; else others = others || v;
        }
        if (node.op == CSG_OP_UNION) csgValue[n] = anyChild;
        else if (node.op == CSG_OP_INTERSECTION) csgValue[n] = allChildren;
        else csgValue[n] = first && !others;  // CSG_OP_DIFFERENCE
    }
    for (int n = NUM_CSG_NODES - 1; n >= 0; --n) {
        int parent = csgNodes[n].parent;
        csgActive[n] = csgValue[n] && (parent < 0 || csgActive[parent]);
    }
}
#else
void evaluateCsg() {}
#endif

// The leaf contributes to the segment: inside, and every CSG node above it holds.
bool leafActive(int leaf) {
#if HAS_CSG
    int parent = leaves[leaf].info.y;
    return leafInside(leaf) && (parent < 0 || csgActive[parent]);
#else
    return leafInside(leaf);
#endif
}

// Identifies the top-level item of a leaf: its root CSG node, or -1 - leaf for a top-level leaf.
int itemKey(int leaf) {
#if HAS_CSG
    int root = leaves[leaf].info.z;
    if (root >= 0) return root;
#endif
    return -1 - leaf;
}

// Value of the top-level item the leaf belongs to (decides where surfaces are drawn).
bool itemValue(int leaf) {
#if HAS_CSG
    int root = leaves[leaf].info.z;
    if (root >= 0) return csgValue[root];
#endif
    return leafInside(leaf);
}

#endif
