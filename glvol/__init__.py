"""glvol: ray-based medical image generation on the GPU through headless OpenGL 4.3.

The public API: scene objects, the renderers and ``render``.
"""
from .errors import (DeviceLimitError, FragmentOverflowError, GlvolError, GlvolWarning, MeshError, SceneError,
                     ShaderError, TruncatedImageError, TruncatedImageWarning, UnsupportedContextError, ValidationError,
                     VolumeFileError)
from .demo import DemoScene, demo_scene
from .gl.context import create_context, shared_context
from .imageio import read_exr, read_png, write_image
from .render import DepthPeelingRenderer, DualDepthPeelingRenderer, FragmentListRenderer, RenderOptions, RenderResult, render
from .scene import (CSGNode, Camera, Difference, Intersection, Leaf, Light, Material, Mesh, Phong, Scene, Surface,
                    TransferFunction, Union, Volume, orbit)

__version__ = "0.1.0"


def device_info(backend: str = None, device: int = None) -> dict:
    """Vendor, renderer, GL version and the limits glvol relies on, for ``backend`` (on EGL device ``device``)."""
    return shared_context(backend, device).info


def register(ct, xrays, carms, init_pose, options=None, **kwargs):
    """2D/3D registration of a CT to X-rays: :func:`glvol.registration.register` (thesis 5.4.1)."""
    from .registration import register as _register

    return _register(ct, xrays, carms, init_pose, options, **kwargs)


def render_adaptive(renderer, camera, budget_rays=None, threshold=None, **sampler_options):
    """Feature-guided adaptive frame (thesis Ch. 4): :func:`glvol.adaptive.render_adaptive`."""
    from .adaptive import render_adaptive as _render_adaptive

    return _render_adaptive(renderer, camera, budget_rays, threshold, **sampler_options)


def frame_scheduler(renderer, target_ms, mode="hard", **options):
    """Adaptive frames at a guaranteed frame time (thesis 4.4): a :class:`glvol.adaptive.FrameScheduler`."""
    from .adaptive import FrameScheduler

    return FrameScheduler(renderer, target_ms, mode, **options)


def load_scene(path):
    """Load a TOML scene file: a :class:`glvol.scene.io.SceneFile` (scene, camera, render options)."""
    from .scene.io import load_scene as _load

    return _load(path)


__all__ = [
    "Camera", "CSGNode", "Difference", "Intersection", "Leaf", "Light", "Material", "Mesh", "Phong", "Scene",
    "Surface", "TransferFunction", "Union", "Volume", "FragmentListRenderer", "DepthPeelingRenderer", "DualDepthPeelingRenderer", "RenderOptions", "RenderResult",
    "render", "GlvolError", "ValidationError", "SceneError", "MeshError", "VolumeFileError", "GlvolWarning",
    "TruncatedImageError", "TruncatedImageWarning", "ShaderError", "UnsupportedContextError",
    "FragmentOverflowError", "DeviceLimitError", "DemoScene", "demo_scene", "create_context", "shared_context",
    "read_exr", "read_png", "write_image", "device_info", "load_scene", "register", "render_adaptive",
    "frame_scheduler", "orbit",
]
