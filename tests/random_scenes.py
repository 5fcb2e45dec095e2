"""Random scenes for the differential test of the GPU renderer against the float64 reference.

Hypothesis strategies (they shrink: a failing scene is reduced to fewer leaves, simpler meshes,
identity placements and a smaller CSG tree, and its recipe is printed). What they draw, in a
world of about 40 mm:

* volumes: grids of 2 to 7 voxels a side, uint8 / uint16 / int16 / float32, values constant,
  linear, smooth or noise, placed by anisotropic spacing or a rotated, sheared
  ``object_from_voxel``; a boundary that is the volume's box or a mesh that may reach past it;
* closed meshes: boxes, icospheres, cylinders, tori and convex hulls of random points;
* placements: rotation, translation, anisotropic scaling and mirroring;
* CSG trees: union, intersection and difference, at most :data:`MAX_CSG_LEVELS` levels, at
  most :data:`MAX_LEAVES` leaves, with deliberately coincident and touching faces: a leaf on
  the same boundary and placement as an earlier one, and a box that shares part of a face with
  an earlier box (touching it from outside, or lying inside it against that face);
* cameras: perspective or orthographic, 24 to 48 pixels a side, outside the scene, inside an
  object, or with the eye on a box face (the rule of docs/rendering-model.md, "The eye on a
  boundary");
* lights (none, headlight, directional, point), surfaces, gradient shading, step factor, early
  termination and MIP.

Each scene carries a ``recipe``: the Python that builds it, so a failure can be replayed
outside hypothesis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st

from glvol.scene import (Camera, CSGNode, Difference, Intersection, Leaf, Light, Material, Mesh, Phong, Scene,
                         Surface, TransferFunction, Union, Volume, transform)

#: Most leaves of a random scene: few enough that a ray crosses well under K = 64 fragments.
MAX_LEAVES = 7
#: Most CSG levels above a leaf (issue 19: depth <= 4).
MAX_CSG_LEVELS = 4
#: Image sides in pixels: small, so that a scene costs well under a second on llvmpipe.
MIN_PIXELS, MAX_PIXELS = 24, 48


@dataclass
class RandomScene:
    """A generated scene, the camera that views it, the render options and how it was built."""

    scene: Scene
    camera: Camera
    options: dict = field(default_factory=dict)
    recipe: list = field(default_factory=list)

    def describe(self) -> str:
        """The recipe, camera and options as Python (``replay`` runs it)."""
        return "\n".join(self.recipe + [f"camera = {_camera_recipe(self.camera)}", f"options = {self.options!r}"])


# ---- numbers ----------------------------------------------------------------------------------


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def unit_vectors(draw):
    v = np.array([draw(_floats(-1, 1)) for _ in range(3)])
    n = np.linalg.norm(v)
    return np.array([0.3, -1.0, 0.5]) / np.linalg.norm([0.3, -1.0, 0.5]) if n < 1e-3 else v / n


@st.composite
def placements(draw, max_offset=8.0):
    """(matrix, recipe): world_from_object, identity when shrunk."""
    parts, m = [], np.eye(4)
    if draw(st.booleans()):
        factors = [draw(_floats(0.6, 1.6)) for _ in range(3)]
        if draw(st.booleans()):
            factors[draw(st.integers(0, 2))] *= -1.0  # mirrored: the winding flips
        m = transform.scaling(factors) @ m
        parts.append(f"transform.scaling({_round(factors)})")
    if draw(st.booleans()):
        axis, angle = draw(unit_vectors()), draw(_floats(-180, 180))
        m = transform.rotation(axis, angle) @ m
        parts.append(f"transform.rotation({_round(axis)}, {angle:.17g})")
    if draw(st.booleans()):
        offset = [draw(_floats(-max_offset, max_offset)) for _ in range(3)]
        m = transform.translation(offset) @ m
        parts.append(f"transform.translation({_round(offset)})")
    return m, " @ ".join(reversed(parts)) if parts else "np.eye(4)"


# ---- meshes ----------------------------------------------------------------------------------


@dataclass
class Shape:
    """A closed mesh in its object frame, how to build it, and a point inside it (for cameras)."""

    mesh: Mesh
    recipe: str
    inside: np.ndarray
    box: tuple = None  # (lo, hi) of a box mesh


@st.composite
def shapes(draw):
    kind = draw(st.sampled_from(["box", "sphere", "cylinder", "torus", "hull"]))
    if kind == "box":
        lo = np.array([draw(_floats(-8, 2)) for _ in range(3)])
        hi = lo + [draw(_floats(1, 12)) for _ in range(3)]
        return box_shape(lo, hi)
    if kind == "sphere":
        r, c = draw(_floats(1, 8)), [draw(_floats(-3, 3)) for _ in range(3)]
        sub = draw(st.integers(1, 2))
        return Shape(Mesh.sphere(r, c, subdivisions=sub), f"Mesh.sphere({r:.17g}, {_round(c)}, subdivisions={sub})",
                     np.asarray(c) + [0.3 * r, -0.2 * r, 0.1 * r])
    if kind == "cylinder":
        r, h, n = draw(_floats(1, 6)), draw(_floats(1, 14)), draw(st.integers(8, 24))
        return Shape(Mesh.cylinder(r, h, n), f"Mesh.cylinder({r:.17g}, {h:.17g}, {n})", np.array([0.2 * r, 0.1 * r, 0.2 * h]))
    if kind == "torus":
        major = draw(_floats(3, 8))
        minor = draw(_floats(0.8, 0.6 * major))
        n = draw(st.integers(12, 24))
        return Shape(Mesh.torus(major, minor, n), f"Mesh.torus({major:.17g}, {minor:.17g}, {n})",
                     np.array([major, 0.0, 0.1 * minor]))
    seed = draw(st.integers(0, 2**32 - 1))
    points = hull_points(seed)
    import trimesh

    hull = trimesh.convex.convex_hull(points)
    return Shape(Mesh.from_trimesh(hull, "hull"), f"Mesh.from_trimesh(trimesh.convex.convex_hull(hull_points({seed})))",
                 points.mean(axis=0))


def hull_points(seed) -> np.ndarray:
    """(12, 3) random points of a convex hull, up to 16 mm across."""
    return np.random.default_rng(seed).uniform(-8, 8, size=(12, 3))


def box_shape(lo, hi) -> Shape:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Shape(Mesh.box(lo, hi), f"Mesh.box({_round(lo)}, {_round(hi)})", (lo + hi) / 2, (lo, hi))


@st.composite
def face_sharing_boxes(draw, box):
    """A box that shares part of one face of ``box``: outside it (touching) or inside it, against that face."""
    lo, hi = box
    axis, side = draw(st.integers(0, 2)), draw(st.sampled_from([-1, 1]))
    outside = draw(st.booleans())
    depth = draw(_floats(0.5, 6)) if outside else draw(_floats(0.2, 0.9)) * (hi[axis] - lo[axis])
    new_lo, new_hi = lo.copy(), hi.copy()
    face = hi[axis] if side > 0 else lo[axis]
    inward = -side if not outside else side
    new_lo[axis], new_hi[axis] = sorted((face, face + inward * depth))
    for k in range(3):
        if k != axis and draw(st.booleans()):  # a part of the face, not all of it
            a, b = sorted((draw(_floats(lo[k] - 3, hi[k] + 3)), draw(_floats(lo[k] - 3, hi[k] + 3))))
            if b - a > 0.5:
                new_lo[k], new_hi[k] = a, b
    return box_shape(new_lo, new_hi)


# ---- interiors -------------------------------------------------------------------------------


def volume_data(kind: str, shape, dtype: str, seed: int) -> np.ndarray:
    """Voxel values of ``kind`` (constant, linear, smooth, noise) in ``dtype``, from ``seed``."""
    rng = np.random.default_rng(seed)
    i, j, k = np.meshgrid(*(np.linspace(0, 1, n) for n in shape), indexing="ij")
    if kind == "constant":
        u = np.full(shape, rng.uniform(0.2, 0.9))
    elif kind == "linear":
        w = rng.uniform(-1, 1, 3)
        u = w[0] * i + w[1] * j + w[2] * k
    elif kind == "smooth":
        c = rng.uniform(0, 1, 3)
        u = np.exp(-4 * ((i - c[0]) ** 2 + (j - c[1]) ** 2 + (k - c[2]) ** 2))
    else:
        u = rng.uniform(0, 1, shape)
    u = (u - u.min()) / (np.ptp(u) or 1.0) if kind != "constant" else u
    scale = {"uint8": 255, "uint16": 4000, "int16": 3000, "float32": 7.5}[dtype]
    offset = {"uint8": 0, "uint16": 0, "int16": -1500, "float32": -2.0}[dtype]
    return (offset + scale * u).astype(dtype)


@st.composite
def volumes(draw):
    """(Volume, recipe)."""
    shape = tuple(draw(st.integers(2, 7)) for _ in range(3))
    kind = draw(st.sampled_from(["linear", "smooth", "noise", "constant"]))
    dtype = draw(st.sampled_from(["uint8", "uint16", "int16", "float32"]))
    seed = draw(st.integers(0, 2**32 - 1))
    data = f"volume_data({kind!r}, {shape}, {dtype!r}, {seed})"
    if draw(st.booleans()):
        spacing = [draw(_floats(0.7, 3.0)) for _ in range(3)]
        return Volume(volume_data(kind, shape, dtype, seed), spacing=spacing), f"Volume({data}, spacing={_round(spacing)})"
    # A rotated, sheared, anisotropic voxel grid.
    m = np.eye(4)
    m[:3, :3] = np.diag([draw(_floats(0.7, 3.0)) for _ in range(3)])
    m[0, 1], m[1, 2] = draw(_floats(-0.6, 0.6)), draw(_floats(-0.6, 0.6))
    axis, angle = draw(unit_vectors()), draw(_floats(-180, 180))
    m = transform.rotation(axis, angle) @ m
    text = f"Volume({data}, object_from_voxel=np.array({_round(m.tolist())}))"
    return Volume(volume_data(kind, shape, dtype, seed), object_from_voxel=m), text


@st.composite
def transfer_functions(draw, volume: Volume):
    """(TransferFunction, recipe): 2 to 4 points over the volume's values, moderate alphas."""
    lo, hi = volume.value_range
    relative = draw(st.booleans())
    a, b = (0.0, 1.0) if relative else (lo, hi)
    n = draw(st.integers(2, 4))
    # Points at least a fifth of the range apart keep the TF smooth on its 4096-entry table.
    start = draw(_floats(-0.3, 0.1))
    values = [a + (b - a) * (start + 0.4 * q + draw(_floats(0, 0.2))) for q in range(n)]
    rows = [[v, draw(_floats(0, 1)), draw(_floats(0, 1)), draw(_floats(0, 1)), draw(_floats(0, 0.6))] for v in values]
    unit = draw(st.one_of(st.none(), _floats(0.5, 4.0)))
    tf = TransferFunction(rows, unit_distance=unit, relative=relative)
    return tf, f"TransferFunction({_round(rows)}, unit_distance={unit!r}, relative={relative})"


@st.composite
def surfaces(draw):
    """(Surface or None, recipe)."""
    if not draw(st.booleans()):
        return None, "None"
    color = [draw(_floats(0, 1)) for _ in range(3)]
    opacity = draw(_floats(0.05, 1.0))
    phong = Phong(draw(_floats(0, 0.5)), draw(_floats(0, 1)), draw(_floats(0, 0.6)), draw(_floats(1, 40)))
    text = f"Surface({_round(color)}, {opacity:.17g}, Phong(*{_round(phong.as_vec4())}))"
    return Surface(color, opacity, phong), text


@st.composite
def materials(draw):
    surface, surface_text = draw(surfaces())
    color = [draw(_floats(0, 1)) for _ in range(3)]
    sigma = 0.0 if draw(st.booleans()) else draw(_floats(0.005, 0.3))
    return Material(color, sigma, surface), f"Material({_round(color)}, {sigma!r}, {surface_text})"


# ---- leaves and CSG trees ----------------------------------------------------------------------


@dataclass
class _Build:
    """What a scene being drawn has made so far: earlier leaves' shapes (for coincident faces)."""

    leaves: int = 0
    limit: int = MAX_LEAVES  # leaves L0 .. L(limit - 1) may be made
    shapes: list = field(default_factory=list)  # (Shape, placement, placement recipe)
    lines: list = field(default_factory=list)
    volume_leaves: int = 0
    #: MIP scenes: every volume leaf takes the first one's TF, as (name, TF) (see random_scenes).
    one_tf: bool = False
    tf: tuple = None


@st.composite
def leaves(draw, build: _Build):
    """A leaf: fresh, on an earlier leaf's boundary and placement, or a box sharing a face with an earlier box."""
    name = f"L{build.leaves}"
    build.leaves += 1
    origin = draw(st.sampled_from(["fresh", "same boundary", "shared face"])) if build.shapes else "fresh"
    boxes = [s for s in build.shapes if s[0].box is not None]
    if origin == "shared face" and not boxes:
        origin = "same boundary"
    if origin == "fresh":
        shape = None if draw(st.booleans()) else draw(shapes())  # None: a volume's own box
        placement, placement_text = draw(placements())
    elif origin == "same boundary":
        shape, placement, placement_text = draw(st.sampled_from(build.shapes))
    else:
        box, placement, placement_text = draw(st.sampled_from(boxes))
        shape = draw(face_sharing_boxes(box.box))
    is_volume = shape is None or (build.volume_leaves < 3 and draw(st.integers(0, 3)) == 0)
    if is_volume:
        build.volume_leaves += 1
        volume, volume_text = draw(volumes())
        if build.one_tf and build.tf is not None:
            tf, tf_text = build.tf[1], f"{build.tf[0]}.transfer_function"
        else:
            tf, tf_text = draw(transfer_functions(volume))
            build.tf = (name, tf)
        surface, surface_text = draw(surfaces())
        shading = Phong(draw(_floats(0, 0.5)), draw(_floats(0, 1)), draw(_floats(0, 0.6)), draw(_floats(1, 40))) \
            if draw(st.booleans()) else None
        leaf = Leaf(volume=volume, transfer_function=tf, material=Material(surface=surface),
                    boundary=None if shape is None else shape.mesh, world_from_object=placement, shading=shading, name=name)
        build.lines.append(f"{name} = Leaf(volume={volume_text}, transfer_function={tf_text}, "
                           f"material=Material(surface={surface_text}), boundary={shape.recipe if shape else None}, "
                           f"world_from_object={placement_text}, "
                           f"shading={f'Phong(*{_round(shading.as_vec4())})' if shading else None}, name={name!r})")
        if shape is None:
            lo, hi = volume.box_corners_voxel()
            shape = Shape(leaf.boundary, f"{name}.boundary", transform.transform_points(volume.object_from_voxel,
                                                                                         (lo + hi)[None] / 2)[0])
    else:
        material, material_text = draw(materials())
        leaf = Leaf(material=material, boundary=shape.mesh, world_from_object=placement, name=name)
        build.lines.append(f"{name} = Leaf(material={material_text}, boundary={shape.recipe}, "
                           f"world_from_object={placement_text}, name={name!r})")
    build.shapes.append((shape, placement, placement_text))
    return leaf, name


@st.composite
def csg_items(draw, build: _Build, levels=MAX_CSG_LEVELS, limit=None):
    """(item, recipe): a leaf or a CSG node over 2 or 3 children, at most ``levels`` levels deep,
    with leaves up to index ``limit`` (default ``build.limit``)."""
    limit = build.limit if limit is None else limit
    room = limit - build.leaves
    if levels == 0 or room < 2 or not draw(st.booleans()):
        return draw(leaves(build))
    op = draw(st.sampled_from([Union, Intersection, Difference]))
    n = draw(st.integers(2, min(3, room)))
    # Each child leaves room for one leaf per child after it.
    children = [draw(csg_items(build, levels - 1, limit - (n - 1 - k))) for k in range(n)]
    return op(*(c for c, _ in children)), f"{op.__name__}({', '.join(t for _, t in children)})"


@st.composite
def lights(draw):
    out, text = [], []
    for _ in range(draw(st.integers(0, 2))):
        kind = draw(st.sampled_from(["headlight", "directional", "point"]))
        intensity = draw(_floats(0.3, 1.0))
        if kind == "headlight":
            out.append(Light("headlight", intensity=intensity))
            text.append(f"Light('headlight', intensity={intensity!r})")
        elif kind == "directional":
            d = draw(unit_vectors())
            out.append(Light("directional", direction=d, intensity=intensity))
            text.append(f"Light('directional', direction={_round(d)}, intensity={intensity!r})")
        else:
            p = [draw(_floats(-60, 60)) for _ in range(3)]
            out.append(Light("point", position=p, intensity=intensity))
            text.append(f"Light('point', position={_round(p)}, intensity={intensity!r})")
    return out, "[" + ", ".join(text) + "]"


# ---- cameras ---------------------------------------------------------------------------------


@st.composite
def cameras(draw, scene: Scene, build: _Build):
    """Outside the scene looking at it, inside an object, or with the eye on a box face."""
    width, height = draw(st.integers(MIN_PIXELS, MAX_PIXELS)), draw(st.integers(MIN_PIXELS, MAX_PIXELS))
    projection = draw(st.sampled_from(["perspective", "orthographic"]))
    fov = draw(_floats(20, 80))
    lo, hi = scene.bounds()
    center, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    where = draw(st.sampled_from(["outside", "inside", "on a face"]))
    boxes = [s for s in build.shapes if s[0].box is not None]
    if where == "on a face" and not boxes:
        where = "inside"
    if where == "outside":
        direction = draw(unit_vectors())
        eye = center - direction * radius * draw(_floats(1.3, 3.0)) / np.sin(np.radians(fov) / 2) * 0.5
        target = center + [draw(_floats(-0.2, 0.2)) * radius for _ in range(3)]
    elif where == "inside":
        shape, placement, _ = draw(st.sampled_from(build.shapes))
        eye = transform.transform_points(placement, shape.inside[None])[0]
        target = eye + draw(unit_vectors())
    else:
        (box, placement, _) = draw(st.sampled_from(boxes))
        lo_b, hi_b = box.box
        axis, side = draw(st.integers(0, 2)), draw(st.sampled_from([0, 1]))
        p = lo_b + (hi_b - lo_b) * [draw(_floats(0.1, 0.9)) for _ in range(3)]
        p[axis] = (lo_b, hi_b)[side][axis]
        eye = transform.transform_points(placement, p[None])[0]
        target = eye + draw(unit_vectors())
    up = draw(unit_vectors())
    if np.linalg.norm(np.cross(target - eye, up)) < 0.1 * np.linalg.norm(target - eye):
        up = np.cross(target - eye, [0.36, 0.48, 0.8])
    ortho_height = 2.2 * radius if where == "outside" else draw(_floats(4, 2.2 * radius + 4))
    return Camera(eye, target, up, fov_y=fov, projection=projection, ortho_height=ortho_height, width=width, height=height)


def _camera_recipe(c: Camera) -> str:
    return (f"Camera({_round(c.eye)}, {_round(c.target)}, {_round(c.up)}, fov_y={c.fov_y!r}, projection={c.projection!r}, "
            f"ortho_height={c.ortho_height!r}, width={c.width}, height={c.height})")


# ---- scenes ----------------------------------------------------------------------------------


@st.composite
def random_scenes(draw):
    """A :class:`RandomScene`: 1 to 3 top-level items, lights, a camera and render options.

    MIP scenes (one in six with a volume) give all their volume leaves one TF: where the maxima of
    volumes with different TFs lie within the GPU's value resolution of each other, which TF
    colours the pixel is a matter of rounding (docs/rendering-model.md, "MIP mode").
    """
    mip = draw(st.integers(0, 5)) == 0
    build = _Build(one_tf=mip)
    items = []
    count = draw(st.integers(1, 3))
    for k in range(count):
        if build.leaves >= MAX_LEAVES:
            break
        items.append(draw(csg_items(build, limit=MAX_LEAVES - (count - 1 - k))))
    light_list, light_text = draw(lights())
    scene = Scene([i for i, _ in items], lights=light_list)
    camera = draw(cameras(scene, build))
    options = {"step_factor": draw(st.sampled_from([1.0, 0.5, 1.5])),
               "early_termination": draw(st.sampled_from([0.99, 1.0]))}
    if mip and build.volume_leaves:
        options["mode"] = "mip"
    recipe = build.lines + [f"scene = Scene([{', '.join(t for _, t in items)}], lights={light_text})"]
    return RandomScene(scene, camera, options, recipe)


@dataclass
class TreePair:
    """Two random trees A and B, lights and a camera that sees both, and how they were built."""

    a: object
    b: object
    lights: list
    camera: Camera
    recipe: list

    def describe(self) -> str:
        return "\n".join(self.recipe)


@st.composite
def random_trees(draw):
    """A :class:`TreePair` whose B is unused: one random tree A (at most 4 leaves), lights and a camera."""
    pair = draw(tree_pairs(leaves_each=4, second=False))
    return pair


@st.composite
def tree_pairs(draw, leaves_each=4, second=True, disjoint=False):
    """A :class:`TreePair`: A and B, each with at most ``leaves_each`` leaves.

    B is drawn on its own (its coincident faces are with its own leaves) and then placed so that
    none of its faces coincides with one of A's, even where both shrank to the same simplest
    tree: turned by 5 to 40 degrees about an axis through its centre, or with ``disjoint``
    moved past A's bounding box along an axis. (Where faces of A and B coincide, A u B and
    B u A draw different ones of their surfaces: the first in leaf order, docs/rendering-model.md.)
    """
    build = _Build(limit=leaves_each)
    a, a_text = draw(csg_items(build))
    recipe = list(build.lines)
    b = None
    if second:
        build_b = _Build(leaves=build.leaves, limit=build.leaves + leaves_each)
        b, b_text = draw(csg_items(build_b))
        recipe = build.lines + build_b.lines + [f"A = {a_text}", f"B = {b_text}"]
        (a_lo, a_hi), (b_lo, b_hi) = item_bounds(a), item_bounds(b)
        if disjoint:
            axis, side, gap = draw(st.integers(0, 2)), draw(st.sampled_from([-1, 1])), draw(_floats(0.5, 5))
            offset = np.zeros(3)
            offset[axis] = (a_hi[axis] - b_lo[axis] + gap) if side > 0 else (a_lo[axis] - b_hi[axis] - gap)
            move, move_text = transform.translation(offset), f"transform.translation({_round(offset)})"
        else:
            # A fixed axis of no primitive's symmetry, through B's centre, and angles below 45 degrees:
            # no turn maps a mesh of B onto itself (or onto a copy in A).
            axis, angle = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0), draw(_floats(5, 40)) * draw(st.sampled_from([-1, 1]))
            center = (b_lo + b_hi) / 2
            move = transform.translation(center) @ transform.rotation(axis, angle) @ transform.translation(-center)
            move_text = (f"transform.translation({_round(center)}) @ transform.rotation({_round(axis)}, {angle:.17g}) "
                         f"@ transform.translation({_round(-center)})")
        b = placed(b, move)
        build.shapes += [(shape, move @ m, f"{move_text} @ {text}") for shape, m, text in build_b.shapes]
        recipe.append(f"B = placed(B, {move_text})")
    else:
        recipe.append(f"A = {a_text}")
    light_list, light_text = draw(lights())
    camera = draw(cameras(Scene([a] if b is None else [a, b], lights=[]), build))
    return TreePair(a, b, light_list, camera, recipe + [f"lights = {light_text}", f"camera = {_camera_recipe(camera)}"])


# ---- trees rebuilt: copies and placements -----------------------------------------------------------


def region_copy(item):
    """The same regions as ``item`` on new leaves that are pure regions (no interior, no surface)."""
    if isinstance(item, Leaf):
        return Leaf(material=Material(name=f"{item.name}-region"), boundary=item.boundary,
                    world_from_object=item.world_from_object, name=f"{item.name}'")
    return CSGNode(item.op, [region_copy(c) for c in item.children], f"{item.name}'")


def placed(item, matrix):
    """``item`` on new leaves, every placement preceded by ``matrix`` (world from world)."""
    if isinstance(item, Leaf):
        return Leaf(volume=item.volume, transfer_function=item.transfer_function, material=item.material,
                    boundary=item.boundary, world_from_object=matrix @ item.world_from_object, shading=item.shading,
                    name=f"{item.name}+")
    return CSGNode(item.op, [placed(c, matrix) for c in item.children], f"{item.name}+")


def item_bounds(item) -> np.ndarray:
    """(2, 3) world bounding box of an item's leaves."""
    return Scene([item], lights=[]).bounds()


def replay(recipe) -> dict:
    """Run a recipe (a list of lines of Python, as printed for a failing case): its names, e.g. ``scene``."""
    import trimesh

    from glvol import scene as glvol_scene

    names = {**{k: getattr(glvol_scene, k) for k in glvol_scene.__all__}, "transform": transform, "np": np,
             "trimesh": trimesh, "volume_data": volume_data, "hull_points": hull_points, "placed": placed}
    exec("\n".join(recipe), names)  # noqa: S102 - the recipes this module writes
    return names


def _round(values) -> str:
    """A list's repr with floats written exactly (17 significant digits)."""
    def fmt(v):
        if isinstance(v, (list, tuple, np.ndarray)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return f"{float(v):.17g}"

    return fmt(list(np.asarray(values, dtype=object).tolist()) if isinstance(values, np.ndarray) else values)
