"""Small scenes for the tests: each exercises one feature and renders in well under a second."""
from __future__ import annotations

import numpy as np

from glvol.scene import (Camera, Difference, Intersection, Leaf, Light, Material, Mesh, Phong, Scene, Surface,
                         TransferFunction, Union, Volume, transform)


def ramp_volume(n=24, spacing=1.0, name="ramp") -> Volume:
    """Values i + 2j + 3k: smooth, non-symmetric, so transposed axes show."""
    i, j, k = np.meshgrid(*(np.arange(s) for s in (n, n + 4, n - 4)), indexing="ij")
    return Volume((i + 2 * j + 3 * k).astype(np.float32), spacing=spacing, name=name)


def blob_volume(n=24, name="blob") -> Volume:
    x = np.linspace(-1, 1, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    return Volume((np.exp(-3 * ((X - 0.2) ** 2 + Y**2 + 1.5 * Z**2)) * 200).astype(np.uint8), spacing=1.5, name=name)


def warm_tf(hi=150.0, alpha=0.15) -> TransferFunction:
    return TransferFunction([[0, 1, 0.3, 0, 0], [hi * 0.5, 1, 0.7, 0.2, alpha * 0.5], [hi, 1, 1, 0.6, alpha]], name="warm")


def cool_tf(hi=200.0, alpha=0.2) -> TransferFunction:
    return TransferFunction([[0, 0, 0.3, 1, 0], [hi * 0.3, 0, 0.3, 1, 0], [hi, 0.6, 0.9, 1, alpha]], name="cool")


def look_at(center, distance=90.0, direction=(0.3, -1.0, 0.5), size=40, **kw) -> Camera:
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    c = np.asarray(center, float)
    return Camera(eye=c - d * distance, target=c, up=(0, 0, 1), fov_y=kw.pop("fov_y", 35.0), width=size, height=size, **kw)


def multi_volume_csg_scene() -> Scene:
    """Three overlapping volumes (rotated, anisotropic, uint8), a translucent torus, nested CSG."""
    ramp = ramp_volume(spacing=(1.0, 1.3, 0.8))
    blob = blob_volume()
    a = Leaf(volume=ramp, transfer_function=warm_tf(), world_from_object=transform.euler_xyz((15, -10, 25)), name="ramp")
    b = Leaf(volume=blob, transfer_function=cool_tf(), world_from_object=transform.translation((5, 3, 2)), name="blob")
    c = Leaf(volume=ramp, transfer_function=cool_tf(120, 0.1),
             world_from_object=transform.translation((-6, 8, 4)) @ transform.rotation((0, 0, 1), 40), name="ramp copy")
    cutter = Leaf(material=Material(surface=Surface((1, 1, 1), 0.4)), boundary=Mesh.sphere(9, center=(12, 12, 10)), name="cutter")
    torus = Leaf(material=Material((0.2, 1.0, 0.4), 0.03, Surface((0.8, 1, 0.8), 0.3)), boundary=Mesh.torus(14, 4, 40),
                 world_from_object=transform.translation((14, 14, 10)) @ transform.rotation((1, 0, 0), 60), name="torus")
    window = Leaf(material=Material(), boundary=Mesh.box((0, 0, 0), (30, 30, 30)), name="window")
    return Scene([Difference(Union(a, c), cutter), Intersection(b, window), torus],
                 lights=[Light("headlight"), Light("point", position=(60, -40, 60), intensity=0.5)])


def shaded_scene() -> Scene:
    blob = blob_volume(32)
    tf = TransferFunction([[0, 1, 1, 1, 0], [60, 1, 1, 1, 0], [90, 1, 0.8, 0.6, 0.6]], name="iso-ish")
    leaf = Leaf(volume=blob, transfer_function=tf, shading=Phong(0.2, 0.7, 0.4, 20), name="blob")
    return Scene([leaf], lights=[Light("directional", direction=(0.5, -1.0, -0.3))])


def material_box_scene(sigma=0.05, lo=(0, 0, 0), hi=(20, 20, 20), surface=None) -> Scene:
    return Scene([Leaf(material=Material((1.0, 0.5, 0.25), sigma, surface), boundary=Mesh.box(lo, hi), name="box")])


def box_copies(count, extinction=0.0, name="A") -> list:
    """``count`` leaves on one 10 mm box mesh, each with a 0.5 surface: coincident faces."""
    box = Mesh.box((0, 0, 0), (10, 10, 10))
    return [Leaf(material=Material((1, 0.5, 0), extinction, Surface((1, 1, 1), 0.5)), boundary=box, name=f"{name}{i}")
            for i in range(count)]


def staggered_faces_scene():
    """(scene, camera): front faces 0, 1e-4 and 2e-4 mm behind each other at t = 50 mm, where the
    group tolerance is 1.5e-4 mm. Grouped from each group's first fragment (docs/rendering-model.md)
    the first two are one group and the third a second, so A - B is entered, then left: A's
    surface and B's cut surface, alpha 1 - 0.5 * 0.5. Chained from fragment to fragment all three
    would be one group and draw nothing."""
    a = Leaf(material=Material((1, 0.5, 0), 0.0, Surface((1, 1, 1), 0.5)), boundary=Mesh.box((-5, -5, -10), (5, 5, 0)), name="A")
    link = Leaf(material=Material(), boundary=Mesh.box((-5, -5, -10), (5, 5, -1e-4)), name="link")  # a pure region
    b = Leaf(material=Material((0.2, 0.6, 1), 0.0, Surface((0.2, 0.6, 1), 0.5)), boundary=Mesh.box((-6, -6, -20), (6, 6, -2e-4)),
             name="B")
    camera = Camera(eye=(0, 0, 50), target=(0, 0, 0), up=(0, 1, 0), projection="orthographic", ortho_height=8.0,
                    width=8, height=8)
    return Scene([Difference(a, b), link], lights=[]), camera
