"""Scene description -> GPU records: leaf records, CSG records, lights, specialization.

The byte layouts are the record dtypes of :mod:`glvol.gl.layout` (``LEAF_RECORD``,
``CSG_NODE``, ``LIGHT_RECORD``), which ``tests/test_records.py`` checks against the GLSL
structs of ``glsl/lib/scene_records.glsl`` and ``glsl/lib/csg.glsl``.
Volume leaves come first (GPU leaf indices 0 .. NUM_VOLUMES - 1), then material
leaves, so the sampling loop runs over volumes only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..gl.layout import CSG_NODE, CSG_OP_CODES, LEAF_FLAGS, LEAF_RECORD, LIGHT_RECORD
from ..scene.camera import Camera
from ..scene.scene import CSG_OPS, CSGNode, Leaf, Scene
from ..scene.separable import and_groups, group_index, refuse_mip

#: GPU value of an unbounded shadow ray (RenderOptions.shadow_length None).
UNBOUNDED_SHADOW_LENGTH = 3.0e38
#: CSGNode.op ("union", ...) -> its CsgNode.op code (CSG_OP_UNION, ...).
CSG_CODE_OF_OP = {op: CSG_OP_CODES[f"CSG_OP_{op.upper()}"] for op in CSG_OPS}


@dataclass(frozen=True)
class CsgLayout:
    """CSG nodes in post-order with their children entries, and each leaf's parent/root."""

    nodes: np.ndarray  # (n,) CSG_NODE: op, first child entry, child count, parent
    children: np.ndarray  # (e,) int32: leaf index >= 0, node -1 - n
    leaf_parent: dict  # id(leaf) -> node index or -1
    leaf_root: dict  # id(leaf) -> root node index or -1


def gpu_leaf_order(scene: Scene) -> list:
    """Leaves in GPU order: volume leaves first, each group in scene order."""
    leaves = scene.leaves()
    return [l for l in leaves if l.is_volume] + [l for l in leaves if not l.is_volume]


def csg_layout(scene: Scene, leaf_index: dict) -> CsgLayout:
    nodes, children = [], []
    parent, root = {}, {}

    def visit(top: CSGNode, root_slot: list) -> int:
        """Append ``top``'s subtree in post-order (children first, in order); returns its node index.

        Iterative, with an explicit stack of (node, its children entries so far): a tree of any
        depth costs one pass over its nodes and no Python recursion."""
        stack = [(top, [])]
        while True:
            node, entries = stack[-1]
            if len(entries) < len(node.children):
                c = node.children[len(entries)]
                if isinstance(c, Leaf):
                    entries.append(leaf_index[id(c)])
                else:
                    stack.append((c, []))
                continue
            stack.pop()
            index = len(nodes)
            first = len(children)
            children.extend(entries)
            nodes.append([CSG_CODE_OF_OP[node.op], first, len(entries), -1])
            for c, e in zip(node.children, entries):
                if isinstance(c, Leaf):
                    parent[id(c)] = index
                    root_slot.append(c)
                else:
                    nodes[-1 - e][3] = index
            if not stack:
                return index
            stack[-1][1].append(-1 - index)

    scene.leaves()  # the tree checks (glvol.scene.scene.walk_items): each node once, no cycle, depth
    for item in scene.items:
        if isinstance(item, CSGNode):
            members = []
            r = visit(item, members)
            for leaf in members:
                root[id(leaf)] = r
        else:
            parent[id(item)] = -1
            root[id(item)] = -1
    return CsgLayout(
        np.array([tuple(node) for node in nodes], CSG_NODE),
        np.asarray(children, np.int32),
        parent,
        root,
    )


def tf_coordinate_map(tf, stored) -> tuple:
    """(scale, bias) of the TF coordinate u = clamp(w * scale + bias, 0, 1) of the normalized
    value w of ``stored`` (the volume as it lives in the atlas)."""
    d0, d1 = tf.domain
    lo, hi = stored.value_range
    if tf.relative:
        return 1.0 / (d1 - d0), -d0 / (d1 - d0)
    return (hi - lo) / (d1 - d0), (lo - d0) / (d1 - d0)


def leaf_records(order, atlas, tf_table, csg: CsgLayout, separable=()) -> bytes:
    """Pack LeafRecord structs (``LEAF_RECORD``) for ``order`` (GPU leaf order); ``separable``:
    the scene's SeparableGroup list (info.w = 1 + the leaf's AND group, 0 for none)."""
    out = np.zeros(len(order), LEAF_RECORD)
    group = group_index(separable, order)
    for i, leaf in enumerate(order):
        atlas_from_world = np.eye(4)
        gradient_to_world = np.eye(4)
        tf_map = np.zeros(4)
        texel = np.zeros(4)
        voxel_lo = voxel_hi = np.zeros(4)
        flags = 0
        if leaf.is_volume:
            slot = atlas.slots[id(leaf.volume)]
            stored = slot.volume
            world_from_voxel = leaf.world_from_object @ stored.object_from_voxel
            voxel_from_world = np.linalg.inv(world_from_voxel)
            atlas_from_world = atlas.atlas_from_voxel(leaf.volume) @ voxel_from_world
            gradient_to_world[:3, :3] = voxel_from_world[:3, :3].T
            tf = leaf.transfer_function
            scale, bias = tf_coordinate_map(tf, stored)
            step = float(np.min(np.linalg.norm(world_from_voxel[:3, :3], axis=0)))
            unit = tf.unit_distance if tf.unit_distance is not None else leaf.world_step()
            tf_map = [scale, bias, float(tf_table.rows[id(tf)]), 1.0 / unit]
            texel = [1.0 / atlas.size[0], 1.0 / atlas.size[1], 1.0 / atlas.size[2], step]
            # Atlas coordinates of the first and last voxel centres: gradient taps are clamped
            # to them, so they replicate the edge voxel instead of reading past the border.
            atlas_from_voxel = atlas.atlas_from_voxel(leaf.volume)
            voxel_lo = atlas_from_voxel @ np.array([0.0, 0.0, 0.0, 1.0])
            voxel_hi = atlas_from_voxel @ np.array([*(np.asarray(stored.shape, float) - 1.0), 1.0])
            flags |= LEAF_FLAGS["LEAF_VOLUME"]
            if leaf.shading is not None:
                flags |= LEAF_FLAGS["LEAF_VOLUME_SHADING"]
        else:
            # The box a shadow ray tests for a material (glsl/lib/lighting.glsl): the boundary's
            # bounding box in the object frame, reached by object_from_world; texel 0, no margin.
            atlas_from_world = np.linalg.inv(leaf.world_from_object)
            vertices = np.asarray(leaf.boundary.vertices, float)
            voxel_lo = np.array([*vertices.min(axis=0), 1.0])
            voxel_hi = np.array([*vertices.max(axis=0), 1.0])
        if leaf.emission_only:
            flags |= LEAF_FLAGS["LEAF_EMISSION_ONLY"]
        mat = leaf.material
        surface = mat.surface
        if surface.visible:
            flags |= LEAF_FLAGS["LEAF_SURFACE"]
        shading = leaf.shading.as_vec4() if leaf.shading is not None else (0, 0, 0, 1)
        record = out[i]
        # GLSL mat4 is column-major: store the transpose's rows.
        record["atlas_from_world"] = np.asarray(atlas_from_world).T
        record["gradient_to_world"] = np.asarray(gradient_to_world).T
        record["tf_map"] = tf_map
        record["atlas_texel"] = texel
        record["material"] = (*mat.color, 0.0 if leaf.is_volume else mat.extinction)
        record["surface"] = (*surface.color, surface.opacity)
        record["surface_phong"] = surface.phong.as_vec4()
        record["volume_phong"] = shading
        record["atlas_voxel_lo"] = voxel_lo
        record["atlas_voxel_hi"] = voxel_hi
        record["info"] = (flags, csg.leaf_parent[id(leaf)], csg.leaf_root[id(leaf)], group[i] + 1)
        _check_finite_record(record, leaf)
    return out.tobytes()


def _check_finite_record(record, leaf) -> None:
    """A field that float32 cannot hold (an extreme scale or placement) would make the leaf NaN on
    the GPU: refuse it by name (glvol/render/checks.py refuses the known classes earlier)."""
    for name in LEAF_RECORD.names:
        value = record[name]
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise SceneError(f"leaf {leaf.name!r}: its GPU record field {name} overflows float32 "
                             f"({np.asarray(value).tolist()}); scale the scene or the volume's spacing into float32's range")


def csg_records(csg: CsgLayout) -> bytes:
    """The CsgRecords buffer (glsl/lib/csg.glsl): the CsgNode array, then the child entries."""
    children = csg.children if len(csg.children) else np.zeros(1, np.int32)
    return csg.nodes.astype(CSG_NODE).tobytes() + children.astype(np.int32).tobytes()


#: Bytes of a uniform block every OpenGL 4.3 driver supports (the least GL_MAX_UNIFORM_BLOCK_SIZE).
MIN_UNIFORM_BLOCK_BYTES = 16 * 1024
MAX_LIGHTS = MIN_UNIFORM_BLOCK_BYTES // LIGHT_RECORD.itemsize


def light_records(scene: Scene, camera: Camera) -> bytes:
    """LightRecord per light: (direction it shines along, 0) or (position, 1); colour * intensity.

    The records live in a uniform block: GL guarantees 16 KiB, i.e. MAX_LIGHTS lights.
    """
    if len(scene.lights) > MAX_LIGHTS:
        raise SceneError(f"scene has {len(scene.lights)} lights; at most {MAX_LIGHTS} fit the light uniform block")
    records = np.zeros(max(1, len(scene.lights)), LIGHT_RECORD)  # a block of no lights still holds one
    for record, light in zip(records, scene.lights):
        light = light.resolved(camera)
        record["position"] = (*light.position, 1.0) if light.kind == "point" else (*light.direction, 0.0)
        record["color"] = (*(np.asarray(light.color) * light.intensity), 0.0)
    return records.tobytes()


def lighting_effects(scene: Scene, order, options) -> dict:
    """Which lighting code the ray kernel needs: HAS_SURFACES, HAS_VOLUME_SHADING, HAS_SHADOWS,
    HAS_SCATTERING and HAS_GRADIENTS (True / False), from the scene and options alone."""
    composite = options.mode == "composite"
    has_surfaces = any(l.material.surface.visible for l in order) and composite
    has_volume_shading = any(l.shading is not None for l in order) and composite
    # Light transport (glsl/lib/lighting.glsl) only where a light and something lit exist: a lit
    # volume, or a visible surface (surfaces receive shadows under l1 / l2).
    lit = any(l.is_volume and not l.emission_only for l in order) or has_surfaces
    has_shadows = options.lighting in ("l1", "l2") and composite and lit and len(scene.lights) > 0
    lit_volumes = any(l.is_volume and not l.emission_only for l in order)
    has_scattering = has_shadows and options.lighting == "l2" and lit_volumes
    return {"HAS_SURFACES": has_surfaces, "HAS_VOLUME_SHADING": has_volume_shading, "HAS_SHADOWS": has_shadows,
            "HAS_SCATTERING": has_scattering, "HAS_GRADIENTS": has_volume_shading or has_scattering}


def traced_shadows(scene: Scene, order, options) -> bool:
    """Shadow rays go through the scene BVH (``shadow_geometry = "meshes"``, glsl/lib/traced_shadow.glsl):
    the kernel casts shadow rays at all and the options ask for meshes."""
    return options.shadow_geometry == "meshes" and lighting_effects(scene, order, options)["HAS_SHADOWS"]


def specialization(scene: Scene, order, csg: CsgLayout, camera: Camera, options) -> dict:
    """The #define record of the ray kernel: only what this scene uses is compiled in."""
    num_volumes = sum(1 for l in order if l.is_volume)
    effects = lighting_effects(scene, order, options)
    has_surfaces, has_volume_shading = effects["HAS_SURFACES"], effects["HAS_VOLUME_SHADING"]
    has_shadows, has_scattering = effects["HAS_SHADOWS"], effects["HAS_SCATTERING"]
    d = {
        "NUM_LEAVES": len(order),
        "NUM_VOLUMES": num_volumes,
        "HAS_CSG": len(csg.nodes) > 0,
        "HAS_MATERIALS": len(order) > num_volumes and options.mode == "composite",
        "HAS_SURFACES": has_surfaces,
        "HAS_VOLUME_SHADING": has_volume_shading,
        "NUM_LIGHTS": len(scene.lights) if (has_surfaces or has_volume_shading or has_shadows) else 0,
        "HAS_SHADOWS": has_shadows,
        "HAS_SCATTERING": has_scattering,
        "HAS_GRADIENTS": effects["HAS_GRADIENTS"],
        "MODE_MIP": options.mode == "mip",
        "MAX_FRAGMENTS": int(options.max_fragments),
        "EXACT_FRAGMENTS": bool(options.exact_fragments),
        "ORTHOGRAPHIC": camera.projection == "orthographic",
    }
    if d["HAS_CSG"]:
        d["NUM_CSG_NODES"] = len(csg.nodes)
    if not has_shadows:
        del d["HAS_SCATTERING"]  # lib/lighting.glsl is not included
    if traced_shadows(scene, order, options):
        d["TRACED_SHADOWS"] = True  # absent otherwise: the kernel of the box method is unchanged
    if d["HAS_GRADIENTS"] and num_volumes:
        # Gradients from the gradient atlas (GpuScene.gradient_atlas) or by central differences.
        d["PRECOMPUTED_GRADIENTS"] = options.gradients == "precomputed"
    if num_volumes:
        d["ACTIVE_SLOTS"] = min(num_volumes, 4)  # volumes sampled from registers (segment.glsl)
    groups = and_groups(scene.separable)
    if groups:
        check_separable(scene, groups, order, options)
        # AND groups classified together per sample (glsl/lib/separable_tf.glsl); absent otherwise:
        # the kernel of a scene without them is unchanged.
        d["HAS_SEPARABLE"] = True
        d["NUM_SEPARABLE_GROUPS"] = len(groups)
    return d


def check_separable(scene: Scene, groups, order, options) -> None:
    """What the kernel's AND groups do not draw, refused (SceneError): MIP (no classification to
    combine) and a grouped leaf lit by l1 / l2 (not tested: the float64 references of the lighting
    models, glvol.reference.lighting, do not combine groups)."""
    refuse_mip(groups, options.mode)
    lit = [l.name for g in groups for l in g.leaves if not l.emission_only]
    if options.lighting in ("l1", "l2") and lit and scene.lights:
        raise SceneError(f"separable AND group leaves {lit} under lighting {options.lighting!r}: AND groups are drawn "
                         "under lighting 'phong' only; use it, or make the group's leaves emission_only")


def separable_uniforms(scene: Scene) -> dict:
    """Uniforms of ``glsl/lib/separable_tf.glsl`` (set only where the program has them): per AND
    group its tolerance and its number of leaves."""
    groups = and_groups(scene.separable)
    if not groups:
        return {}
    similarity, count = [float(g.similarity) for g in groups], [len(g.leaves) for g in groups]
    if len(groups) == 1:  # moderngl sets an array of one element from a scalar
        return {"separableSimilarity": similarity[0], "separableLeafCount": count[0]}
    return {"separableSimilarity": similarity, "separableLeafCount": count}


def lighting_uniforms(options) -> dict:
    """Uniforms of ``glsl/lib/lighting.glsl`` for ``options`` (set only where the program has them)."""
    length = UNBOUNDED_SHADOW_LENGTH if options.shadow_length is None else float(options.shadow_length)
    return {
        "shadowStepFactor": float(options.shadow_step_factor),
        "shadowLength": length,
        "maxShadowSamples": int(options.max_segment_samples),
        "scatterG": float(options.scatter_g),
        "scatterSamples": int(options.scatter_samples),
        "scatterRadius": float(options.scatter_radius),
    }
