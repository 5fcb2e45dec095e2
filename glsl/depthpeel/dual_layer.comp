#version 430
// Dual depth peeling, layer kernel (one dispatch per pass, one invocation per pixel, 8x8 tiles).
// The compositing stays front to back along each ray with the fragment-list walk's exact rules
// (docs/rendering-model.md, "Dual depth peeling"):
//   - while fragments remain between this pass's front group and back chunk, the pixel ray casts
//     the segment up to the front group and crosses the group, as depthpeel/layer.comp does; the
//     back chunk waits on the pixel's back stack (DualBack);
//   - once nothing remains between (the front and the back met), the last front group and the
//     whole back stack are every fragment left behind the ray's position: they are sorted by t
//     and walked like the fragment-list kernel walks its sorted list, grouping from each group's
//     first fragment, so groups that straddle a front group and a back chunk come out whole.
// Segments, group crossings, CSG and surfaces are the GLSL of the fragment-list kernel
// (lib/segment.glsl, lib/segment_walk.glsl); the ray state is restored from and saved to PeelRay
// between passes (depthpeel/peel_state.glsl).
//
// Reads defines: those of depthpeel/layer.comp, plus DUAL_BACK_CAPACITY.
// Uniforms: see the included libraries, plus viewportSize, firstLayer, lastLayer.

layout(local_size_x = TILE_SIZE, local_size_y = TILE_SIZE) in;

#include "depthpeel/dual_state.glsl"
#include "lib/camera.glsl"
#include "lib/csg.glsl"
#include "lib/segment.glsl"
#include "lib/segment_walk.glsl"

layout(std430, binding = BINDING_RAY_STATS) coherent buffer DualStats {
    uint statSamples;              // volume sample steps taken
    uint statGroupOverflowPixels;  // pixel-passes whose front group outgrew PEEL_GROUP_CAPACITY (frame repeated)
    uint statCappedPixels;         // pixels with fragments left between front and back after the last pass
    uint statMaxLayers;            // largest number of groups walked at a pixel
    uint statFragments;            // fragments crossed
    uint statLargestGroup;         // most fragments of one front group (the record size a repeat needs)
    uint statBackOverflowPixels;   // pixel-passes whose back stack outgrew DUAL_BACK_CAPACITY (frame repeated)
    uint statLargestBack;          // most back fragments of a pixel (the stack size a repeat needs)
};

layout(rgba32f, binding = IMAGE_UNIT_OUTPUT) uniform writeonly image2D outputImage;

uniform uvec2 viewportSize;
uniform bool firstLayer;  // pixels without any fragment write their (empty) result once
uniform bool lastLayer;   // the layer cap: pixels whose front and back have not met are counted

// The tail of pixel p: its front group (PeelGroup, entries [0, g)), then its back stack
// (DualBack, entries [g, g + back count)), addressed as one array.
float tailT(uint p, uint g, uint i) { return i < g ? peelGroups[p].t[i] : dualBacks[p].t[i - g]; }
uint tailMeta(uint p, uint g, uint i) { return i < g ? peelGroups[p].meta[i] : dualBacks[p].meta[i - g]; }
uint tailNormal(uint p, uint g, uint i) { return i < g ? peelGroups[p].normal[i] : dualBacks[p].normal[i - g]; }

void tailStore(uint p, uint g, uint i, float t, uint meta, uint normal) {
    if (i < g) {
        peelGroups[p].t[i] = t;
        peelGroups[p].meta[i] = meta;
        peelGroups[p].normal[i] = normal;
    } else {
        dualBacks[p].t[i - g] = t;
        dualBacks[p].meta[i - g] = meta;
        dualBacks[p].normal[i - g] = normal;
    }
}

// The walk order (t, meta); within a group the surface order of depthpeel/layer.comp (leaf, t, meta).
bool tailBefore(float tA, uint metaA, float tB, uint metaB, bool byLeaf) {
    uint leafA = fragmentLeaf(metaA), leafB = fragmentLeaf(metaB);
    if (byLeaf && leafA != leafB) return leafA < leafB;
    return tA != tB ? tA < tB : metaA < metaB;
}

// Insertion sort of the tail entries [begin, end) in place.
void sortTail(uint p, uint g, uint begin, uint end, bool byLeaf) {
    for (uint k = begin + 1u; k < end; ++k) {
        float t = tailT(p, g, k);
        uint meta = tailMeta(p, g, k);
        uint normal = tailNormal(p, g, k);
        uint j = k;
        while (j > begin && tailBefore(t, meta, tailT(p, g, j - 1u), tailMeta(p, g, j - 1u), byLeaf)) {
            tailStore(p, g, j, tailT(p, g, j - 1u), tailMeta(p, g, j - 1u), tailNormal(p, g, j - 1u));
            --j;
        }
        tailStore(p, g, j, t, meta, normal);
    }
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= viewportSize.x || pixel.y >= viewportSize.y) return;
    uint p = pixel.y * viewportSize.x + pixel.x;
    uint frontKey = dualDepths[p].front;
    if (frontKey == PEEL_NONE) {
        if (firstLayer) imageStore(outputImage, ivec2(pixel), vec4(0.0));
        return;
    }
    Ray ray = cameraRay(vec2(pixel) + 0.5);

    // Restore the ray (the empty ray before the pixel's first group).
    uint layers = peelRays[p].layers;
    vec4 colorTransmittance = layers == 0u ? vec4(0.0, 0.0, 0.0, 1.0) : peelRays[p].colorTransmittance;
    RayState s = RayState(colorTransmittance.rgb, colorTransmittance.a, 0u);
    for (int i = 0; i < NUM_LEAVES; ++i) insideCount[i] = peelRays[p].inside[i];
    evaluateCsg();
#if MODE_MIP
    MipState mip = layers == 0u ? MipState(-1.0, -1) : MipState(peelRays[p].mipU, peelRays[p].mipLeaf);
#endif
    float tPrevious = layers == 0u ? 0.0 : peelRays[p].tPrevious;

    // This pass walks the front group alone, or, when the front and the back met, the front
    // group and the back stack together.
    uint nextKey = dualDepths[p].nextFront;
    bool met = nextKey == PEEL_NONE;
    uint groupCount = peelGroups[p].count;
    uint backCount = dualBacks[p].count;
    uint g = min(groupCount, uint(PEEL_GROUP_CAPACITY));
    uint n = g + (met ? min(backCount, uint(DUAL_BACK_CAPACITY)) : 0u);
    sortTail(p, g, 0u, n, false);

    // The fragment-list walk (glsl/fraglist/raycast.comp) over the sorted entries: segment up to
    // a group's first fragment, then every fragment within the group tolerance of it.
    bool finished = false;
    uint crossed = 0u;
    uint i = 0u;
    while (i < n) {
        float tGroup = tailT(p, g, i);
#if MODE_MIP
        mipSegment(mip, s, ray, tPrevious, tGroup);
#else
        integrateSegment(s, ray, tPrevious, tGroup);
        if (rayTerminated(s)) {
            finished = true;
            break;
        }
#endif
        float tolerance = groupTolerance(tGroup);
        uint end = i;
        beginGroup();
        while (end < n && tailT(p, g, end) - tGroup <= tolerance) {
            crossFragment(tailMeta(p, g, end));
            tPrevious = tailT(p, g, end);
            ++end;
        }
        endGroupCrossing();
#if GROUP_SURFACES
        // The group's surfaces in leaf order (lib/segment_walk.glsl).
        sortTail(p, g, i, end, true);
        for (uint k = i; k < end; ++k) groupSurface(s, ray, tailT(p, g, k), tailMeta(p, g, k), tailNormal(p, g, k));
#endif
        crossed += end - i;
        ++layers;
        i = end;
#if GROUP_SURFACES
        if (rayTerminated(s)) {
            finished = true;
            break;
        }
#endif
    }
    if (groupCount > uint(PEEL_GROUP_CAPACITY)) atomicAdd(statGroupOverflowPixels, 1u);
    if (backCount > uint(DUAL_BACK_CAPACITY)) atomicAdd(statBackOverflowPixels, 1u);
    atomicMax(statLargestGroup, groupCount);
    atomicMax(statLargestBack, backCount);
    atomicAdd(statFragments, crossed);

    // Hand over to the next pass: a terminated or fully walked ray has none. A capped pixel keeps
    // its unwalked back stack out of the image: the image is the front part of the ray.
    if (finished || met) nextKey = PEEL_NONE;
    if (lastLayer && nextKey != PEEL_NONE) atomicAdd(statCappedPixels, 1u);
    dualDepths[p] = DualDepth(nextKey, dualDepths[p].nextBack, PEEL_NONE, DUAL_NO_BACK);
    peelGroups[p].count = 0u;
    peelRays[p].colorTransmittance = vec4(s.color, s.transmittance);
    peelRays[p].tPrevious = tPrevious;
    peelRays[p].layers = layers;
    for (int k = 0; k < NUM_LEAVES; ++k) peelRays[p].inside[k] = insideCount[k];
#if MODE_MIP
    peelRays[p].mipU = mip.u;
    peelRays[p].mipLeaf = mip.leaf;
    imageStore(outputImage, ivec2(pixel), mipColor(mip));
#else
    imageStore(outputImage, ivec2(pixel), vec4(s.color, 1.0 - s.transmittance));
#endif
    atomicMax(statMaxLayers, layers);
    atomicAdd(statSamples, s.samples);
}
