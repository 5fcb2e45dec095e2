"""Layout constants shared by Python and GLSL, defined once here.

The program assembler emits each constant as a ``#define`` into every program
whose source mentions it (style point 4: binding points, work-group sizes and
record flags are never written twice).

The records the host packs for the shaders have one numpy structured dtype each
(:data:`RECORDS`): field order, offsets and size follow the GLSL struct of the
same name under its block's layout rule; ``tests/test_records.py`` parses the
GLSL structs and checks that they agree.
"""
import numpy as np

from ..scene.transfer import TABLE_SIZE

#: Shader storage buffer binding points.
BINDINGS = {
    "BINDING_FRAGMENT_HEADS": 0,  # uint per pixel: index of the newest node, or FRAGMENT_NIL
    "BINDING_FRAGMENT_NODES": 1,  # FragmentNode pool
    "BINDING_FRAGMENT_COUNTER": 2,  # uint: nodes requested this frame (may exceed capacity)
    "BINDING_LEAVES": 3,  # LeafRecord per leaf
    "BINDING_CSG": 4,  # CSG nodes and children
    "BINDING_PIXELS": 5,  # packed pixel list the ray kernel processes
    "BINDING_RAY_STATS": 6,  # RayStats counters
    "BINDING_LIGHTS": 7,  # LightRecord per light (a uniform-block binding point)
    "BINDING_PEEL_RAYS": 8,  # depth peeling: PeelRay per pixel (ray state between layers)
    "BINDING_PEEL_DEPTHS": 9,  # depth peeling: PeelDepth per pixel (this layer's and the next layer's depth)
    "BINDING_PEEL_GROUPS": 10,  # depth peeling: PeelGroup per pixel (this layer's coincident fragments)
    "BINDING_BRICK_RANGES": 11,  # empty-space skipping: (min, max) normalized value per brick
    "BINDING_BRICK_FULL": 12,  # empty-space skipping: uint per brick, 1 = not fully transparent
    "BINDING_TF_NONZERO": 13,  # empty-space skipping: prefix counts of non-zero TF extinction entries
    "BINDING_BOUNDARY_VERTICES": 14,  # empty-space skipping: generated boundary quads (position, normal)
    "BINDING_BOUNDARY_COUNTER": 15,  # empty-space skipping: uint, quads generated
    "BINDING_DRR_IMAGE": 16,  # DRR: float per pixel, line integral I = d sum mu (glsl/drr/drr.comp)
    "BINDING_DRR_MASK": 17,  # DRR: float per pixel, 1 in Omega (the ray meets the volume box), else 0
    "BINDING_DRR_TARGET": 18,  # DRR similarity: float per pixel, the X-ray image J
    "BINDING_DRR_SEED": 19,  # DRR similarity: float per pixel, dE/dI (the adjoint kernel's seed d_drr)
    "BINDING_NCC_PARTIALS": 20,  # DRR similarity: NCC_SUM_COUNT floats per work group (glsl/drr/ncc_sums.comp)
    "BINDING_ADAPTIVE_UNRESOLVED": 21,  # adaptive reconstruction: uint, pixels no complete cell covers
    "BINDING_ACCESS_ELEMENTS": 22,  # path safety: SurfaceElement per target surface element (glsl/access/elements.glsl)
    "BINDING_ACCESS_SUMS": 23,  # path safety: AccessSums per output voxel of a chunk (glsl/access/sums.glsl)
    "BINDING_ACCESS_VOXELS": 24,  # path safety, voxel-list mode: uint output-voxel index per invocation
    "BINDING_BVH_NODES": 25,  # secondary rays: BvhNode per BVH node (glsl/lib/bvh.glsl, glvol/render/bvh.py)
    "BINDING_BVH_TRIANGLES": 26,  # secondary rays: BvhTriangle per boundary triangle, world space
    "BINDING_BVH_STATS": 27,  # secondary rays: BvhStats counters (glsl/lib/ray_hits.glsl)
    "BINDING_BVH_QUERY_RAYS": 28,  # BVH query kernel: (origin, t_max, direction, 0) per ray (glsl/bvh/ray_hits.comp)
    "BINDING_BVH_QUERY_HITS": 29,  # BVH query kernel: MAX_RAY_HITS FragmentNode per ray
    "BINDING_BVH_QUERY_COUNTS": 30,  # BVH query kernel: (kept, total) hits per ray
    "BINDING_OPTICS_LEAVES": 31,  # optical paths: LeafOptics per GPU leaf (glsl/optics/paths.comp)
    "BINDING_OPTICS_RAYS": 32,  # optical paths: (origin, 0, direction, 0) per ray
    "BINDING_OPTICS_OUTPUTS": 33,  # optical paths: PATH_OUTPUTS PathOutput per ray
    "BINDING_OPTICS_SUMS": 34,  # optical paths: PathSums per ray
    "BINDING_LINE_VERTICES": 35,  # GPU feature lines: LineVertex per mesh vertex (glsl/features/line_mesh.glsl)
    "BINDING_LINE_FACES": 36,  # GPU feature lines: 3 uint vertex indices per face
    "BINDING_LINE_SEGMENTS": 37,  # GPU feature lines: LineSegment, LINE_KINDS regions of capacity each
    "BINDING_LINE_COUNTERS": 38,  # GPU feature lines: uint per kind, segments requested (may exceed capacity)
    "BINDING_LINE_COMMANDS": 39,  # GPU feature lines: LineDrawCommand per kind (the indirect draw buffer)
    "BINDING_LINE_TERMS": 40,  # GPU feature lines: vec4 per vertex, this view's (n . v, II(w, w), D_w k_r, 0)
    "BINDING_DUAL_DEPTHS": 41,  # dual depth peeling: DualDepth per pixel (this pass's and the next pass's front and back)
    "BINDING_DUAL_BACKS": 42,  # dual depth peeling: DualBack per pixel (the back layers peeled so far)
}

#: Texture and image units.
UNITS = {
    "UNIT_VOLUME_ATLAS": 0,
    "UNIT_TRANSFER_TABLE": 1,
    "UNIT_GRADIENT_ATLAS": 2,  # RenderOptions.gradients = "precomputed": RGB16F gradients, the volume atlas's slots
    "IMAGE_UNIT_OUTPUT": 0,
    "UNIT_DRR_MU": 0,  # DRR: R32F 3D texture of mu (glsl/drr/drr.comp)
    "UNIT_DRR_GRADIENT": 1,  # DRR adjoint, precomputed mode: RGBA32F gradient of mu (glvol.ad.volume_gradient)
    "IMAGE_UNIT_ADAPTIVE_SOURCE": 1,  # adaptive sampling: the pass's input image (feature buffer, sparse colours)
    "IMAGE_UNIT_ADAPTIVE_TARGET": 2,  # adaptive sampling: the pass's output image
    "IMAGE_UNIT_ADAPTIVE_SEEDS": 3,  # adaptive sampling: nearest-seed coordinates (jump flooding)
    "IMAGE_UNIT_ADAPTIVE_MASK": 4,  # adaptive sampling: per-pixel state (priority, or traced / background)
    "IMAGE_UNIT_ADAPTIVE_ANCHORS": 5,  # adaptive reconstruction: anchor value per pixel (rgba32f)
    "IMAGE_UNIT_ADAPTIVE_ANCHOR_STATE": 6,  # adaptive reconstruction: packed anchor states (r32i)
    "IMAGE_UNIT_ADAPTIVE_UNRESOLVED": 7,  # adaptive reconstruction: 1 where no complete cell covers the pixel
    "UNIT_ACCESS_BLOCKING": 0,  # path safety: R32F 3D texture of the blocking value b (glsl/access/fields.glsl)
    "UNIT_ACCESS_OCCUPANCY": 1,  # path safety: R32F 3D texture of the target occupancy o
    "UNIT_ACCESS_BLOCKING_FREE": 2,  # path safety, empty-space skipping: free radius (mm) of b (glsl/access/skip.glsl)
    "UNIT_ACCESS_OCCUPANCY_FREE": 3,  # path safety, empty-space skipping: free radius (mm) of o
}

#: Work-group sizes of the compute kernels.
WORK_GROUPS = {
    "RAY_GROUP_SIZE": 64,  # one 8x8 pixel tile per work group (thesis 3.2)
    "TILE_SIZE": 8,
    "BRICK_GROUP_SIZE": 64,  # bricks (or brick-grid cells) per work group, empty-space skipping
    "ADAPTIVE_TILE": 8,  # adaptive sampling image passes: ADAPTIVE_TILE x ADAPTIVE_TILE pixels per work group
    "NCC_GROUP_SIZE": 256,  # pixels per work group of the NCC sums and the NCC seed (glsl/drr/)
    "ACCESS_GROUP_SIZE": 8,  # path safety: 8 x 8 x 8 output voxels per work group (thesis 6.3, Algorithm 4)
    "ACCESS_LIST_GROUP_SIZE": 64,  # path safety, voxel-list mode: listed output voxels per work group
    "LINE_GROUP_SIZE": 64,  # GPU feature lines: mesh faces per work group (glsl/features/lines.comp)
}

CONSTANTS = {
    "FRAGMENT_NIL": 0xFFFFFFFF,  # end of a per-pixel linked list
    "TF_TABLE_SIZE": TABLE_SIZE,  # entries per transfer-function row
    "PEEL_NONE": 0xFFFFFFFF,  # depth-peeling layer record: no (further) layer at this pixel
    "NCC_SUM_COUNT": 6,  # floats per NCC partial row: |Omega|, sum I, sum J, sum I^2, sum J^2, sum I J
    "BVH_STACK_SIZE": 64,  # secondary rays: traversal stack entries = deepest BVH level built (glvol/render/bvh.py)
    "BVH_LEAF_BIT": 0x80000000,  # BvhNode.count: the node is a leaf
    "MAX_RAY_HITS": 64,  # secondary rays: nearest hits kept per ray (glsl/lib/ray_hits.glsl)
    "OPTICS_STACK_SIZE": 32,  # optical paths: pending branches per ray (depth-first: depth limit + 1 needed)
    "PATH_OUTPUTS": 16,  # optical paths: terminal branches written per ray (more are summed, counted)
    "OPTICS_NONE": 0,  # LeafOptics.kind: the leaf does not bend rays
    "OPTICS_DIELECTRIC": 1,  # LeafOptics.kind: glass (index of refraction, Fresnel, Beer-Lambert)
    "OPTICS_MIRROR": 2,  # LeafOptics.kind: a mirror (reflectance)
    "PATH_ESCAPED": 0,  # PathOutput kind: the branch left the scene
    "PATH_DEPTH_LIMIT": 1,  # PathOutput kind: the branch reached the depth limit (its fallback)
    "LINE_KINDS": 3,  # GPU feature lines: kinds extracted per frame (glvol/features/gpu_lines.py GPU_KINDS)
    "LINE_CONTOURS": 0,  # GPU feature lines: kind index (bit of the kind mask) of the contours
    "LINE_SUGGESTIVE_CONTOURS": 1,  # ... of the suggestive contours
    "LINE_SUGGESTIVE_HIGHLIGHTS": 2,  # ... of the suggestive highlights
}

#: LeafRecord.info.x bits (glsl/lib/scene_records.glsl).
LEAF_FLAGS = {
    "LEAF_VOLUME_SHADING": 1,  # gradient-shaded volume samples (leaf.shading)
    "LEAF_SURFACE": 2,  # the boundary is drawn as a surface
    "LEAF_VOLUME": 4,  # a volume leaf (else a material leaf)
    "LEAF_EMISSION_ONLY": 8,  # glsl/lib/lighting.glsl: neither lit nor casting shadows
}

#: CsgNode.op codes (glsl/lib/csg.glsl).
CSG_OP_CODES = {
    "CSG_OP_UNION": 0,
    "CSG_OP_INTERSECTION": 1,
    "CSG_OP_DIFFERENCE": 2,  # the first child minus the others
}

# GLSL mat4 is column-major: a (4, 4) field holds the matrix's transpose (row i = column i).
#: LeafRecord per leaf, std430 storage buffer BINDING_LEAVES (glsl/lib/scene_records.glsl).
LEAF_RECORD = np.dtype([
    ("atlas_from_world", "<f4", (4, 4)),
    ("gradient_to_world", "<f4", (4, 4)),
    ("tf_map", "<f4", (4,)),
    ("atlas_texel", "<f4", (4,)),
    ("material", "<f4", (4,)),
    ("surface", "<f4", (4,)),
    ("surface_phong", "<f4", (4,)),
    ("volume_phong", "<f4", (4,)),
    ("atlas_voxel_lo", "<f4", (4,)),
    ("atlas_voxel_hi", "<f4", (4,)),
    ("info", "<i4", (4,)),
])

#: LightRecord per light, std140 uniform block BINDING_LIGHTS (glsl/lib/scene_records.glsl).
LIGHT_RECORD = np.dtype([
    ("position", "<f4", (4,)),
    ("color", "<f4", (4,)),
])

#: CsgNode per CSG node, std430 storage buffer BINDING_CSG (glsl/lib/csg.glsl).
CSG_NODE = np.dtype([
    ("op", "<i4"),
    ("first_child", "<i4"),
    ("child_count", "<i4"),
    ("parent", "<i4"),
])

#: FragmentNode per fragment, std430 storage buffer BINDING_FRAGMENT_NODES (glsl/lib/fragment_list.glsl).
FRAGMENT_NODE = np.dtype([
    ("t", "<f4"),
    ("meta", "<u4"),
    ("normal", "<u4"),
    ("next", "<u4"),
])

#: The fragment-list ray kernel's counters, std430 block RayStats at BINDING_RAY_STATS (glsl/fraglist/raycast.comp).
RAY_STATS = np.dtype([
    ("stat_overflow_pixels", "<u4"),
    ("stat_max_depth", "<u4"),
    ("stat_samples", "<u4"),
    ("stat_fragments", "<u4"),
])

#: The depth-peeling layer kernel's counters, std430 block PeelStats at BINDING_RAY_STATS (glsl/depthpeel/layer.comp).
PEEL_STATS = np.dtype([
    ("stat_samples", "<u4"),
    ("stat_group_overflow_pixels", "<u4"),
    ("stat_capped_pixels", "<u4"),
    ("stat_max_layers", "<u4"),
    ("stat_fragments", "<u4"),
    ("stat_largest_group", "<u4"),
])

#: SurfaceElement per target surface element, std430 BINDING_ACCESS_ELEMENTS (glsl/access/elements.glsl):
#: (x0, dS) and (n, 0) in world mm, mm^2; the rows of glvol.access.SurfaceElements.packed().
SURFACE_ELEMENT = np.dtype([
    ("point_area", "<f4", (4,)),
    ("normal", "<f4", (4,)),
])

#: AccessSums per output voxel, std430 BINDING_ACCESS_SUMS (glsl/access/sums.glsl): the sums every
#: path-safety value kind is finished from (glvol.access.reference's, same names).
ACCESS_SUMS = np.dtype([
    ("front_area", "<f4"),
    ("clear_area", "<f4"),
    ("isbv", "<f4"),
    ("ivbv", "<f4"),
    ("bvv", "<f4"),
])

#: BvhNode per BVH node, std430 BINDING_BVH_NODES (glsl/lib/bvh.glsl): box; first child or triangle, count
#: (BVH_LEAF_BIT set: a leaf of count & ~BVH_LEAF_BIT triangles); built by glvol/render/bvh.py.
BVH_NODE = np.dtype([
    ("lo", "<f4", (3,)),
    ("first", "<u4"),
    ("hi", "<f4", (3,)),
    ("count", "<u4"),
])

#: BvhTriangle per boundary triangle, std430 BINDING_BVH_TRIANGLES (glsl/lib/bvh.glsl): world v0, e1, e2
#: (e1 x e2 outward), GPU leaf index, octahedral vertex normals, |e1 x e2|.
BVH_TRIANGLE = np.dtype([
    ("v0", "<f4", (3,)),
    ("leaf", "<u4"),
    ("e1", "<f4", (3,)),
    ("normal0", "<u4"),
    ("e2", "<f4", (3,)),
    ("normal1", "<u4"),
    ("normal2", "<u4"),
    ("cross_length", "<f4"),
    ("pad0", "<u4"),
    ("pad1", "<u4"),
])

#: Secondary-ray counters, std430 block BvhStats at BINDING_BVH_STATS (glsl/lib/ray_hits.glsl): invocations
#: (pixels of the ray kernel) with a secondary ray beyond MAX_RAY_HITS hits / beyond the stack.
BVH_STATS = np.dtype([
    ("stat_hit_overflow_invocations", "<u4"),
    ("stat_stack_overflow_invocations", "<u4"),
    ("stat_max_hits", "<u4"),
    ("stat_pad", "<u4"),
])

#: LeafOptics per GPU leaf, std430 BINDING_OPTICS_LEAVES (glsl/optics/paths.comp; glvol/render/optics.py).
LEAF_OPTICS = np.dtype([
    ("kind", "<i4"),
    ("ior", "<f4"),
    ("reflectance", "<f4"),
    ("smooth_normals", "<i4"),
    ("absorption", "<f4", (4,)),
])

#: PathOutput per terminal branch, std430 BINDING_OPTICS_OUTPUTS: (origin, depth), (direction, kind), weight.
PATH_OUTPUT = np.dtype([
    ("origin_depth", "<f4", (4,)),
    ("direction_kind", "<f4", (4,)),
    ("weight", "<f4", (4,)),
])

#: PathSums per ray, std430 BINDING_OPTICS_SUMS: where the ray's unit weight went (rgb each).
PATH_SUMS = np.dtype([
    ("escaped", "<f4", (4,)),
    ("depth_limited", "<f4", (4,)),
    ("dropped", "<f4", (4,)),
    ("absorbed", "<f4", (4,)),
    ("outputs", "<u4"),
    ("branches", "<u4"),
    ("stack_overflows", "<u4"),
    ("hit_overflows", "<u4"),
])

#: LineVertex per feature-mesh vertex, std430 BINDING_LINE_VERTICES (glsl/features/line_mesh.glsl): position and
#: Gaussian curvature K, normal, (pdir1, k1), (pdir2, k2), curvature derivatives (C111, C112, C122, C222).
LINE_VERTEX = np.dtype([
    ("position_gaussian", "<f4", (4,)),
    ("normal", "<f4", (4,)),
    ("pdir1_k1", "<f4", (4,)),
    ("pdir2_k2", "<f4", (4,)),
    ("dcurv", "<f4", (4,)),
])

#: LineSegment per extracted segment, std430 BINDING_LINE_SEGMENTS (glsl/features/line_records.glsl).
LINE_SEGMENT = np.dtype([
    ("p0", "<f4", (3,)),
    ("face", "<u4"),
    ("p1", "<f4", (3,)),
    ("strength", "<f4"),
])

#: LineDrawCommand per kind, std430 BINDING_LINE_COMMANDS: glDrawArraysIndirect's command.
LINE_DRAW_COMMAND = np.dtype([
    ("count", "<u4"),
    ("instance_count", "<u4"),
    ("first", "<u4"),
    ("base_instance", "<u4"),
])

#: PeelDepth per pixel, std430 storage buffer BINDING_PEEL_DEPTHS (glsl/depthpeel/peel_state.glsl).
PEEL_DEPTH = np.dtype([
    ("front", "<u4"),
    ("next", "<u4"),
])


#: DualDepth per pixel, std430 storage buffer BINDING_DUAL_DEPTHS (glsl/depthpeel/dual_state.glsl).
DUAL_DEPTH = np.dtype([
    ("front", "<u4"),
    ("back", "<u4"),
    ("next_front", "<u4"),
    ("next_back", "<u4"),
])

#: The dual-peeling layer kernel's counters, std430 block DualStats at BINDING_RAY_STATS (glsl/depthpeel/dual_layer.comp).
DUAL_STATS = np.dtype([
    ("stat_samples", "<u4"),
    ("stat_group_overflow_pixels", "<u4"),
    ("stat_capped_pixels", "<u4"),
    ("stat_max_layers", "<u4"),
    ("stat_fragments", "<u4"),
    ("stat_largest_group", "<u4"),
    ("stat_back_overflow_pixels", "<u4"),
    ("stat_largest_back", "<u4"),
])


def _std430_struct(fields: list, alignment: int) -> np.dtype:
    """A dtype of ``fields`` packed in order (their own alignment is 4 here) and padded to ``alignment``."""
    packed = np.dtype(fields)
    return np.dtype({"names": packed.names, "formats": [packed.fields[n][0] for n in packed.names],
                     "offsets": [packed.fields[n][1] for n in packed.names],
                     "itemsize": -(-packed.itemsize // alignment) * alignment})


def peel_ray_record(num_leaves: int) -> np.dtype:
    """PeelRay per pixel (NUM_LEAVES inside counters), std430 BINDING_PEEL_RAYS (glsl/depthpeel/peel_state.glsl);
    its vec4 makes the struct 16-byte aligned."""
    return _std430_struct([("color_transmittance", "<f4", (4,)), ("t_previous", "<f4"), ("layers", "<u4"),
                           ("mip_u", "<f4"), ("mip_leaf", "<i4"), ("inside", "<i4", (num_leaves,))], 16)


def peel_group_record(capacity: int) -> np.dtype:
    """PeelGroup per pixel (PEEL_GROUP_CAPACITY fragments), std430 BINDING_PEEL_GROUPS (glsl/depthpeel/peel_state.glsl)."""
    return _std430_struct([("count", "<u4"), ("t", "<f4", (capacity,)), ("meta", "<u4", (capacity,)),
                           ("normal", "<u4", (capacity,))], 4)


def dual_back_record(capacity: int) -> np.dtype:
    """DualBack per pixel (DUAL_BACK_CAPACITY fragments), std430 BINDING_DUAL_BACKS (glsl/depthpeel/dual_state.glsl)."""
    return peel_group_record(capacity)  # the same fields: a count and (t, meta, normal) per fragment


#: GLSL struct or interface-block name -> (dtype, file under glsl/ declaring it, block layout rule).
RECORDS = {
    "LeafRecord": (LEAF_RECORD, "lib/scene_records.glsl", "std430"),
    "LightRecord": (LIGHT_RECORD, "lib/scene_records.glsl", "std140"),
    "CsgNode": (CSG_NODE, "lib/csg.glsl", "std430"),
    "FragmentNode": (FRAGMENT_NODE, "lib/fragment_list.glsl", "std430"),
    "RayStats": (RAY_STATS, "fraglist/raycast.comp", "std430"),
    "PeelStats": (PEEL_STATS, "depthpeel/layer.comp", "std430"),
    "PeelDepth": (PEEL_DEPTH, "depthpeel/peel_state.glsl", "std430"),
    "DualDepth": (DUAL_DEPTH, "depthpeel/dual_state.glsl", "std430"),
    "DualStats": (DUAL_STATS, "depthpeel/dual_layer.comp", "std430"),
    "SurfaceElement": (SURFACE_ELEMENT, "access/elements.glsl", "std430"),
    "AccessSums": (ACCESS_SUMS, "access/sums.glsl", "std430"),
    "BvhNode": (BVH_NODE, "lib/bvh.glsl", "std430"),
    "BvhTriangle": (BVH_TRIANGLE, "lib/bvh.glsl", "std430"),
    "BvhStats": (BVH_STATS, "lib/ray_hits.glsl", "std430"),
    "LeafOptics": (LEAF_OPTICS, "optics/paths.comp", "std430"),
    "PathOutput": (PATH_OUTPUT, "optics/paths.comp", "std430"),
    "PathSums": (PATH_SUMS, "optics/paths.comp", "std430"),
    "LineVertex": (LINE_VERTEX, "features/line_mesh.glsl", "std430"),
    "LineSegment": (LINE_SEGMENT, "features/line_records.glsl", "std430"),
    "LineDrawCommand": (LINE_DRAW_COMMAND, "features/line_records.glsl", "std430"),
}

#: Records whose arrays are sized by a define of the program: name -> (dtype for a size, file, rule, define).
SIZED_RECORDS = {
    "PeelRay": (peel_ray_record, "depthpeel/peel_state.glsl", "std430", "NUM_LEAVES"),
    "PeelGroup": (peel_group_record, "depthpeel/peel_state.glsl", "std430", "PEEL_GROUP_CAPACITY"),
    "DualBack": (dual_back_record, "depthpeel/dual_state.glsl", "std430", "DUAL_BACK_CAPACITY"),
}

ALL = {**BINDINGS, **UNITS, **WORK_GROUPS, **CONSTANTS, **LEAF_FLAGS, **CSG_OP_CODES}
