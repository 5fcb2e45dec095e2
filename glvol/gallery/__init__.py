"""Transfer-function design galleries (thesis Chapter 8, Figs. 8.1-8.5): the page over :mod:`glvol.tf`.

``build_gallery(data, out_dir)`` analyses volumes, renders a thumbnail per TF found (and per
useful AND / OR pair of registered volumes) and writes a self-contained static page;
``GalleryServer(out_dir)`` serves it with rendering on demand (combine thumbnails, adjust
opacity and colour, rotate, export a scene file). See docs/gallery.md.

Modules: ``model`` (entries, layers, the union of TFs, scenes and scene files), ``render`` (a
frame of layers; the server's one-context render worker), ``build`` (``glvol gallery``),
``server`` (``glvol gallery serve``), ``static/`` (the page: HTML, CSS, JS).
"""
from .build import Gallery, Plan, build_gallery, contact_sheet, load_source, plan_gallery
from .model import Entry, Layer, Source, View, adjusted, and_volume, combined_layers, scene_text, union_tf
from .server import GalleryServer

__all__ = ["Gallery", "Plan", "plan_gallery", "build_gallery", "contact_sheet", "load_source", "Entry", "Layer", "Source", "View",
           "adjusted", "and_volume", "combined_layers", "scene_text", "union_tf", "GalleryServer"]
