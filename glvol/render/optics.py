"""Mirror and glass leaves and the optical paths of rays through them (thesis 2.1, Algorithm 1; 4.6).

:class:`Dielectric` (index of refraction, Beer-Lambert absorption, exact or Schlick Fresnel) and
:class:`Mirror` (reflectance) describe how a leaf's boundary bends rays. :func:`trace_optical_paths`
follows each ray's tree of reflected and refracted branches on the GPU (``glsl/optics/paths.comp``:
the scene BVH of :mod:`glvol.render.bvh`, an explicit branch stack, a depth limit and a weight
threshold) and returns where its weight went: the branches that left the scene (origin, direction,
weight), those that reached the depth limit, and the weight dropped below the threshold or
absorbed. The rules are in the kernel's header and docs/rendering-model.md ("Secondary rays").

This is the optical core of reflective and refractive meshes; compositing the volumes along the
branches (the ray kernel walking each branch's hit list) builds on it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import SceneError
from ..gl import layout
from ..scene.scene import Scene
from .bvh import GpuBvh, SceneBvh
from .records import gpu_leaf_order

FRESNEL_MODES = ("exact", "schlick")


@dataclass(frozen=True)
class Dielectric:
    """Glass: index of refraction ``ior`` (> 0) and Beer-Lambert ``absorption`` (1/mm, rgb, >= 0).

    ``smooth``: rays bend about the interpolated vertex normal (a curved surface approximated by
    the mesh, e.g. a lens or a revolved glass) instead of the triangle's own face normal (the
    default: exact for the mesh as given, e.g. a slab or a prism)."""

    ior: float = 1.5
    absorption: tuple = (0.0, 0.0, 0.0)
    smooth: bool = False

    def __post_init__(self):
        object.__setattr__(self, "smooth", validation.flag(self.smooth, "dielectric smooth"))
        object.__setattr__(self, "ior", validation.number(self.ior, "dielectric ior", lo=0.0, lo_open=True))
        object.__setattr__(self, "absorption", tuple(validation.vector(self.absorption, "dielectric absorption", lo=0.0,
                                                                       broadcast=True)))


@dataclass(frozen=True)
class Mirror:
    """A mirror reflecting ``reflectance`` (in [0, 1]) of the incident weight (``smooth`` as :class:`Dielectric`)."""

    reflectance: float = 1.0
    smooth: bool = False

    def __post_init__(self):
        object.__setattr__(self, "smooth", validation.flag(self.smooth, "mirror smooth"))
        object.__setattr__(self, "reflectance", validation.number(self.reflectance, "mirror reflectance", lo=0.0, hi=1.0))


def leaf_optics_records(scene: Scene, optics: dict) -> np.ndarray:
    """``layout.LEAF_OPTICS`` per GPU leaf from ``optics`` (leaf name -> Dielectric | Mirror)."""
    order = gpu_leaf_order(scene)
    names = {leaf.name for leaf in order}
    unknown = sorted(set(optics) - names)
    if unknown:
        raise SceneError(f"optics for leaves {unknown} that the scene does not have; its leaves: {sorted(names)}")
    records = np.zeros(max(len(order), 1), layout.LEAF_OPTICS)
    for i, leaf in enumerate(order):
        o = optics.get(leaf.name)
        if o is not None and not isinstance(o, (Dielectric, Mirror)):
            raise SceneError(f"optics of leaf {leaf.name!r} must be a Dielectric or a Mirror, got {type(o).__name__}")
        if isinstance(o, Dielectric):
            records[i]["kind"], records[i]["ior"] = layout.CONSTANTS["OPTICS_DIELECTRIC"], o.ior
            records[i]["absorption"][:3] = o.absorption
        elif isinstance(o, Mirror):
            records[i]["kind"], records[i]["reflectance"] = layout.CONSTANTS["OPTICS_MIRROR"], o.reflectance
        if o is not None:
            records[i]["smooth_normals"] = int(o.smooth)
    return records


@dataclass
class OpticalPaths:
    """Where each ray's unit weight went (rgb per ray), and its terminal branches.

    ``outputs`` is (N, PATH_OUTPUTS) ``layout.PATH_OUTPUT`` (valid below ``min(output_count,
    PATH_OUTPUTS)``): escaped branches (kind PATH_ESCAPED: origin on the last interface,
    direction, weight) and branches at the depth limit (PATH_DEPTH_LIMIT)."""

    escaped: np.ndarray  # (N, 3)
    depth_limited: np.ndarray  # (N, 3)
    dropped: np.ndarray  # (N, 3) below the weight threshold, or for a full stack
    absorbed: np.ndarray  # (N, 3) Beer-Lambert and mirror losses
    outputs: np.ndarray
    output_count: np.ndarray  # (N,)
    branches: np.ndarray  # (N,) branches traced
    stack_overflows: np.ndarray  # (N,)
    hit_overflows: np.ndarray  # (N,) branches with more than MAX_RAY_HITS hits

    def terminals(self, i: int, kind: int = None) -> list:
        """``[(origin, direction, weight, depth, kind)]`` of ray ``i``'s written terminal branches."""
        out = []
        for o in self.outputs[i, :min(int(self.output_count[i]), layout.CONSTANTS["PATH_OUTPUTS"])]:
            k = int(o["direction_kind"][3])
            if kind is None or k == kind:
                out.append((o["origin_depth"][:3].astype(np.float64), o["direction_kind"][:3].astype(np.float64),
                            o["weight"][:3].astype(np.float64), int(o["origin_depth"][3]), k))
        return out


def trace_optical_paths(glctx, scene: Scene, optics: dict, origins, directions, max_depth: int = 8,
                        min_weight: float = 1e-3, fresnel: str = "exact") -> OpticalPaths:
    """Follow rays through the scene's mirror and glass leaves on the GPU.

    Parameters
    ----------
    glctx : GLContext
    scene : Scene
    optics : dict
        Leaf name -> :class:`Dielectric` or :class:`Mirror`; other leaves do not bend rays.
    origins, directions : (N, 3) float, world mm
    max_depth : int in 0 .. OPTICS_STACK_SIZE - 1
        Interfaces a branch may pass; a child beyond ends at the depth limit (an accuracy knob).
    min_weight : float in [0, 1]
        Children whose largest weight channel is below this are dropped (an accuracy knob).
    fresnel : "exact" | "schlick"
    """
    max_depth = validation.integer(max_depth, "max_depth", 0, layout.CONSTANTS["OPTICS_STACK_SIZE"] - 1)
    min_weight = validation.number(min_weight, "min_weight", 0.0, 1.0)
    fresnel = validation.choice(fresnel, "fresnel", FRESNEL_MODES)
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    if len(o) != len(d) or not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))) or np.any(np.linalg.norm(d, axis=1) == 0):
        raise SceneError("trace_optical_paths: origins and directions must be finite (N, 3) arrays with non-zero directions")
    records = leaf_optics_records(scene, optics)
    N = len(o)
    K = layout.CONSTANTS["PATH_OUTPUTS"]
    glctx.make_current()
    ctx = glctx.ctx
    defines = {"NUM_LEAVES": max(len(gpu_leaf_order(scene)), 1), "FRESNEL_SCHLICK": fresnel == "schlick"}
    program, _ = glctx.programs.compute("optics/paths.comp", defines)
    rays = np.zeros((max(N, 1), 2, 4), np.float32)
    rays[:N, 0, :3], rays[:N, 1, :3] = o, d / np.linalg.norm(d, axis=1)[:, None]
    bvh = GpuBvh.upload(ctx, SceneBvh.build(scene))
    buffers = [ctx.buffer(records.tobytes()), ctx.buffer(rays.tobytes()),
               ctx.buffer(reserve=max(N, 1) * K * layout.PATH_OUTPUT.itemsize),
               ctx.buffer(reserve=max(N, 1) * layout.PATH_SUMS.itemsize)]
    try:
        bvh.reset_stats()
        bvh.bind()
        b = layout.BINDINGS
        for buffer, binding in zip(buffers, ("BINDING_OPTICS_LEAVES", "BINDING_OPTICS_RAYS", "BINDING_OPTICS_OUTPUTS",
                                             "BINDING_OPTICS_SUMS")):
            buffer.bind_to_storage_buffer(b[binding])
        program["rayCount"].value = N
        program["maxDepth"].value = max_depth
        program["minWeight"].value = min_weight
        groups = -(-N // layout.WORK_GROUPS["RAY_GROUP_SIZE"])
        if groups:
            program.run(group_x=groups)
        ctx.memory_barrier()
        outputs = np.frombuffer(buffers[2].read(), layout.PATH_OUTPUT)[:N * K].reshape(N, K).copy()
        sums = np.frombuffer(buffers[3].read(), layout.PATH_SUMS)[:N].copy()
    finally:
        bvh.release()
        for buffer in buffers:
            buffer.release()
    rgb = lambda name: sums[name][:, :3].astype(np.float64)  # noqa: E731
    return OpticalPaths(rgb("escaped"), rgb("depth_limited"), rgb("dropped"), rgb("absorbed"), outputs,
                        sums["outputs"].astype(np.int64), sums["branches"].astype(np.int64),
                        sums["stack_overflows"].astype(np.int64), sums["hit_overflows"].astype(np.int64))
