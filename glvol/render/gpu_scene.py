"""GPU resources of a scene: volume atlas, TF table, leaf and CSG records, mesh buffers.

Built once per scene (and options); camera-dependent data (lights, matrices) is
passed to the passes per frame.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import DeviceLimitError, SceneError
from ..gl.layout import CSG_NODE, LEAF_RECORD
from ..scene.scene import Scene
from ..scene.transfer import TABLE_SIZE
from .atlas import (BORDER, GRADIENT_TEXEL_BYTES, VALUE_TEXEL_BYTES, GradientAtlas, TransferTable, VolumeAtlas,
                    downsample_factor, pack_shelves, stored_shape)
from .checks import check_gpu_representable, check_renderable
from .empty_space import EmptySpacePass, boundary_buffer_bytes, volume_brick_ranges
from .memory import MemoryEstimate
from .options import RenderOptions
from .bvh import GpuBvh, SceneBvh
from .records import csg_layout, csg_records, gpu_leaf_order, leaf_records, lighting_effects, tf_coordinate_map, traced_shadows

#: Bytes per transfer-function table entry (RGBA32F) and per mesh vertex (position, normal) and face.
TF_ENTRY_BYTES = 16
MESH_VERTEX_BYTES = 24
MESH_FACE_BYTES = 12


@dataclass(eq=False)
class MeshBuffers:
    """Vertex (position, normal interleaved) and index buffers of one Mesh, shared by its instances."""

    vbo: object
    ibo: object
    triangle_count: int


@dataclass(eq=False)
class GpuScene:
    """Everything the passes need that does not change with the camera."""

    scene: Scene
    order: list  # leaves in GPU order
    atlas: VolumeAtlas
    tf_table: TransferTable
    leaf_buffer: object
    csg_buffer: object
    csg: object
    meshes: dict  # id(Mesh) -> MeshBuffers
    log: list = field(default_factory=list)
    build_seconds: float = 0.0
    skip_boundaries: dict = field(default_factory=dict)  # GPU leaf index -> BoundaryBuffers (empty-space skipping)
    gradient_atlas: GradientAtlas = None  # options.gradients == "precomputed" and the kernel shades with gradients
    bvh: GpuBvh = None  # the scene BVH of secondary rays (shadow_geometry = "meshes" with shadows), glvol/render/bvh.py

    @classmethod
    def build(cls, glctx, scene: Scene, options: RenderOptions, frame_memory: dict = None) -> "GpuScene":
        """Check the scene (:func:`~glvol.render.checks.check_renderable`) and its memory estimate
        (:meth:`estimate_memory` plus the renderer's ``frame_memory``, name -> bytes of its
        storage buffers) against the device, then upload it."""
        start = time.perf_counter()
        if not scene.items:
            raise SceneError(f"scene {scene.name!r} has nothing to render")
        order = gpu_leaf_order(scene)
        if len(order) > 0xFFFF:
            raise SceneError(f"scene has {len(order)} leaves; at most 65535 fit the fragment record")
        if options.mode == "mip" and not any(l.is_volume for l in order):
            raise SceneError("MIP mode needs at least one volume leaf")
        check_renderable(scene)
        check_gpu_representable(order)
        estimate = cls.estimate_memory(scene, options, glctx.max_3d_texture_size, frame_memory)
        estimate.check(scene.name, glctx.memory_bytes, glctx.memory_source, glctx.max_ssbo_size)
        ctx = glctx.ctx
        made = []  # released again when an allocation fails part way
        try:
            atlas = VolumeAtlas.build(ctx, [l.volume for l in order if l.is_volume], glctx.max_3d_texture_size,
                                      options.exact_volumes)
            made.append(atlas)
            tf_table = TransferTable.build(ctx, [l.transfer_function for l in order if l.is_volume])
            made.append(tf_table)
            index = {id(l): i for i, l in enumerate(order)}
            csg = csg_layout(scene, index)
            leaf_buffer = ctx.buffer(leaf_records(order, atlas, tf_table, csg, scene.separable))
            csg_buffer = ctx.buffer(csg_records(csg))
            made += [leaf_buffer, csg_buffer]
            meshes = {}
            for leaf in order:
                m = leaf.boundary
                if id(m) not in meshes:
                    data = np.hstack([m.vertices, m.vertex_normals()]).astype(np.float32)
                    meshes[id(m)] = MeshBuffers(ctx.buffer(data.tobytes()), ctx.buffer(m.faces.astype(np.uint32).tobytes()),
                                                m.triangle_count)
                    made += [meshes[id(m)].vbo, meshes[id(m)].ibo]
            log = list(atlas.log)
            skip = empty_space_boundaries(glctx, order, atlas, options, log)
            made += [b for boundary in skip.values() for b in (boundary.vbo, boundary.ibo)]
            gradients = None
            if options.gradients == "precomputed" and lighting_effects(scene, order, options)["HAS_GRADIENTS"] and atlas.slots:
                gradients = GradientAtlas.build(ctx, atlas)
            bvh = None
            if traced_shadows(scene, order, options):
                bvh = GpuBvh.upload(ctx, SceneBvh.build(scene))
                made.append(bvh)
        except DeviceLimitError as exc:
            for obj in made:
                obj.release()
            raise DeviceLimitError(f"{exc} (scene {scene.name!r}: {estimate.against(glctx.memory_bytes, glctx.memory_source)})") from None
        return cls(scene, order, atlas, tf_table, leaf_buffer, csg_buffer, csg, meshes, log, time.perf_counter() - start,
                   skip, gradients, bvh)

    @staticmethod
    def estimate_memory(scene: Scene, options: RenderOptions, max_3d_texture_size: int,
                        frame_memory: dict = None) -> MemoryEstimate:
        """The GPU memory :meth:`build` will allocate for ``scene``, without allocating it.

        Parts: the volume atlas (the slots as packed for ``max_3d_texture_size``, downsampled
        volumes at their stored size), the gradient atlas (``gradients="precomputed"`` with
        shading), the TF table, the meshes, the leaf and CSG records, the empty-space brick
        tables and boundary buffers, and ``frame_memory`` (the renderer's storage buffers of the
        first frame, e.g. the fragment pool). They agree with :meth:`memory_bytes` of the built
        scene (tests/test_atlas.py).
        """
        order = gpu_leaf_order(scene)
        volumes = list({id(l.volume): l.volume for l in order if l.is_volume}.values())
        shapes = {id(v): stored_shape(v.shape, downsample_factor(v.shape, max_3d_texture_size)) for v in volumes}
        atlas_texels = 1
        if volumes:
            _, extent = pack_shelves([np.asarray(shapes[id(v)]) + 2 * BORDER for v in volumes], max_3d_texture_size)
            atlas_texels = int(np.prod(extent))
        gradients = (options.gradients == "precomputed" and bool(volumes)
                     and lighting_effects(scene, order, options)["HAS_GRADIENTS"])
        tf_rows = max(1, len({id(l.transfer_function) for l in order if l.is_volume}))
        meshes = {id(l.boundary): l.boundary for l in order}.values()
        storage = {"leaf records": len(order) * LEAF_RECORD.itemsize}
        if options.empty_space_skipping and options.mode == "composite":
            for leaf in order:
                if leaf.is_volume and leaf.boundary_is_volume_box:
                    for name, size in boundary_buffer_bytes(shapes[id(leaf.volume)], options.brick_size).items():
                        storage[f"{name} of {leaf.name!r}"] = size
        if traced_shadows(scene, order, options):
            storage["BVH"] = SceneBvh.estimate_bytes(sum(l.boundary.triangle_count for l in order))
        storage.update(frame_memory or {})
        parts = {
            "volume atlas": atlas_texels * VALUE_TEXEL_BYTES,
            "gradient atlas": atlas_texels * GRADIENT_TEXEL_BYTES if gradients else 0,
            "transfer-function table": tf_rows * TABLE_SIZE * TF_ENTRY_BYTES,
            "meshes": sum(len(m.vertices) * MESH_VERTEX_BYTES + m.triangle_count * MESH_FACE_BYTES for m in meshes),
            "CSG records": 4 * (len(scene.leaves()) + 1) + CSG_NODE.itemsize * len(scene.leaves()),
            **storage,
        }
        return MemoryEstimate(parts, storage)

    def boundary_buffers(self, index: int):
        """Buffers to rasterize for GPU leaf ``index``: its mesh, or its empty-space boundary."""
        return self.skip_boundaries.get(index) or self.meshes[id(self.order[index].boundary)]

    @property
    def triangle_count(self) -> int:
        return sum(self.boundary_buffers(i).triangle_count for i in range(len(self.order)))

    def empty_space_stats(self) -> dict:
        b = self.skip_boundaries.values()
        if not b:
            return {}
        return {"ess_bricks": sum(x.bricks for x in b), "ess_full_bricks": sum(x.full_bricks for x in b),
                "ess_ms": sum(x.milliseconds for x in b)}

    def memory_bytes(self) -> dict:
        """GPU memory of the scene's resources in bytes (``gradient_atlas``: 0 unless precomputed)."""
        return {
            "atlas": self.atlas.nbytes,
            "gradient_atlas": self.gradient_atlas.nbytes if self.gradient_atlas is not None else 0,
            "transfer_table": self.tf_table.texture.width * self.tf_table.texture.height * 16,
            "meshes": sum(b.vbo.size + b.ibo.size for b in [*self.meshes.values(), *self.skip_boundaries.values()]),
            **({"bvh": self.bvh.nbytes} if self.bvh is not None else {}),
        }

    def release(self):
        self.atlas.release()
        self.tf_table.release()
        if self.gradient_atlas is not None:
            self.gradient_atlas.release()
        if self.bvh is not None:
            self.bvh.release()
        self.leaf_buffer.release()
        self.csg_buffer.release()
        for b in [*self.meshes.values(), *self.skip_boundaries.values()]:
            b.vbo.release()
            b.ibo.release()


def empty_space_boundaries(glctx, order, atlas, options: RenderOptions, log: list) -> dict:
    """Tight boundaries of the volume leaves' non-transparent bricks (thesis 3.2.4), by GPU leaf index."""
    if not options.empty_space_skipping:
        return {}
    if options.mode == "mip":
        log.append("empty-space skipping is off in MIP mode (the maximum may lie in a transparent brick)")
        return {}
    skip_pass = EmptySpacePass(glctx, options.brick_size)
    ranges = {}
    out = {}
    for i, leaf in enumerate(order):
        if not leaf.is_volume:
            continue
        if not leaf.boundary_is_volume_box:
            log.append(f"empty-space skipping: leaf {leaf.name!r} has a boundary mesh of its own; not skipped")
            continue
        stored = atlas.slots[id(leaf.volume)].volume
        if id(stored) not in ranges:
            ranges[id(stored)] = volume_brick_ranges(stored, options.brick_size)
        tf = leaf.transfer_function
        out[i] = skip_pass.run(stored, ranges[id(stored)], tf_coordinate_map(tf, stored), tf.table(TABLE_SIZE))
    return out
