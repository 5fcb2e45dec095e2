// GPU feature lines: the extracted segments, LINE_KINDS regions of lineCapacity segments each
// (kind k's at k * lineCapacity), the per-kind count of segments requested (atomic; it may exceed the
// capacity: the host reports the overflow), and the per-kind indirect draw commands
// (glDrawArraysIndirect: 2 vertices per kept segment) that glsl/features/segments.vert draws.

struct LineSegment {
    vec3 p0;         // first endpoint, mesh (object) units
    uint face;       // index of the face (into Curvature.faces) it lies on
    vec3 p1;         // second endpoint
    float strength;  // as glvol.features.lines.LineSet.strength
};

struct LineDrawCommand {
    uint count;
    uint instanceCount;
    uint first;
    uint baseInstance;
};

layout(std430, binding = BINDING_LINE_SEGMENTS) buffer LineSegments { LineSegment lineSegments[]; };
layout(std430, binding = BINDING_LINE_COUNTERS) buffer LineCounters { uint lineRequested[LINE_KINDS]; };
layout(std430, binding = BINDING_LINE_COMMANDS) buffer LineCommands { LineDrawCommand lineCommands[LINE_KINDS]; };
