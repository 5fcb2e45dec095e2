"""Renderers and their passes."""
from .fraglist import (FragmentListBuildPass, FragmentListRenderer, RaycastPass, render, pixels_from_image_coordinates,
                       tiled_pixel_list)
from .depthpeel import DepthPeelingRenderer
from .dualpeel import DualDepthPeelingRenderer
from .options import RenderOptions
from .scene_renderer import RenderResult

__all__ = ["DepthPeelingRenderer", "DualDepthPeelingRenderer", "FragmentListBuildPass", "FragmentListRenderer", "RaycastPass", "RenderResult", "RenderOptions",
           "render", "pixels_from_image_coordinates", "tiled_pixel_list"]
