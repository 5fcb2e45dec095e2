"""Mesh curvature and object-space feature lines for feature-guided adaptive sampling (thesis 4.3.1, 4.5).

``compute_curvature`` estimates principal curvatures, directions and the curvature-derivative tensor
(Rusinkiewicz 2004); ``FeatureLines`` extracts contours, the exterior silhouette, suggestive contours
and highlights (view-dependent) and ridges and valleys (view-independent, cached) as line segments;
``FeatureMesh`` holds a placed mesh with its lines, and ``iso_surface`` extracts one from a volume
(marching cubes, thesis 4.6.2).
"""
from .curvature import Curvature, compute_curvature, corner_areas, max_vertex_normals
from .feature_mesh import FEATURE_KINDS, FeatureMesh
from .isosurface import MARCHING_VOXELS, iso_surface, marching_step
from .lines import FeatureLines, LineSet, view_terms
from .gpu_lines import GpuFeatureLines

__all__ = ["Curvature", "compute_curvature", "corner_areas", "max_vertex_normals", "FEATURE_KINDS", "FeatureMesh",
           "MARCHING_VOXELS", "iso_surface", "marching_step", "FeatureLines", "LineSet", "view_terms",
           "GpuFeatureLines"]
