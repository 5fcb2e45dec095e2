#version 430
// Depth peeling, layer kernel (one dispatch per layer, one invocation per pixel, 8x8 tiles):
// ray casts the segment from the end of the previous layer (PeelRay.tPrevious) to this layer's
// front, then crosses this layer's group of coincident fragments: the same segment compositing
// (lib/segment.glsl) and group crossing (lib/segment_walk.glsl) as the fragment-list kernel,
// state restored from and saved to PeelRay between layers.
//
// Reads defines: NUM_LEAVES, NUM_VOLUMES, HAS_CSG, NUM_CSG_NODES, HAS_MATERIALS, HAS_SURFACES,
//   HAS_VOLUME_SHADING, NUM_LIGHTS, MODE_MIP, ORTHOGRAPHIC, ACTIVE_SLOTS, TF_TABLE_SIZE,
//   GROUP_EPSILON_ABS, GROUP_EPSILON_REL, PEEL_GROUP_CAPACITY.
// Uniforms: see the included libraries, plus viewportSize, firstLayer, lastLayer.

layout(local_size_x = TILE_SIZE, local_size_y = TILE_SIZE) in;

#include "depthpeel/peel_state.glsl"
#include "lib/camera.glsl"
#include "lib/csg.glsl"
#include "lib/segment.glsl"
#include "lib/segment_walk.glsl"

layout(std430, binding = BINDING_RAY_STATS) coherent buffer PeelStats {
    uint statSamples;              // volume sample steps taken
    uint statGroupOverflowPixels;  // pixel-layers whose group outgrew PEEL_GROUP_CAPACITY (frame repeated)
    uint statCappedPixels;         // pixels with fragments left after the last allowed layer
    uint statMaxLayers;            // largest number of layers of a pixel
    uint statFragments;            // fragments crossed
    uint statLargestGroup;         // most fragments of one pixel-layer group (the record size a repeat needs)
};

layout(rgba32f, binding = IMAGE_UNIT_OUTPUT) uniform writeonly image2D outputImage;

uniform uvec2 viewportSize;
uniform bool firstLayer;  // pixels without any fragment write their (empty) result once
uniform bool lastLayer;   // the layer cap: pixels that still have a next layer are counted

// Sorts this layer's group record in place by (leaf, t, meta): the surfaces of a group go in leaf
// order (lib/segment_walk.glsl), whatever the order of the coincident fragments' t and of their
// delivery by the rasterizer; returns its size.
bool groupBefore(float tA, uint metaA, float tB, uint metaB) {
    uint leafA = fragmentLeaf(metaA), leafB = fragmentLeaf(metaB);
    return leafA != leafB ? leafA < leafB : (tA != tB ? tA < tB : metaA < metaB);
}

uint sortGroup(uint p) {
    uint size = min(peelGroups[p].count, uint(PEEL_GROUP_CAPACITY));
    for (uint g = 1u; g < size; ++g) {
        float t = peelGroups[p].t[g];
        uint meta = peelGroups[p].meta[g];
        uint normal = peelGroups[p].normal[g];
        uint j = g;
        while (j > 0u && groupBefore(t, meta, peelGroups[p].t[j - 1u], peelGroups[p].meta[j - 1u])) {
            peelGroups[p].t[j] = peelGroups[p].t[j - 1u];
            peelGroups[p].meta[j] = peelGroups[p].meta[j - 1u];
            peelGroups[p].normal[j] = peelGroups[p].normal[j - 1u];
            --j;
        }
        peelGroups[p].t[j] = t;
        peelGroups[p].meta[j] = meta;
        peelGroups[p].normal[j] = normal;
    }
    return size;
}

// Crosses this layer's group (lib/segment_walk.glsl) and returns the t of its last fragment.
float crossLayerGroup(inout RayState s, Ray ray, uint p, uint size, float tFront) {
    float tLast = tFront;
    beginGroup();
    for (uint g = 0u; g < size; ++g) {
        crossFragment(peelGroups[p].meta[g]);
        tLast = max(tLast, peelGroups[p].t[g]);
    }
    endGroupCrossing();
#if GROUP_SURFACES
    // Sorted by leaf: a leaf's first fragment comes first, and groupSurface draws an item once.
    for (uint g = 0u; g < size; ++g) groupSurface(s, ray, peelGroups[p].t[g], peelGroups[p].meta[g], peelGroups[p].normal[g]);
#endif
    return tLast;
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= viewportSize.x || pixel.y >= viewportSize.y) return;
    uint p = pixel.y * viewportSize.x + pixel.x;
    uint frontKey = peelDepths[p].front;
    if (frontKey == PEEL_NONE) {
        if (firstLayer) imageStore(outputImage, ivec2(pixel), vec4(0.0));
        return;
    }
    Ray ray = cameraRay(vec2(pixel) + 0.5);

    // Restore the ray: colour, transmittance, inside state, MIP maximum (the empty ray at the
    // first layer of the pixel).
    uint layers = peelRays[p].layers;
    vec4 colorTransmittance = layers == 0u ? vec4(0.0, 0.0, 0.0, 1.0) : peelRays[p].colorTransmittance;
    RayState s = RayState(colorTransmittance.rgb, colorTransmittance.a, 0u);
    for (int i = 0; i < NUM_LEAVES; ++i) insideCount[i] = peelRays[p].inside[i];
    evaluateCsg();
#if MODE_MIP
    MipState mip = layers == 0u ? MipState(-1.0, -1) : MipState(peelRays[p].mipU, peelRays[p].mipLeaf);
#endif
    float tPrevious = layers == 0u ? 0.0 : peelRays[p].tPrevious;
    float tFront = uintBitsToFloat(frontKey);

    // The segment up to this layer, then this layer's group.
    bool finished = false;
#if MODE_MIP
    mipSegment(mip, s, ray, tPrevious, tFront);
#else
    integrateSegment(s, ray, tPrevious, tFront);
    finished = rayTerminated(s);
#endif
    uint groupCount = peelGroups[p].count;
    if (!finished) {
        uint size = sortGroup(p);
        tPrevious = crossLayerGroup(s, ray, p, size, tFront);
        if (groupCount > uint(PEEL_GROUP_CAPACITY)) atomicAdd(statGroupOverflowPixels, 1u);
        atomicMax(statLargestGroup, groupCount);
        atomicAdd(statFragments, size);
#if HAS_SURFACES && !MODE_MIP
        finished = rayTerminated(s);
#endif
    }

    // Hand over to the next layer: a terminated ray has none.
    uint nextKey = finished ? PEEL_NONE : peelDepths[p].next;
    if (lastLayer && nextKey != PEEL_NONE) atomicAdd(statCappedPixels, 1u);
    peelDepths[p] = PeelDepth(nextKey, PEEL_NONE);
    peelGroups[p].count = 0u;
    ++layers;
    peelRays[p].colorTransmittance = vec4(s.color, s.transmittance);
    peelRays[p].tPrevious = tPrevious;
    peelRays[p].layers = layers;
    for (int i = 0; i < NUM_LEAVES; ++i) peelRays[p].inside[i] = insideCount[i];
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
