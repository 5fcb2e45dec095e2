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

from ..errors import SceneError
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
        if self.volume is None and self.material is None:
            raise SceneError(f"leaf {self.name!r}: needs a volume (with a transfer function) or a material")
        if self.volume is not None and self.transfer_function is None:
            raise SceneError(f"leaf {self.name!r}: a volume leaf needs a transfer_function")
        if self.volume is None and self.transfer_function is not None:
            raise SceneError(f"leaf {self.name!r}: transfer_function given without a volume")
        if self.volume is None and self.shading is not None:
            raise SceneError(f"leaf {self.name!r}: gradient shading needs a volume")
        self.emission_only = bool(self.emission_only)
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


@dataclass(eq=False)
class CSGNode:
    """A CSG operation over leaves and other nodes (any depth)."""

    op: str
    children: list
    name: str = "csg"

    def __post_init__(self):
        if self.op not in CSG_OPS:
            raise SceneError(f"csg {self.name!r}: op must be one of {CSG_OPS}, got {self.op!r}")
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


@dataclass(eq=False)
class Scene:
    """Top-level items (leaves or CSG roots), lights, background and an optional default camera."""

    items: list = field(default_factory=list)
    lights: list = field(default_factory=lambda: [Light("headlight")])
    background: tuple = (0.0, 0.0, 0.0)
    camera: Camera = None
    name: str = "scene"

    def __post_init__(self):
        self.items = list(self.items)
        self.background = tuple(float(x) for x in np.broadcast_to(np.asarray(self.background, float), (3,)))
        seen = set()
        for leaf in self.leaves():
            if id(leaf) in seen:
                raise SceneError(
                    f"leaf {leaf.name!r} appears twice in scene {self.name!r}; make a second Leaf "
                    "that references the same mesh or volume (instancing)"
                )
            seen.add(id(leaf))
        for light in self.lights:
            if not isinstance(light, Light):
                raise SceneError(f"scene {self.name!r}: lights must be Light objects, got {type(light).__name__}")

    def add(self, item):
        """Append a top-level item; the scene is unchanged when the item is rejected."""
        self.items.append(item)
        try:
            self.__post_init__()
        except SceneError:
            self.items.pop()
            raise
        return item

    def leaves(self) -> list:
        """All leaves, depth first in item order."""
        out = []

        def walk(node):
            if isinstance(node, Leaf):
                out.append(node)
            elif isinstance(node, CSGNode):
                for c in node.children:
                    walk(c)
            else:
                raise SceneError(f"scene {self.name!r}: items must be Leaf or CSG nodes, got {type(node).__name__}")

        for item in self.items:
            walk(item)
        return out

    @property
    def has_csg(self) -> bool:
        return any(isinstance(i, CSGNode) for i in self.items)

    def bounds(self) -> np.ndarray:
        """(2, 3) world bounding box of all leaf boundaries."""
        from .transform import transform_points

        if not self.items:
            raise SceneError(f"scene {self.name!r} is empty")
        pts = np.concatenate([transform_points(l.world_from_object, l.boundary.vertices) for l in self.leaves()])
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def default_camera(self, width=512, height=512, direction=(0.3, -1.0, 0.4), fov_y=30.0) -> Camera:
        """A perspective camera that frames the whole scene from ``direction``."""
        lo, hi = self.bounds()
        center = (lo + hi) / 2
        radius = float(np.linalg.norm(hi - lo) / 2)
        d = np.asarray(direction, float)
        d /= np.linalg.norm(d)
        distance = radius / np.sin(np.radians(fov_y) / 2) * 1.05
        up = (0.0, 0.0, 1.0) if abs(d[2]) < 0.99 else (0.0, 1.0, 0.0)
        return Camera(center - d * distance, center, up, fov_y, width=width, height=height)
