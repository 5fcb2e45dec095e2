"""Phong lighting, transfer-function lookup and volume sampling for the reference renderer."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from ..scene.transfer import OPAQUE_EPSILON
from ..scene.transform import transform_points

#: Gradients shorter than this (normalized value w per voxel) leave a sample unshaded.
GRADIENT_EPSILON = 1e-4


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def phong(color, normal, view, points, lights, params) -> np.ndarray:
    """Two-sided Phong reflection (docs/rendering-model.md, "Phong").

    Parameters
    ----------
    color : (K, 3) float
        Base colour c.
    normal : (K, 3) float
        Unit normals; flipped per sample to face the viewer (two-sided).
    view : (K, 3) float
        Unit vectors towards the viewer, ``v = -ray direction``.
    points : (K, 3) float, mm, world
        Shaded positions (for point lights).
    lights : list of Light
        Already resolved (no headlights left: ``light.resolved(camera)``).
    params : Phong
        k_a, k_d, k_s, shininess.

    Returns
    -------
    (K, 3) float64
        ``sum_lights light.color * intensity * (k_a c + k_d c max(n.l, 0) + k_s max(n.h, 0)^shininess)``,
        or ``c`` when there are no lights. Not clamped.
    """
    color = np.asarray(color, dtype=np.float64)
    if not lights:
        return color.copy()
    n = np.where((np.einsum("ij,ij->i", normal, view) < 0)[:, None], -normal, normal)
    out = np.zeros_like(color)
    for light in lights:
        if light.kind == "point":
            l = _unit(np.asarray(light.position, float)[None, :] - points)
        else:  # directional: the light shines along `direction`, so it lies towards -direction
            l = np.broadcast_to(-np.asarray(light.direction, float), n.shape)
        h = _unit(l + view)
        ndl = np.maximum(np.einsum("ij,ij->i", n, l), 0.0)[:, None]
        ndh = np.maximum(np.einsum("ij,ij->i", n, h), 0.0)[:, None]
        term = params.ambient * color + params.diffuse * color * ndl + params.specular * ndh**params.shininess
        out += (np.asarray(light.color, float) * light.intensity)[None, :] * term
    return out


class VolumeSampler:
    """Float64 trilinear sampling of one volume leaf and its transfer function.

    Parameters
    ----------
    leaf : Leaf
        A volume leaf.
    """

    def __init__(self, leaf):
        self.leaf = leaf
        vol, tf = leaf.volume, leaf.transfer_function
        self.data = vol.data.astype(np.float64)
        self.lo, self.hi = vol.value_range
        # value_range makes a constant volume's range min + 1, which rounds back to min beyond
        # |min| = 2^53; w = 0 there whatever the span.
        self.span = self.hi - self.lo if self.hi > self.lo else 1.0
        self.voxel_from_world = np.linalg.inv(leaf.world_from_voxel)
        self.tf = tf
        self.d0, self.d1 = tf.domain
        self.unit = float(tf.unit_distance) if tf.unit_distance is not None else leaf.world_step()

    def values(self, p_voxel) -> np.ndarray:
        """Normalized value w at (K, 3) voxel coordinates: trilinear, clamp to edge."""
        v = map_coordinates(self.data, p_voxel.T, order=1, mode="nearest")
        return (v - self.lo) / self.span

    def tf_coordinate(self, w) -> np.ndarray:
        """TF coordinate u in [0, 1] of normalized values w."""
        if self.tf.relative:
            u = (w - self.d0) / (self.d1 - self.d0)
        else:
            u = (self.lo + w * self.span - self.d0) / (self.d1 - self.d0)
        return np.clip(u, 0.0, 1.0)

    def tf_rgba(self, u) -> np.ndarray:
        """(K, 4) straight RGBA of the TF at coordinate u (exact piecewise linear, thesis Eq. 2.3)."""
        return self.tf.rgba(self.d0 + u * (self.d1 - self.d0))

    def sample(self, p_world, view=None, lights=None):
        """Colour, extinction and TF coordinate of samples at world positions.

        Parameters
        ----------
        p_world : (K, 3) float, mm
        view : (K, 3) float, optional
            Unit vectors to the viewer; needed when the leaf has gradient shading.
        lights : list of resolved Light, optional

        Returns
        -------
        color : (K, 3) float64
            TF colour, Phong-shaded when ``leaf.shading`` is set and |gradient| >= 1e-4.
        sigma : (K,) float64, 1/mm
            ``-ln(1 - min(alpha, 1 - 1e-6)) / unit``.
        u : (K,) float64
            TF coordinate.
        """
        pv = transform_points(self.voxel_from_world, p_world)
        u = self.tf_coordinate(self.values(pv))
        rgba = self.tf_rgba(u)
        alpha = np.minimum(rgba[:, 3], 1.0 - OPAQUE_EPSILON)
        sigma = -np.log1p(-alpha) / self.unit
        color = rgba[:, :3]
        if self.leaf.shading is not None and len(pv):
            color = self._shade(pv, p_world, color, view, lights)
        return color, sigma, u

    def _shade(self, pv, p_world, color, view, lights):
        # Central differences of w, +-1 voxel along each voxel axis (per voxel units).
        K = len(pv)
        offs = np.concatenate([pv + e for e in np.eye(3)] + [pv - e for e in np.eye(3)])
        w = self.values(offs).reshape(6, K)
        g = 0.5 * (w[:3] - w[3:]).T  # (K, 3)
        g_world = g @ self.voxel_from_world[:3, :3]  # = (inv(world_from_voxel)[:3,:3].T @ g) per row
        ok = np.linalg.norm(g, axis=1) >= GRADIENT_EPSILON
        out = color.copy()
        if np.any(ok):
            n = -_unit(g_world[ok])
            out[ok] = phong(color[ok], n, view[ok], p_world[ok], lights, self.leaf.shading)
        return out
