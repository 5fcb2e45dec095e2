"""Scene description: volumes, transfer functions, materials, meshes, CSG, camera, lights."""
from .camera import Camera, Light, orbit
from .material import Material, Phong, Surface
from .mesh import Mesh
from .scene import CSGNode, Difference, Intersection, Leaf, Scene, Union, volume_box_mesh
from .separable import SeparableGroup
from .transfer import TransferFunction
from .volume import Volume

__all__ = [
    "Camera", "Light", "orbit", "Material", "Phong", "Surface", "Mesh", "CSGNode", "Difference",
    "Intersection", "Leaf", "Scene", "SeparableGroup", "Union", "volume_box_mesh", "TransferFunction", "Volume",
]
