// Separable TFs of registered volumes, the AND rule (thesis 8.1, Fig. 8.3; glvol/scene/separable.py).
// The volume leaves of an AND group are classified together per sample: each leaf's TF gives
// colour c_i and extinction tau_i = -ln(1 - alpha_i) per the group's common unit distance; the
// sample passes the colour test when every leaf of the group is active, every alpha_i > 0 and
//     max( max over channels of (max_i c_i - min_i c_i),  1 - min alpha / max alpha ) <= similarity,
// and then contributes once: opacity min alpha_i (extinction min sigma_i) and the
// extinction-weighted colour sum sigma_i s_i / sum sigma_i, s_i the leaf's sample colour (c_i, or
// c_i Phong-shaded for a shaded leaf: the test compares TF colours, shading applies after it).
// A failing sample gets nothing from the group. The float64 definition is
// glvol.tf.SeparableTF.evaluate (glvol.tf.separable.combine).
//
// segment.glsl feeds a grouped leaf's sample to separableAdd instead of its own sums and adds the
// groups' results with separableResolve before each composite step.
//
// Reads defines: NUM_SEPARABLE_GROUPS (>= 1; default 1).
// Uniforms: separableSimilarity[g] (the tolerance), separableLeafCount[g] (leaves in group g).
#ifndef GLVOL_SEPARABLE_TF_GLSL
#define GLVOL_SEPARABLE_TF_GLSL

#ifndef NUM_SEPARABLE_GROUPS
#define NUM_SEPARABLE_GROUPS 1
#endif

uniform float separableSimilarity[NUM_SEPARABLE_GROUPS];
uniform int separableLeafCount[NUM_SEPARABLE_GROUPS];

// One group's classifications at the current sample.
struct SeparableSample {
    int count;        // leaves of the group sampled (active) at this sample
    float tauMin;     // extinction in units of 1/unit_distance: min and max (alpha is monotone in it)
    float tauMax;
    float sigmaMin;   // extinction per mm of the least opaque leaf
    float sigma;      // sum sigma_i
    vec3 emission;    // sum sigma_i s_i (sample colours, shaded where the leaf is)
    vec3 colorMin;
    vec3 colorMax;
};

SeparableSample separableSamples[NUM_SEPARABLE_GROUPS];
bool separableReady = false;  // the array is emptied on first use (a global takes only constant initializers)

SeparableSample separableEmpty() {
    return SeparableSample(0, 3.0e38, 0.0, 0.0, 0.0, vec3(0.0), vec3(3.0e38), vec3(-3.0e38));
}

void separableEnsure() {
    if (separableReady) return;
    for (int g = 0; g < NUM_SEPARABLE_GROUPS; ++g) separableSamples[g] = separableEmpty();
    separableReady = true;
}

// One grouped leaf's TF colour c, its sample colour shaded (c where unshaded) and extinction
// sigma (1/mm; sigma / unitInverse = tau).
void separableAdd(int group, vec3 c, vec3 shaded, float sigma, float unitInverse) {
    separableEnsure();
    SeparableSample p = separableSamples[group];
    float tau = sigma / unitInverse;
    p.count += 1;
    if (tau < p.tauMin) { p.tauMin = tau; p.sigmaMin = sigma; }
    p.tauMax = max(p.tauMax, tau);
    p.sigma += sigma;
    p.emission += sigma * shaded;
    p.colorMin = min(p.colorMin, c);
    p.colorMax = max(p.colorMax, c);
    separableSamples[group] = p;
}

// alpha = 1 - exp(-tau) without float32's cancellation at small tau.
float separableAlpha(float tau) {
    return tau < 1.0e-3 ? tau * (1.0 - tau * (0.5 - tau / 6.0)) : 1.0 - exp(-tau);
}

// Adds every passing group's sample to the sums and empties the groups for the next sample.
void separableResolve(inout float sigma, inout vec3 emission) {
    separableEnsure();
    for (int g = 0; g < NUM_SEPARABLE_GROUPS; ++g) {
        SeparableSample p = separableSamples[g];
        if (p.count == separableLeafCount[g] && p.tauMin > 0.0) {
            vec3 spread = p.colorMax - p.colorMin;
            float colorGap = max(spread.r, max(spread.g, spread.b));
            float alphaGap = 1.0 - separableAlpha(p.tauMin) / separableAlpha(p.tauMax);
            if (max(colorGap, alphaGap) <= separableSimilarity[g]) {
                sigma += p.sigmaMin;
                emission += p.sigmaMin * (p.emission / p.sigma);
            }
        }
        separableSamples[g] = separableEmpty();
    }
}

#endif
