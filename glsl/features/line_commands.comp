#version 430
// GPU feature lines: after glsl/features/lines.comp, the indirect draw command of each kind: 2 vertices
// per kept segment (at most lineCapacity), starting at the kind's region; the requested counts stay for
// the host's overflow report. Uniforms: lineCapacity.

layout(local_size_x = LINE_KINDS) in;

#include "features/line_records.glsl"

uniform uint lineCapacity;

void main() {
    uint kind = gl_LocalInvocationID.x;
    uint kept = min(lineRequested[kind], lineCapacity);
    lineCommands[kind] = LineDrawCommand(2u * kept, 1u, 2u * kind * lineCapacity, 0u);
}
