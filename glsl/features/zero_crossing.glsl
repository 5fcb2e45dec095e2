// Zero crossing of a linearly interpolated per-corner value on a face, as
// glvol.features.lines._zero_crossings: a face crosses when one or two corner values are > 0 (zero
// counts as negative); the lone corner is the one whose sign differs, the other corners follow it
// cyclically, and endpoint i lies at (1 - t_i) X[lone] + t_i X[other_i], t_i = f_lone / (f_lone - f_other_i).

struct Crossing {
    bool found;
    int lone;
    ivec2 other;
    vec2 t;
};

Crossing zeroCrossing(vec3 f) {
    Crossing c;
    bvec3 positive = greaterThan(f, vec3(0.0));
    int count = int(positive.x) + int(positive.y) + int(positive.z);
    c.found = count == 1 || count == 2;
    c.lone = 0;
    c.other = ivec2(1, 2);
    c.t = vec2(0.0);
    if (!c.found) return c;
    bool loneSign = count == 1;
    c.lone = positive[0] == loneSign ? 0 : (positive[1] == loneSign ? 1 : 2);
    c.other = ivec2((c.lone + 1) % 3, (c.lone + 2) % 3);
    float fl = f[c.lone];
    c.t = vec2(fl / (fl - f[c.other.x]), fl / (fl - f[c.other.y]));
    return c;
}

// The value at endpoint i of per-corner scalars x.
float crossingValue(Crossing c, int i, vec3 x) {
    return (1.0 - c.t[i]) * x[c.lone] + c.t[i] * x[c.other[i]];
}

// The point at endpoint i of the face's corners p.
vec3 crossingPoint(Crossing c, int i, vec3 p[3]) {
    return (1.0 - c.t[i]) * p[c.lone] + c.t[i] * p[c.other[i]];
}
