// Square/diamond sampling pattern (thesis 4.3.3, Fig. 4.3) in image coordinates: x = column,
// y = row of the image as the host uploads it (row 0 first). Level 0 is every COARSE_SPACING-th
// pixel in both directions (a square lattice); level 2i+1 adds the centres of the squares of
// spacing s_i = COARSE_SPACING >> i (a diamond lattice results), level 2i+2 the centres of those
// diamonds (the square lattice of spacing s_i / 2). The finest level, 2 log2(COARSE_SPACING),
// completes every pixel. Lattice k is the union of levels 0..k. glvol/adaptive/pattern.py is the
// host twin of these functions.
// Defines: COARSE_SPACING (a power of two, default 8).
#ifndef GLVOL_ADAPTIVE_PATTERN_GLSL
#define GLVOL_ADAPTIVE_PATTERN_GLSL

#ifndef COARSE_SPACING
#define COARSE_SPACING 8
#endif

// Spacings are powers of two, so divisions are shifts (>> of a signed int rounds towards -inf,
// which is the floor division the cells of negative coordinates need) and remainders are masks.
int coarseShift() { return findLSB(COARSE_SPACING); }

int patternFinestLevel() { return 2 * coarseShift(); }

// Level of pixel p (p >= 0).
int patternLevel(ivec2 p) {
    if (((p.x | p.y) & (COARSE_SPACING - 1)) == 0) return 0;
    int level = 1;
    for (int h = COARSE_SPACING / 2; h >= 1; h /= 2) {
        // The square lattice of spacing 2h is complete here (levels below `level`).
        ivec2 m = p & (2 * h - 1);
        if (m.x == h && m.y == h) return level;                               // square centre
        if ((m.x == h && m.y == 0) || (m.x == 0 && m.y == h)) return level + 1;  // diamond centre
        level += 2;
    }
    return level;  // not reached for p >= 0
}

// Half-spacing of the lattice a level-m point (m >= 1) was added to: its parents lie at
// (+-h, +-h) (odd m: square centres) or (+-h, 0), (0, +-h) (even m: diamond centres).
int parentOffset(int m) { return COARSE_SPACING >> ((m - 1) / 2 + 1); }

// The cell of lattice k that contains p: four corners and their bilinear weights. Even k: a
// square of spacing s = COARSE_SPACING >> (k / 2), bilinear in (x, y). Odd k: a diamond with
// half-diagonal h = COARSE_SPACING >> ((k - 1) / 2 + 1), bilinear in the rotated coordinates
// u = (x + y) / 2h, v = (x - y) / 2h, whose integer points are the lattice (x = h (u + v),
// y = h (u - v)).
void latticeCell(ivec2 p, int k, out ivec2 corner[4], out float weight[4]) {
    vec2 f;
    if (k % 2 == 0) {
        int shift = coarseShift() - k / 2;  // s = 2^shift
        int s = 1 << shift;
        ivec2 c0 = (p >> shift) << shift;
        f = vec2(p - c0) / float(s);
        corner[0] = c0;
        corner[1] = c0 + ivec2(s, 0);
        corner[2] = c0 + ivec2(0, s);
        corner[3] = c0 + ivec2(s, s);
    } else {
        int shift = coarseShift() - (k - 1) / 2;  // 2h = 2^shift
        int h = 1 << (shift - 1);
        int a = p.x + p.y, b = p.x - p.y;
        int u0 = a >> shift, v0 = b >> shift;
        f = vec2(a - (u0 << shift), b - (v0 << shift)) / float(2 * h);
        corner[0] = h * ivec2(u0 + v0, u0 - v0);
        corner[1] = h * ivec2(u0 + 1 + v0, u0 + 1 - v0);
        corner[2] = h * ivec2(u0 + v0 + 1, u0 - v0 - 1);
        corner[3] = h * ivec2(u0 + v0 + 2, u0 - v0);
    }
    weight[0] = (1.0 - f.x) * (1.0 - f.y);
    weight[1] = f.x * (1.0 - f.y);
    weight[2] = (1.0 - f.x) * f.y;
    weight[3] = f.x * f.y;
}

#endif
