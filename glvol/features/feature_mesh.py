"""A triangle mesh whose feature lines steer adaptive sampling: its curvature and lines
(:class:`~glvol.features.lines.FeatureLines`, computed once) and the segments of each line kind
for a camera in the world (thesis 4.3.1, 4.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GlvolError
from ..scene.camera import Camera
from .lines import FeatureLines

#: The line kinds :meth:`FeatureMesh.segments` draws (the feature buffer's priority table has one entry each).
FEATURE_KINDS = ("contours", "exterior_silhouette", "ridges", "valleys", "suggestive_contours", "suggestive_highlights")


@dataclass(eq=False)
class FeatureMesh:
    """A triangle mesh whose lines go into the feature buffer.

    Attributes
    ----------
    vertices : (n, 3) float, object frame (mm)
    faces : (m, 3) int
    world_from_object : (4, 4) float
    name : str
    build_ms : float
        Time to extract it (iso-surfaces), ms.
    weight : float in [0, 1]
        Scales the priorities of its lines: 1 for mesh boundaries, the
        :func:`~glvol.adaptive.features.surface_opacity`
        for the iso-surface of a translucent volume.
    """

    vertices: np.ndarray
    faces: np.ndarray
    world_from_object: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "feature mesh"
    build_ms: float = 0.0
    weight: float = 1.0
    _lines: FeatureLines = field(default=None, repr=False)

    def __post_init__(self):
        if not 0.0 <= float(self.weight) <= 1.0:
            raise GlvolError(f"feature mesh {self.name!r}: weight must lie in [0, 1], got {self.weight!r}")
        self.weight = float(self.weight)

    @property
    def lines(self) -> FeatureLines:
        """Curvature and lines of this mesh (computed on first use, then cached)."""
        if self._lines is None:
            self._lines = FeatureLines(self.vertices, self.faces)
        return self._lines

    def object_camera(self, camera: Camera) -> Camera:
        """``camera`` expressed in the object frame (contours are invariant under affine maps)."""
        if np.allclose(self.world_from_object, np.eye(4)):
            return camera
        object_from_world = np.linalg.inv(self.world_from_object)
        point = lambda p: object_from_world[:3, :3] @ p + object_from_world[:3, 3]
        return Camera(point(camera.eye), point(camera.target), object_from_world[:3, :3] @ camera.up, camera.fov_y,
                      camera.projection, camera.ortho_height, camera.width, camera.height)

    def segments(self, kind: str, camera: Camera) -> np.ndarray:
        """(k, 2, 3) float segments of ``kind`` for ``camera``, object frame."""
        lines = self.lines
        view = self.object_camera(camera)
        if kind == "contours":
            return lines.contours(view).segments
        if kind == "exterior_silhouette":
            if view.projection == "perspective":
                # The silhouette test projects the mesh through the eye: it needs the mesh in front.
                depth = (self.vertices - view.eye) @ (view.target - view.eye)
                if np.all(depth <= 0):
                    return np.zeros((0, 2, 3))          # behind the camera: nothing to see
                if np.any(depth <= 0):
                    return lines.contours(view).segments  # partly behind: every contour (a superset)
            return lines.exterior_silhouette(view).segments
        if kind == "suggestive_contours":
            return lines.suggestive_contours(view).segments
        if kind == "suggestive_highlights":
            return lines.suggestive_highlights(view).segments
        if kind == "ridges":
            return lines.ridges().segments
        if kind == "valleys":
            return lines.valleys().segments
        raise GlvolError(f"unknown feature kind {kind!r}; known: {', '.join(FEATURE_KINDS)}")
