// Anchor states of the diamond-square reconstruction (thesis 4.3.4), shared by its passes.
//
// Every pixel's anchor is what a cell corner at that pixel contributes: its traced colour, nothing
// (background), or, for a pixel no ray was traced for, the mean of its four parents of the coarser
// level when those are known ("missing anchors are interpolated from the coarser level first").
// Corners outside the image are refused in the first try and left out in the second, so each
// pixel has two states, one per try; they are packed with two flags into one integer.
#ifndef GLVOL_ADAPTIVE_RECONSTRUCT_ANCHOR_GLSL
#define GLVOL_ADAPTIVE_RECONSTRUCT_ANCHOR_GLSL

const int KNOWN = 0;    // value available
const int ABSENT = 1;   // background (or outside, when allowed): weight 0
const int MISSING = 2;  // not traced and not constructible: a cell with this corner cannot be used

const int ANCHOR_TRACED = 16;      // the pixel's ray was traced (its anchor is its colour)
const int ANCHOR_BACKGROUND = 32;  // no ray meets the scene there

int packAnchor(int stateInside, int stateOutsideAllowed) { return stateInside | (stateOutsideAllowed << 2); }

int anchorState(int code, bool allowOutside) { return allowOutside ? (code >> 2) & 3 : code & 3; }

#endif
