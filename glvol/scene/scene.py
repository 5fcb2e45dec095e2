"""The scene graph: leaves (boundary + interior + transform) under CSG nodes (thesis 3.2, Fig. 3.1).

Semantics of a segment of a ray (the interval between two consecutive fragments):

* A leaf is *inside* when the segment lies inside its boundary mesh.
* A CSG node's value: union = any child; intersection = all children;
  difference = first child and no other child.
* A leaf is *active* when it is inside and every CSG node above it is true.
  Active volumes are sampled and blended; active materials are integrated.
* Top-level items (leaves or CSG roots) are independent: their contents add up
  where they overlap (thesis 3.2.3, multi-volume blending).
* A leaf's surface is drawn at its fragments where the value of its top-level
  item changes across the fragment (so A - A draws nothing, A u A draws A once,
  and the cut surface of a difference is drawn when the cutter has a surface).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation
from ..errors import SceneError, ValidationError
from .camera import Camera, Light
from .material import Material, Phong
from .mesh import Mesh
from .transfer import TransferFunction
from .transform import as_affine
from .volume import Volume


@dataclass(eq=False)
class Leaf:
    """A polyhedral object: boundary mesh, interior (volume + TF, or material), placement.

    Parameters
    ----------
    volume : Volume, optional
        Interior sampled from this volume through ``transfer_function``.
    transfer_function : TransferFunction
        Required with ``volume``.
    material : Material, optional
        Homogeneous interior (material leaves) and the boundary surface (both kinds;
        a volume leaf uses only the material's surface).
    boundary : Mesh, optional
        Region of the leaf in the object frame; default the volume's box.
    world_from_object : (4, 4) float
        Placement of the object frame (mm) in the world.
    shading : Phong, optional
        Gradient (central differences) Phong shading of the volume; None = unshaded.
    emission_only : bool
        No lighting at all under every lighting model (e.g. path-safety views): the leaf
        emits and absorbs along camera rays only; it receives no shading, shadows or
        scattering and casts no shadows (thesis 3.4; docs/rendering-model.md).
    name : str
    """

    volume: Volume = None
    transfer_function: TransferFunction = None
    material: Material = None
    boundary: Mesh = None
    world_from_object: np.ndarray = None
    shading: Phong = None
    name: str = "leaf"
    emission_only: bool = False

    def __post_init__(self):
        self.name = validation.name(self.name, "leaf name")
        what = f"leaf {self.name!r}"
        validation.instance(self.volume, f"{what}: volume", Volume, "make one with Volume(data, spacing) or "
                            "Volume.load(path)", optional=True)
        validation.instance(self.transfer_function, f"{what}: transfer_function", TransferFunction,
                            "e.g. TransferFunction.preset('ct_bone') or TransferFunction(points)", optional=True)
        validation.instance(self.material, f"{what}: material", Material, "e.g. Material(color, extinction)",
                            optional=True)
        validation.instance(self.boundary, f"{what}: boundary", Mesh, "make one with Mesh.sphere(radius), "
                            "Mesh.box(lo, hi) or Mesh.load(path)", optional=True)
        validation.instance(self.shading, f"{what}: shading", Phong, "shading=Phong() shades with the default "
                            "coefficients; None leaves the volume unshaded", optional=True)
        if self.volume is None and self.material is None:
            raise SceneError(f"leaf {self.name!r}: needs a volume (with a transfer function) or a material")
        if self.volume is not None and self.transfer_function is None:
            raise SceneError(f"leaf {self.name!r}: a volume leaf needs a transfer_function")
        if self.volume is None and self.transfer_function is not None:
            raise SceneError(f"leaf {self.name!r}: transfer_function given without a volume")
        if self.volume is None and self.shading is not None:
            raise SceneError(f"leaf {self.name!r}: gradient shading needs a volume")
        self.emission_only = validation.flag(self.emission_only, f"{what}: emission_only")
        if self.emission_only and self.shading is not None:
            raise SceneError(f"leaf {self.name!r}: an emission_only leaf is not lit; drop shading={self.shading!r}")
        #: True when the boundary is the volume's own box (empty-space skipping may replace it).
        self.boundary_is_volume_box = self.boundary is None
        if self.boundary is None:
            if self.volume is None:
                raise SceneError(f"leaf {self.name!r}: a material leaf needs a boundary mesh")
            self.boundary = volume_box_mesh(self.volume)
        if self.material is None:
            self.material = Material(name=f"{self.name}-surface")
        self.world_from_object = as_affine(
            np.eye(4) if self.world_from_object is None else self.world_from_object,
            f"leaf {self.name!r} world_from_object",
        )

    @property
    def is_volume(self) -> bool:
        return self.volume is not None

    @property
    def world_from_voxel(self) -> np.ndarray:
        return self.world_from_object @ self.volume.object_from_voxel

    def world_step(self) -> float:
        """Smallest voxel edge of the volume in world mm (the leaf's sampling step at factor 1)."""
        return float(np.min(np.linalg.norm(self.world_from_voxel[:3, :3], axis=0)))


def volume_box_mesh(volume: Volume) -> Mesh:
    """The box of whole voxels, [-0.5, n - 0.5] in voxel coordinates, in the volume's object frame."""
    from .transform import transform_points

    lo, hi = volume.box_corners_voxel()
    box = Mesh.box(lo, hi, name=f"{volume.name}-box")
    return Mesh(transform_points(volume.object_from_voxel, box.vertices), box.faces, name=box.name)


CSG_OPS = ("union", "intersection", "difference")

#: Most CSG nodes on a path from a top-level item down to a leaf (a top-level leaf: 0, the leaves
#: of ``Union(a, b)``: 1). Not a limit of the GPU: glsl/lib/csg.glsl evaluates the nodes in one
#: loop over their post-order (no stack), so its cost is per node whatever the depth, and glvol
#: walks trees iteratively (:func:`walk_items`). The limit is Python's: ``repr``, ``copy.deepcopy``
#: and ``pickle`` recurse once or more per level and fail near 160-250 levels under the default
#: recursion limit of 1000, so a deeper tree is a scene that cannot be printed, copied or sent to
#: a worker process. Chains of one op flatten into one node (a union of unions is one union, and
#: ``difference(difference(a, b), c)`` is ``difference(a, b, c)``), which is faster on the GPU too.
MAX_CSG_DEPTH = 128

_FLATTEN_HINT = ("flatten chains of one op into one node: a union of unions is one union (Union(a, b, c)), "
                 "likewise intersections, and Difference(Difference(a, b), c) is Difference(a, b, c)")


@dataclass(eq=False)
class CSGNode:
    """A CSG operation over leaves and other nodes, nested at most :data:`MAX_CSG_DEPTH` levels."""

    op: str
    children: list
    name: str = "csg"

    def __post_init__(self):
        self.name = validation.name(self.name, "csg node name")
        self.op = validation.choice(self.op, f"csg {self.name!r}: op", CSG_OPS)
        if isinstance(self.children, (Leaf, CSGNode)):
            raise SceneError(f"csg {self.name!r}: children must be a list, got a single {type(self.children).__name__}; "
                             f"pass [child] (or Union(child, ...))")
        if isinstance(self.children, (str, bytes, dict)) or not hasattr(self.children, "__iter__"):
            raise SceneError(f"csg {self.name!r}: children must be a list of Leaf or CSG nodes, got "
                             f"{validation.shown(self.children)}")
        self.children = list(self.children)
        if len(self.children) < 1 or (self.op == "difference" and len(self.children) < 2):
            raise SceneError(f"csg {self.name!r}: {self.op} needs {'two' if self.op == 'difference' else 'one'} or more children")
        for c in self.children:
            if not isinstance(c, (Leaf, CSGNode)):
                raise SceneError(f"csg {self.name!r}: children must be Leaf or CSG nodes, got {type(c).__name__}")


def Union(*children, name="union") -> CSGNode:
    return CSGNode("union", list(children), name)


def Intersection(*children, name="intersection") -> CSGNode:
    return CSGNode("intersection", list(children), name)


def Difference(first, *rest, name="difference") -> CSGNode:
    """``first`` minus the union of ``rest``."""
    return CSGNode("difference", [first, *rest], name)


def walk_items(items, scene_name: str = "scene"):
    """Every node under ``items`` with its depth, depth first in item order (pre-order), iteratively.

    Yields ``(node, depth)``: a top-level item has depth 0, a child of a depth-d node depth d + 1,
    so a leaf's depth is the number of CSG nodes above it. Linear in the number of nodes, and
    the one walk that checks what a tree must be (raises :class:`SceneError`):

    * every item and child is a Leaf or a CSGNode (children lists may be changed after the node
      was made);
    * every node appears once: a leaf or node used twice, or a node that contains itself (a
      cycle, made by appending to ``children``), is named;
    * no leaf lies deeper than :data:`MAX_CSG_DEPTH`.
    """
    seen = set()
    stack = [(item, 0) for item in reversed(items)]
    while stack:
        node, depth = stack.pop()
        if not isinstance(node, (Leaf, CSGNode)):
            raise SceneError(f"scene {scene_name!r}: items must be Leaf or CSG nodes, got {type(node).__name__}")
        if id(node) in seen:
            if isinstance(node, Leaf):
                raise SceneError(
                    f"leaf {node.name!r} appears twice in scene {scene_name!r}; make a second Leaf "
                    "that references the same mesh or volume (instancing)"
                )
            raise SceneError(f"csg node {node.name!r} appears twice in scene {scene_name!r} (or contains itself); "
                             "a node has one parent: build a second node over new leaves")
        seen.add(id(node))
        if isinstance(node, CSGNode):
            if depth + 1 > MAX_CSG_DEPTH:
                raise SceneError(f"csg node {node.name!r} in scene {scene_name!r} lies {depth + 1} CSG levels deep; "
                                 f"at most {MAX_CSG_DEPTH} (MAX_CSG_DEPTH): {_FLATTEN_HINT}")
            stack.extend((c, depth + 1) for c in reversed(node.children))
        yield node, depth


@dataclass(eq=False)
class Scene:
    """Top-level items (leaves or CSG roots), lights, background and an optional default camera.

    ``separable``: :class:`~glvol.scene.separable.SeparableGroup` objects, volume leaves whose
    TFs combine per sample by AND or OR (thesis 8.1; leaves given by name are resolved here).

    An empty scene (``Scene()``, ``Scene([])``) is a scene being built: items come with
    :meth:`add`. It has no bounds (:meth:`bounds` and :meth:`default_camera` raise) and the
    renderers refuse it ("has nothing to render"), as the scene files refuse a file without
    objects; it is never drawn as an empty image by accident of a missing item.
    """

    items: list = field(default_factory=list)
    lights: list = field(default_factory=lambda: [Light("headlight")])
    background: tuple = (0.0, 0.0, 0.0)
    camera: Camera = None
    name: str = "scene"
    #: SeparableGroup list (glvol/scene/separable.py): volume leaves classified together per sample.
    separable: list = field(default_factory=list)

    def __post_init__(self):
        self.name = validation.name(self.name, "scene name")
        what = f"scene {self.name!r}"
        self.items = validation.items(self.items, f"{what}: items", (Leaf, CSGNode), "pass a list: Scene([leaf])")
        self.lights = validation.items(self.lights, f"{what}: lights", Light,
                                       "pass a list: lights=[light] (lights=[] for none)")
        self.background = tuple(float(x) for x in validation.vector(self.background, f"{what}: background colour",
                                                                 lo=0.0, hi=1.0, broadcast=True))
        validation.instance(self.camera, f"{what}: camera", Camera, "e.g. Camera(eye, target, up)", optional=True)
        for _ in walk_items(self.items, self.name):  # types, each node once, no cycles, depth
            pass
        from .separable import check_groups

        self.separable = check_groups(self.separable, self.leaves(), self.name)

    def add(self, item):
        """Append a top-level item; the scene is unchanged when the item is rejected."""
        self.items.append(item)
        try:
            self.__post_init__()
        except ValidationError:
            self.items.pop()
            raise
        return item

    def leaves(self) -> list:
        """All leaves, depth first in item order."""
        return [node for node, _ in walk_items(self.items, self.name) if isinstance(node, Leaf)]

    @property
    def has_csg(self) -> bool:
        return any(isinstance(i, CSGNode) for i in self.items)

    def bounds(self) -> np.ndarray:
        """(2, 3) world bounding box of all leaf boundaries."""
        from .transform import transform_points

        if not self.items:
            raise SceneError(f"scene {self.name!r} is empty: it has no bounds; add a Leaf or CSGNode first (Scene.add)")
        pts = np.concatenate([transform_points(l.world_from_object, l.boundary.vertices) for l in self.leaves()])
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def default_camera(self, width=512, height=512, direction=(0.3, -1.0, 0.4), fov_y=30.0) -> Camera:
        """A perspective camera that frames the whole scene from ``direction``."""
        d = validation.vector(direction, "default_camera direction")
        if not np.any(d):
            raise SceneError("default_camera direction must not be zero, got [0, 0, 0]")
        fov_y = validation.number(fov_y, "default_camera fov_y", lo=0.0, hi=180.0, lo_open=True, hi_open=True,
                                  unit="degrees")
        lo, hi = self.bounds()
        center = (lo + hi) / 2
        radius = float(np.linalg.norm(hi - lo) / 2)
        d /= np.linalg.norm(d)
        distance = radius / np.sin(np.radians(fov_y) / 2) * 1.05
        up = (0.0, 0.0, 1.0) if abs(d[2]) < 0.99 else (0.0, 1.0, 0.0)
        return Camera(center - d * distance, center, up, fov_y, width=width, height=height)
