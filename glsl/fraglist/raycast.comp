#version 430
// Resolve and ray cast (thesis 3.2.2-3.2.3): one invocation per entry of a pixel list, 64
// entries (an 8x8 tile for a full frame) per work group. Per pixel: sort the fragments, derive
// the inside state at the ray start from the whole list, then walk the homogeneous segments,
// crossing coincident fragments as one group, evaluating CSG, sampling and compositing.
//
// Reads defines: NUM_LEAVES, NUM_VOLUMES, HAS_CSG, NUM_CSG_NODES, HAS_MATERIALS, HAS_SURFACES,
//   HAS_VOLUME_SHADING, NUM_LIGHTS, MODE_MIP, MAX_FRAGMENTS, EXACT_FRAGMENTS, ORTHOGRAPHIC,
//   TF_TABLE_SIZE, GROUP_EPSILON_ABS, GROUP_EPSILON_REL.
// Uniforms: see the included libraries, plus pixelCount and viewportWidth.

layout(local_size_x = RAY_GROUP_SIZE) in;

#include "lib/fragment_list.glsl"
#include "lib/fragment_sort.glsl"
#include "lib/camera.glsl"
#include "lib/csg.glsl"
#include "lib/segment.glsl"
#include "lib/segment_walk.glsl"

layout(std430, binding = BINDING_PIXELS) readonly buffer PixelList {
    uint pixelList[];  // x | y << 16, GL window coordinates
};

layout(std430, binding = BINDING_RAY_STATS) coherent buffer RayStats {
    uint statOverflowPixels;  // pixels with more than MAX_FRAGMENTS fragments
    uint statMaxDepth;        // largest fragment count of a pixel
    uint statSamples;         // volume sample steps taken
    uint statFragments;       // fragments read
};

layout(rgba32f, binding = IMAGE_UNIT_OUTPUT) uniform writeonly image2D outputImage;

uniform uint pixelCount;
uniform uint viewportWidth;

void main() {
    uint id = gl_GlobalInvocationID.x;
    if (id >= pixelCount) return;
    uint packedPixel = pixelList[id];
    uvec2 pixel = uvec2(packedPixel & 0xFFFFu, packedPixel >> 16);
    Ray ray = cameraRay(vec2(pixel) + 0.5);

    FragmentCursor cursor;
    uint total = loadFragments(fragmentHeads[pixel.y * viewportWidth + pixel.x], cursor);
    atomicMax(statMaxDepth, total);
    atomicAdd(statFragments, total);
    if (total > uint(MAX_FRAGMENTS) && EXACT_FRAGMENTS == 0) atomicAdd(statOverflowPixels, 1u);

    RayState s = emptyRay();
#if MODE_MIP
    MipState mip = MipState(-1.0, -1);
#endif
    evaluateCsg();
    float tPrevious = 0.0;
    float t;
    uint node;
    bool pending = nextFragment(cursor, t, node);
    while (pending) {
        // The segment up to the next fragment; after the last one every leaf is outside.
#if MODE_MIP
        mipSegment(mip, s, ray, tPrevious, t);
#else
        integrateSegment(s, ray, tPrevious, t);
        if (rayTerminated(s)) break;
#endif
        // Cross all fragments within the group tolerance of the group's first fragment together,
        // so coincident faces of different leaves (A - A, A u A) switch the inside state at once,
        // however many there are. The group is walked twice: crossing, then its surfaces.
        float tGroup = t;
        float tolerance = groupTolerance(tGroup);
#if GROUP_SURFACES
        FragmentCursor groupCursor = cursor;  // replays the group for its surfaces
        uint groupNode = node;
#endif
        uint groupSize = 0u;
        beginGroup();
        while (pending && t - tGroup <= tolerance) {
            crossFragment(fragmentNodes[node].meta);
            ++groupSize;
            tPrevious = t;
            pending = nextFragment(cursor, t, node);
        }
        endGroupCrossing();
#if GROUP_SURFACES
        // The group's surfaces in leaf order, not in the order of their t (coincident faces: a
        // matter of rounding): each replay finds the first fragment of the next leaf in the group.
        int lastLeaf = -1;
        for (uint replays = 0u; replays < groupSize; ++replays) {
            FragmentCursor replay = groupCursor;
            float tReplay = tGroup;
            uint nodeReplay = groupNode;
            int nextLeaf = NUM_LEAVES;
            float tSurface = tGroup;
            uint surfaceNode = groupNode;
            for (uint g = 0u; g < groupSize; ++g) {
                if (g > 0u) nextFragment(replay, tReplay, nodeReplay);
                int leaf = int(fragmentLeaf(fragmentNodes[nodeReplay].meta));
                if (leaf > lastLeaf && leaf < nextLeaf) {
                    nextLeaf = leaf;
                    tSurface = tReplay;
                    surfaceNode = nodeReplay;
                }
            }
            if (nextLeaf == NUM_LEAVES) break;
            groupSurface(s, ray, tSurface, fragmentNodes[surfaceNode].meta, fragmentNodes[surfaceNode].normal);
            lastLeaf = nextLeaf;
        }
        if (rayTerminated(s)) break;
#endif
    }
#if MODE_MIP
    imageStore(outputImage, ivec2(pixel), mipColor(mip));
#else
    imageStore(outputImage, ivec2(pixel), vec4(s.color, 1.0 - s.transmittance));
#endif
    atomicAdd(statSamples, s.samples);
}
