"""Scene files: a TOML description of a scene, and its strict, validating loader.

:func:`load_scene` reads a ``.toml`` file and returns a :class:`SceneFile`:
the :class:`~glvol.scene.Scene`, the file's camera (or None) and the render
options found in the file. :func:`load_scene_text` does the same for a string.
:meth:`SceneFile.render_setup` resolves what a render needs from them: the
scene, the camera at the file's viewport and the
:class:`~glvol.render.RenderOptions`, each with the caller's overrides.

Every problem is a :class:`~glvol.errors.SceneError` whose message starts with
the file and the key path of the offending value, and says what was expected
and what was found, e.g.::

    scene.toml: objects.ct.transform.rotate: expected an array of 3 numbers, found "90" (string)
    scene.toml: objects.ct.volume: no volume named 'nope'; defined in [volumes]: chest, head
    scene.toml: objects.ct.trnasform: unknown key; allowed keys in objects.ct: boundary,
        material, shading, transfer_function, transform, volume (did you mean 'transform'?)

Array elements are addressed with 0-based indices (``lights[1].color[2]``).
Errors raised by the scene model itself (e.g. a mesh that is not closed) keep
their class (:class:`~glvol.errors.MeshError`) and message, prefixed with the
file and key path. TOML syntax errors name the file, line and column.

Full example
------------
::

    name = "chest"                  # optional, default: the file name without suffix
    background = [0.0, 0.0, 0.0]    # optional, RGB in [0, 1]
    # render_items = ["bones", "cut_skin"]   # optional, see [csg] below

    [camera]                        # optional; without it SceneFile.camera is None
    eye = [0.0, -600.0, 150.0]      # mm, world frame (required)
    target = [0.0, 0.0, 0.0]        # mm (required)
    up = [0.0, 0.0, 1.0]            # default [0, 1, 0]
    fov_y = 30.0                    # degrees, in (0, 180)
    projection = "perspective"      # or "orthographic" (then ortho_height = mm is allowed)
    width = 800                     # pixels, 1..16384; default render.width, else 512
    height = 600

    [render]                        # optional; RenderOptions fields (glvol.render.options), the size
    step_factor = 0.5               # > 0, sampling step in units of the smallest voxel edge
    max_fragments = 64              # integer in 1..256 (K, fragments kept per pixel)
    early_termination = 0.99        # in (0, 1]; 1 disables it
    mode = "composite"              # or "mip"
    empty_space_skipping = false    # tight boundaries around non-transparent bricks (thesis 3.2.4)
    brick_size = 8                  # voxels per brick edge, 1..256
    lighting = "phong"              # or "l1" (shadow rays, thesis Eq. 3.5), "l2" (l1 + single scattering, Eq. 3.4)
    shadow_step_factor = 1.0        # > 0, shadow-ray step in units of each volume's smallest voxel edge (l1, l2)
    shadow_length = 200.0           # mm, >= 0, longest shadow ray; default: to the light / out of the scene
    shadow_geometry = "boxes"       # or "meshes": shadow rays through the boundary meshes and CSG (a BVH)
    scatter_g = 0.3                 # Henyey-Greenstein asymmetry g in [-1, 1] (l2)
    scatter_samples = 15            # integer in 1..15, scatter samples per volume sample (l2)
    truncation = "warn"             # or "error": a frame that drops fragments (beyond K) raises instead of warning
    # width = 800                   # image size, 1..16384; must agree with camera.width
    # height = 600

    [[lights]]                      # optional; no [[lights]] = one headlight, lights = [] = none
    kind = "directional"            # "directional" (direction) | "point" (position) | "headlight"
    direction = [0.3, 1.0, -0.5]    # the direction the light shines along
    color = [1.0, 1.0, 1.0]         # >= 0
    intensity = 0.8                 # >= 0

    [[lights]]
    kind = "headlight"
    intensity = 0.4

    [volumes.chest]                 # exactly one of path, dataset, phantom
    path = "data/chest.npy"         # relative to this file; any volume file glvol.io reads (.nii, .nii.gz,
                                    # .nrrd, .nhdr, .mha, .mhd, .npy, .npz, .inr, .inv3) or a DICOM folder
    spacing = [0.7, 0.7, 1.25]      # mm, > 0, one number or three; only for files without geometry (.npy, .npz)
    # series = "1.2.840..."         # DICOM folders with several series: the SeriesInstanceUID to load

    [volumes.head]
    phantom = "chest_ct"            # glvol.phantoms.phantom_volume(name); dataset = glvol.datasets.volume(name)

    [meshes.cutter]                 # exactly one of path, primitive, dataset, phantom
    primitive = "sphere"            # sphere: radius (required), center, subdivisions (0..7, default 3)
    radius = 80.0
    center = [0.0, -120.0, 0.0]
    # primitive = "box"       lo = [..], hi = [..]            (both required, hi > lo)
    # primitive = "torus"     major_radius, minor_radius      (required), sections (6..1024)
    # primitive = "cylinder"  radius, height                  (required), sections (3..1024)
    # path = "organ.stl"      repair = false    (.stl .obj .ply .off .glb .gltf)
    # dataset = "bunny"       glvol.datasets.mesh(name); phantom = ... glvol.phantoms.phantom_mesh(name)

    [transfer_functions.bone]       # exactly one of preset, points
    preset = "ct_bone"              # ct_bone, ct_soft_tissue, mr_brain, mip_ramp

    [transfer_functions.skin]
    points = [[-1024, 0, 0, 0, 0], [-300, 0.8, 0.5, 0.4, 0.0], [0, 0.9, 0.6, 0.5, 0.05]]
    unit_distance = 1.0             # mm, > 0; default the volume's smallest voxel edge
    relative = false                # values are fractions of the volume's value range

    [materials.glass]
    color = [0.6, 0.8, 1.0]         # interior colour in [0, 1], default white
    extinction = 0.002              # 1/mm, >= 0, default 0
    [materials.glass.surface]       # optional boundary surface (default: none drawn)
    color = [0.9, 0.9, 1.0]
    opacity = 0.3                   # [0, 1]
    ambient = 0.15                  # Phong coefficients, >= 0
    diffuse = 0.75
    specular = 0.6
    shininess = 64                  # >= 1

    [objects.bones]                 # a leaf
    volume = "chest"
    transfer_function = "bone"      # required with volume
    shading = true                  # true = default Phong, false = none, or a table (below)

    [objects.skin]
    volume = "chest"                # the same Volume object as objects.bones (instancing)
    transfer_function = "skin"
    shading = { ambient = 0.2, diffuse = 0.7, specular = 0.1, shininess = 16 }
    emission_only = false           # true: never lit, casts no shadows (e.g. path-safety views)

    [objects.hole]                  # a material leaf: material and boundary are required
    material = "glass"
    boundary = "cutter"             # a mesh name; default for a volume leaf: the volume's box
    transform = { translate = [0, 0, 10], rotate = [0, 0, 45], scale = 1.0 }

    [csg.cut_skin]
    op = "difference"               # "union" | "intersection" | "difference" (first minus the rest)
    children = ["skin", "hole"]     # objects and/or other csg nodes

Sections
--------
Top level
    ``name``, ``background``, ``render_items`` and the tables below. Nothing
    else. (In TOML, top-level keys must come before the first ``[table]``.)
``transform`` (objects)
    ``translate = [x, y, z]`` (mm), ``rotate = [ax, ay, az]`` (degrees about
    x, y, z; R = Rz @ Ry @ Rx), ``scale = s`` or ``[sx, sy, sz]`` (nonzero),
    applied to the object frame in the order scale, then rotate, then translate:
    ``world_from_object = T @ R @ S``. Or ``matrix = [[...], [...], [...], [...]]``
    (4 rows of 4, last row ``[0, 0, 0, 1]``), alone. The result must be invertible.
Objects and csg nodes
    share one namespace: ``children`` and ``render_items`` name them. Each may
    be used at most once (as a child of one node, or as a top-level item) and
    csg nodes must not form cycles. To draw the same volume or mesh twice, make
    a second object that references it: all objects naming one volume/mesh
    share one Volume/Mesh object. Csg nodes nest at most ``MAX_CSG_DEPTH``
    (128) levels (:data:`glvol.scene.scene.MAX_CSG_DEPTH`); a chain of one op
    flattens into one node with all the children.
``separable``
    Volume objects classified together per sample (thesis 8.1), a
    :class:`~glvol.scene.separable.SeparableGroup`; their TFs need one unit distance::

        [separable.grey_matter]
        leaves = ["t1", "gm_map"]   # two or more rendered volume objects (registered volumes)
        op = "and"                  # default; "and": only where all TFs are opaque and alike; "or": the blend
        similarity = 0.25           # default; AND's tolerance in [0, 1]
``render_items``
    Top-level items of the scene. Default: every object, then every csg node,
    that is not a child of a csg node, each in file order. With an explicit
    list, objects and nodes not reachable from it are validated but not built,
    and only the volumes and meshes that the built objects reference are loaded.

Volumes and meshes are loaded only when an object uses them (``dataset`` and
``phantom`` sources import :mod:`glvol.datasets` / :mod:`glvol.phantoms` then);
everything else, including whether a ``path`` exists, is checked for every entry.
"""
from __future__ import annotations

import datetime
import difflib
import json
import math
import os
import re
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import GlvolError, SceneError, ValidationError
from ..render.options import MODES as RENDER_MODES
from ..render.options import OPTIONS, OptionSpec, RenderOptions
from .camera import LIGHT_KINDS, MAX_VIEWPORT, PROJECTIONS, Camera, Light
from ..validation import in_range, one_line, range_text
from .material import Material, Phong, Surface
from .mesh import CYLINDER_SECTIONS, MESH_SUFFIXES, SPHERE_SUBDIVISIONS, TORUS_SECTIONS, Mesh
from .scene import CSG_OPS, MAX_CSG_DEPTH, CSGNode, Leaf, Scene, walk_items
from .separable import OPS as SEPARABLE_OPS, SIMILARITY as SEPARABLE_SIMILARITY, SeparableGroup
from .transfer import PRESETS, TransferFunction
from .transform import as_affine, euler_xyz, scaling, translation
from .volume import Volume
from ..io import read_suffixes

__all__ = ["RenderSetup", "SceneFile", "load_scene", "load_scene_text", "RENDER_MODES"]

VOLUME_SUFFIXES = read_suffixes()
#: Volume files whose geometry comes from the scene file's ``spacing``.
SPACING_SUFFIXES = (".npy", ".npz")

TOP_KEYS = (
    "name", "background", "render_items", "camera", "render", "lights",
    "volumes", "meshes", "transfer_functions", "materials", "objects", "csg", "separable",
)
CAMERA_KEYS = ("eye", "target", "up", "fov_y", "projection", "ortho_height", "width", "height")
VIEWPORT_KEYS = ("width", "height")
#: [render]: the RenderOptions fields declared scene_file (glvol.render.options.OPTIONS), and the viewport.
RENDER_KEYS = tuple(name for name, spec in OPTIONS.items() if spec.scene_file) + VIEWPORT_KEYS
LIGHT_KEYS = {
    "directional": ("kind", "direction", "color", "intensity"),
    "point": ("kind", "position", "color", "intensity"),
    "headlight": ("kind", "color", "intensity"),
}
VOLUME_SOURCES = ("path", "dataset", "phantom")
MESH_SOURCES = ("path", "primitive", "dataset", "phantom")
#: primitive -> (required keys, optional keys)
PRIMITIVES = {
    "box": (("lo", "hi"), ()),
    "sphere": (("radius",), ("center", "subdivisions")),
    "torus": (("major_radius", "minor_radius"), ("sections",)),
    "cylinder": (("radius", "height"), ("sections",)),
}
MESH_ANY_KEYS = tuple(dict.fromkeys(MESH_SOURCES + ("repair",) + sum((r + o for r, o in PRIMITIVES.values()), ())))
TF_KEYS = ("preset", "points", "unit_distance", "relative")
MATERIAL_KEYS = ("color", "extinction", "surface")
SURFACE_KEYS = ("color", "opacity", "ambient", "diffuse", "specular", "shininess")
PHONG_KEYS = ("ambient", "diffuse", "specular", "shininess")
OBJECT_KEYS = ("volume", "transfer_function", "material", "boundary", "shading", "emission_only", "transform")
TRANSFORM_KEYS = ("translate", "rotate", "scale", "matrix")
CSG_KEYS = ("op", "children")
SEPARABLE_KEYS = ("leaves", "op", "similarity")


class RenderSetup(NamedTuple):
    """What :meth:`SceneFile.render_setup` resolves: the scene, the camera and the render options."""

    scene: Scene
    camera: Camera
    options: RenderOptions


@dataclass(eq=False)
class SceneFile:
    """What a scene file holds.

    Attributes
    ----------
    scene : Scene
        Its ``camera`` is the file's camera too.
    camera : Camera or None
        From ``[camera]``; None when the file has none (use ``scene.default_camera()``).
    render : dict
        The ``[render]`` options present in the file (validated), e.g.
        ``{"step_factor": 0.5, "mode": "mip"}``; absent options are absent.
    path : str
        The file it came from (``"<string>"`` for :func:`load_scene_text`).
    """

    scene: Scene
    camera: Camera = None
    render: dict = field(default_factory=dict)
    path: str = "<string>"

    def resolved_camera(self) -> Camera:
        """The file's camera, or the scene's default camera at render.width x render.height (default 512)."""
        if self.camera is not None:
            return self.camera
        return self.scene.default_camera(width=self.render.get("width", 512), height=self.render.get("height", 512))

    def render_setup(self, width: int = None, height: int = None, **option_changes) -> RenderSetup:
        """The scene, camera and render options the file asks for, with a caller's overrides
        (``glvol render`` and ``glvol orbit`` pass their command lines).

        Parameters
        ----------
        width, height : int, optional
            Viewport in pixels, each over the file's (``[render]`` or ``[camera]``, else 512);
            None keeps the file's.
        **option_changes
            :class:`~glvol.render.RenderOptions` fields over the file's ``[render]`` options.

        Returns
        -------
        RenderSetup
            ``(scene, camera, options)``; the camera is :meth:`resolved_camera` at that viewport.

        Raises
        ------
        glvol.errors.SceneError
            An unknown option or an invalid value (of an option or of the viewport).
        """
        camera = self.resolved_camera()
        if width is not None or height is not None:
            camera = camera.with_viewport(camera.width if width is None else width,
                                          camera.height if height is None else height)
        file_options = {k: v for k, v in self.render.items() if k not in VIEWPORT_KEYS}
        return RenderSetup(self.scene, camera, RenderOptions().with_(**{**file_options, **option_changes}))

    def __repr__(self):
        items = ", ".join(f"{type(i).__name__}({i.name!r})" for i in self.scene.items)
        cam = "None" if self.camera is None else f"Camera({self.camera.projection}, {self.camera.width}x{self.camera.height})"
        return f"SceneFile(path={self.path!r}, items=[{items}], camera={cam}, render={self.render!r})"


def load_scene(path) -> SceneFile:
    """Load and validate a TOML scene file; relative paths in it are relative to its folder."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise SceneError(one_line(f"scene file not found: {path}")) from None
    except IsADirectoryError:
        raise SceneError(one_line(f"{path}: is a directory, expected a .toml scene file")) from None
    except OSError as e:
        raise SceneError(one_line(f"{path}: cannot read the scene file: {e.strerror or e}")) from e
    try:
        text = raw.decode("utf-8-sig")  # a byte order mark is tolerated
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise SceneError(one_line(f"{path}: line {line}: not UTF-8 text (TOML files must be UTF-8)")) from None
    return load_scene_text(text, path=path)


def load_scene_text(text: str, path: str = "<string>", base_dir=None) -> SceneFile:
    """Load a scene from TOML text.

    ``path`` names the text in messages; relative file paths in the scene are
    resolved against ``base_dir`` (default: the folder of ``path``, which for
    ``"<string>"`` is the working directory).
    """
    path = os.fspath(path)
    if base_dir is None:
        base_dir = os.path.dirname(os.path.abspath(path))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _syntax_error(path, text, e) from None
    return _Loader(data, path, os.fspath(base_dir)).load()


# ---- message helpers ------------------------------------------------------------------

#: A TOML bare key (TOML 1.0, "Keys"); other keys are written quoted.
BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if BARE_KEY.match(k) else json.dumps(k)


def _join(where: str, key) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{_key(key)}" if where else _key(key)


def _type_name(v) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    if isinstance(v, (datetime.date, datetime.time)):
        return "date/time"
    return type(v).__name__


def _show(v, limit: int = 60) -> str:
    """A value as TOML would spell it, shortened."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    elif isinstance(v, str):
        s = json.dumps(v)
    elif isinstance(v, list):
        s = "[" + ", ".join(_show(x, limit) for x in v) + "]"
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{_key(k)} = {_show(x, limit)}" for k, x in v.items()) + "}"
    else:
        s = str(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _finite(v) -> bool:
    """A TOML number that float64 holds: not NaN or Inf, and not an integer beyond 1.8e308
    (TOML integers are unbounded; ``math.isfinite(10**400)`` raises OverflowError)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _found(v) -> str:
    if isinstance(v, dict):
        return f"a table {_show(v)}"
    if isinstance(v, list):
        return f"{_show(v)} (array of {len(v)})"
    return f"{_show(v)} ({_type_name(v)})"


def _names(d) -> str:
    return ", ".join(_key(k) for k in d) if d else "(none)"


def _syntax_error(path, text, e) -> SceneError:
    msg = str(e)
    m = re.search(r"\(at line (\d+), column (\d+)\)$", msg)
    lines = text.splitlines()
    if m:
        line, col = int(m.group(1)), int(m.group(2))
        where = f"line {line}, column {col}"
    else:
        line = max(len(lines), 1)
        where = f"line {line} (end of file)"
    reason = re.sub(r"\s*\(at [^)]*\)$", "", msg)
    shown = lines[line - 1].strip() if 0 < line <= len(lines) else ""
    tail = f": {shown}" if shown else ""
    return SceneError(one_line(f"{path}: {where}: TOML syntax error: {reason}{tail}"))


# ---- the loader -----------------------------------------------------------------------


class _Loader:
    def __init__(self, data: dict, file: str, base_dir: str):
        self.data = data
        self.file = file
        self.base_dir = base_dir
        self.volume_specs = {}
        self.mesh_specs = {}
        self.volumes = {}   # name -> Volume, built on first use (instancing)
        self.meshes = {}    # name -> Mesh
        self.tfs = {}
        self.materials = {}
        self.object_specs = {}
        self.csg_specs = {}
        self.csg_names = {}

    # -- errors

    def error(self, where: str, msg: str, cls=SceneError) -> SceneError:
        # One line whatever it quotes: a path with a newline, a loader's message on several lines.
        e = cls(one_line(f"{self.file}: {where}: {msg}" if where else f"{self.file}: {msg}"))
        e.glvol_located = True
        return e

    @contextmanager
    def model(self, where: str):
        """Re-raise errors of the scene model (and of loaders it calls) with the key path, as a
        SceneError: a bad value in a scene file is bad scene content (a MeshError stays one)."""
        try:
            yield
        except ValidationError as e:
            if getattr(e, "glvol_located", False):
                raise
            cls = type(e) if isinstance(e, SceneError) else SceneError
            try:
                new = cls(one_line(f"{self.file}: {where}: {e}"))
            except Exception:  # an exotic subclass signature
                new = SceneError(one_line(f"{self.file}: {where}: {e}"))
            new.glvol_located = True
            raise new from e

    @contextmanager
    def external(self, where: str, what: str):
        """Like :meth:`model`, and any other failure of a loader becomes a SceneError too."""
        try:
            with self.model(where):
                yield
        except ValidationError:
            raise
        except Exception as e:
            if isinstance(e, KeyError) and len(e.args) == 1 and isinstance(e.args[0], str):
                text = e.args[0]  # str(KeyError) would add quotes
            else:
                text = str(e) if isinstance(e, GlvolError) else f"{type(e).__name__}: {e}"
            raise self.error(where, f"{what} failed: {text}") from e

    # -- generic checks

    def table(self, value, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.error(where, f"expected a table, found {_found(value)}")
        return value

    def keys(self, t: dict, where: str, allowed, required=(), context: str = ""):
        for k in t:
            if k not in allowed:
                msg = f"unknown key{context}; allowed keys in {where or 'the top level'}: {', '.join(sorted(allowed))}"
                close = difflib.get_close_matches(k, list(allowed), n=1) or [
                    a for a in sorted(allowed) if len(k) >= 3 and (a.startswith(k) or k.startswith(a))
                ][:1]
                if close:
                    msg += f" (did you mean {close[0]!r}?)"
                elif where and k in TOP_KEYS and k != "name":
                    msg += f" ({k!r} is a top-level key: in TOML it must come before the first [table] header)"
                raise self.error(_join(where, k), msg)
        for k in required:
            if k not in t:
                raise self.error(where, f"missing required key {k!r}{context}")

    def number(self, v, where, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
        rng = range_text(lo, hi, lo_open, hi_open)
        orig = v
        expected = ("an integer" if integer else "a number") + (f" {rng}" if rng else "")
        if integer:
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.error(where, f"expected {expected}, found {_found(v)}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.error(where, f"expected {expected}, found {_found(v)}")
            if not _finite(v):
                raise self.error(where, f"expected a finite number{f' {rng}' if rng else ''}, found {_show(v)}")
            v = float(v)
        if not in_range(v, lo, hi, lo_open, hi_open):
            raise self.error(where, f"expected {expected}, found {_show(v if integer else orig)}")
        return v

    def vector(self, v, where, n=3, scalar_ok=False, **num):
        if scalar_ok and isinstance(v, (int, float)) and not isinstance(v, bool):
            x = self.number(v, where, **num)
            return (x,) * n
        if not isinstance(v, list):
            alt = "a number or " if scalar_ok else ""
            raise self.error(where, f"expected {alt}an array of {n} numbers, found {_found(v)}")
        if len(v) != n:
            raise self.error(where, f"expected an array of {n} numbers, found {len(v)}: {_show(v)}")
        return tuple(self.number(x, _join(where, i), **num) for i, x in enumerate(v))

    def string(self, v, where, nonempty=True) -> str:
        if not isinstance(v, str):
            raise self.error(where, f"expected a string, found {_found(v)}")
        if nonempty and not v.strip():
            raise self.error(where, "expected a non-empty string, found \"\"")
        return v

    def boolean(self, v, where) -> bool:
        if not isinstance(v, bool):
            raise self.error(where, f"expected true or false, found {_found(v)}")
        return v

    def choice(self, v, where, options) -> str:
        if not isinstance(v, str) or v not in options:
            listed = ", ".join(json.dumps(o) for o in options)
            raise self.error(where, f"expected one of {listed}, found {_found(v)}")
        return v

    def section(self, key) -> dict:
        """A top-level table of named tables (volumes, meshes, ...)."""
        if key not in self.data:
            return {}
        t = self.table(self.data[key], key)
        for name, v in t.items():
            if not name.strip():
                raise self.error(_join(key, name), "names must not be empty")
            self.table(v, _join(key, name))
        return t

    def ref(self, t, key, where, what, defined: dict, section: str) -> str:
        at = _join(where, key)
        name = self.string(t[key], at)
        if name not in defined:
            if defined:
                raise self.error(at, f"no {what} named {name!r}; defined in [{section}]: {_names(defined)}")
            raise self.error(at, f"no {what} named {name!r}: the file has no [{section}.NAME] tables")
        return name

    def path(self, v, where, suffixes, what, folder_ok=False) -> str:
        given = self.string(v, where)
        p = os.path.expanduser(given)
        resolved = os.path.normpath(p if os.path.isabs(p) else os.path.join(self.base_dir, p))
        rel = "" if os.path.isabs(p) else f", relative to the scene file's folder {self.base_dir}"
        if not os.path.exists(resolved):
            raise self.error(where, f"{what} file not found: {resolved} (given {json.dumps(given)}{rel})")
        if os.path.isdir(resolved):
            if folder_ok:
                return resolved
            raise self.error(where, f"expected a {what} file, found a directory: {resolved}")
        if not resolved.lower().endswith(suffixes):
            raise self.error(where, f"unsupported {what} file type {json.dumps(given)}; expected {', '.join(suffixes)}")
        return resolved

    # -- the whole file

    def load(self) -> SceneFile:
        d = self.data
        self.keys(d, "", TOP_KEYS)
        name = self.string(d["name"], "name") if "name" in d else _default_name(self.file)
        background = (
            self.vector(d["background"], "background", 3, lo=0.0, hi=1.0) if "background" in d else (0.0, 0.0, 0.0)
        )
        render = self.render_options(d["render"]) if "render" in d else {}
        lights = self.lights(d["lights"]) if "lights" in d else None

        for n, t in self.section("volumes").items():
            self.volume_specs[n] = self.volume_spec(t, _join("volumes", n))
        for n, t in self.section("meshes").items():
            self.mesh_specs[n] = self.mesh_spec(t, _join("meshes", n))
        for n, t in self.section("transfer_functions").items():
            self.tfs[n] = self.transfer_function(n, t, _join("transfer_functions", n))
        for n, t in self.section("materials").items():
            self.materials[n] = self.material(n, t, _join("materials", n))
        objects = self.section("objects")
        csg = self.csg_names = self.section("csg")
        for n in csg:
            if n in objects:
                raise self.error(
                    _join("csg", n),
                    f"the name {n!r} is also used by {_join('objects', n)}; objects and csg nodes share one "
                    "namespace (children and render_items refer to them by name)",
                )
        for n, t in objects.items():
            self.object_specs[n] = self.object_spec(t, _join("objects", n))
        for n, t in csg.items():
            self.csg_specs[n] = self.csg_spec(n, t, _join("csg", n))

        parents = self.check_graph()
        items = self.render_items(parents)
        built = [self.build(n) for n in items]

        separable = [self.separable_group(n, t, _join("separable", n), built)
                     for n, t in self.section("separable").items()]

        camera = self.camera(d["camera"], render) if "camera" in d else None
        kwargs = {} if lights is None else {"lights": lights}
        with self.model("separable" if separable else "scene"):
            scene = Scene(built, background=background, camera=camera, name=name, separable=separable, **kwargs)
        return SceneFile(scene=scene, camera=camera, render=render, path=self.file)

    # -- camera, render, lights

    def render_options(self, v) -> dict:
        w = "render"
        t = self.table(v, w)
        self.keys(t, w, RENDER_KEYS)
        out = {}
        for k, x in t.items():
            at = _join(w, k)
            if k in VIEWPORT_KEYS:
                out[k] = self.number(x, at, lo=1, hi=MAX_VIEWPORT, integer=True)
            else:
                out[k] = self.option(x, at, OPTIONS[k])
        return out

    def option(self, v, where, spec: OptionSpec):
        """A render option's value, checked against its declaration (type, range, choices)."""
        if spec.choices is not None:
            return self.choice(v, where, spec.choices)
        if spec.kind is bool:
            return self.boolean(v, where)
        return self.number(v, where, lo=spec.lo, hi=spec.hi, lo_open=spec.lo_open, hi_open=spec.hi_open,
                           integer=spec.kind is int)

    def camera(self, v, render: dict) -> Camera:
        w = "camera"
        t = self.table(v, w)
        self.keys(t, w, CAMERA_KEYS, required=("eye", "target"))
        kw = {
            "eye": self.vector(t["eye"], _join(w, "eye")),
            "target": self.vector(t["target"], _join(w, "target")),
        }
        if "up" in t:
            kw["up"] = self.vector(t["up"], _join(w, "up"))
        if "fov_y" in t:
            kw["fov_y"] = self.number(t["fov_y"], _join(w, "fov_y"), lo=0.0, hi=180.0, lo_open=True, hi_open=True)
        if "projection" in t:
            kw["projection"] = self.choice(t["projection"], _join(w, "projection"), PROJECTIONS)
        if "ortho_height" in t:
            if kw.get("projection") != "orthographic":
                raise self.error(_join(w, "ortho_height"), 'applies only with projection = "orthographic"')
            kw["ortho_height"] = self.number(t["ortho_height"], _join(w, "ortho_height"), lo=0.0, lo_open=True)
        for k in ("width", "height"):
            if k in t:
                kw[k] = self.number(t[k], _join(w, k), lo=1, hi=MAX_VIEWPORT, integer=True)
                if k in render and render[k] != kw[k]:
                    raise self.error(
                        _join(w, k), f"{kw[k]} disagrees with render.{k} = {render[k]}; give it once or make them equal"
                    )
            elif k in render:
                kw[k] = render[k]
        with self.model(w):
            return Camera(**kw)

    def lights(self, v) -> list:
        if isinstance(v, dict):
            raise self.error("lights", "expected an array of tables (write [[lights]], not [lights]), found a table")
        if not isinstance(v, list):
            raise self.error("lights", f"expected an array of tables ([[lights]]), found {_found(v)}")
        out = []
        for i, x in enumerate(v):
            w = _join("lights", i)
            t = self.table(x, w)
            if "kind" not in t:
                raise self.error(w, f"missing required key 'kind' (one of {', '.join(LIGHT_KINDS)})")
            kind = self.choice(t["kind"], _join(w, "kind"), LIGHT_KINDS)
            self.keys(t, w, LIGHT_KEYS[kind], required={"directional": ("direction",), "point": ("position",)}.get(kind, ()),
                      context=f" for kind = {json.dumps(kind)}")
            kw = {"kind": kind}
            if "direction" in t:
                kw["direction"] = self.vector(t["direction"], _join(w, "direction"))
                if not any(kw["direction"]):
                    raise self.error(_join(w, "direction"), "expected a nonzero vector, found [0, 0, 0]")
            if "position" in t:
                kw["position"] = self.vector(t["position"], _join(w, "position"))
            if "color" in t:
                kw["color"] = self.vector(t["color"], _join(w, "color"), lo=0.0)
            if "intensity" in t:
                kw["intensity"] = self.number(t["intensity"], _join(w, "intensity"), lo=0.0)
            with self.model(w):
                out.append(Light(**kw))
        return out

    # -- resources

    def source(self, t, where, sources) -> str:
        given = [k for k in sources if k in t]
        if len(given) != 1:
            found = "none" if not given else " and ".join(given)
            raise self.error(where, f"needs exactly one of {', '.join(sources)}; found {found}")
        return given[0]

    def volume_spec(self, t, where) -> dict:
        self.keys(t, where, VOLUME_SOURCES + ("spacing", "series"))
        src = self.source(t, where, VOLUME_SOURCES)
        spec = {"source": src, "where": where}
        if src == "path":
            spec["path"] = self.path(t["path"], _join(where, "path"), VOLUME_SUFFIXES, "volume", folder_ok=True)
            folder = os.path.isdir(spec["path"])
            spec["spacing"] = None
            if "spacing" in t:
                if folder or not spec["path"].lower().endswith(SPACING_SUFFIXES):
                    kind = "a DICOM series" if folder else "this file type"
                    raise self.error(_join(where, "spacing"), f"{kind} carries its own geometry (its affine); remove spacing")
                spec["spacing"] = self.vector(t["spacing"], _join(where, "spacing"), 3, scalar_ok=True, lo=0.0, lo_open=True)
            spec["series"] = None
            if "series" in t:
                if not folder:
                    raise self.error(_join(where, "series"), "chooses a series of a DICOM folder; path is a file")
                spec["series"] = self.string(t["series"], _join(where, "series"))
        else:
            for key in ("spacing", "series"):
                if key in t:
                    raise self.error(_join(where, key), f"applies only to path volumes; a {src} carries its own geometry")
            spec["name"] = self.string(t[src], _join(where, src))
        return spec

    def mesh_spec(self, t, where) -> dict:
        if sum(k in t for k in MESH_SOURCES) != 1:
            self.keys(t, where, MESH_ANY_KEYS)  # a misspelt source reads better as an unknown key
        src = self.source(t, where, MESH_SOURCES)
        spec = {"source": src, "where": where}
        if src == "path":
            self.keys(t, where, ("path", "repair"), context=" for a path mesh")
            spec["path"] = self.path(t["path"], _join(where, "path"), MESH_SUFFIXES, "mesh")
            spec["repair"] = self.boolean(t["repair"], _join(where, "repair")) if "repair" in t else False
        elif src == "primitive":
            prim = self.choice(t["primitive"], _join(where, "primitive"), tuple(PRIMITIVES))
            required, optional = PRIMITIVES[prim]
            self.keys(t, where, ("primitive",) + required + optional, required, context=f" for primitive = {json.dumps(prim)}")
            spec["primitive"] = prim
            spec["args"] = self.primitive_args(prim, t, where)
        else:
            self.keys(t, where, (src,), context=f" for a {src} mesh")
            spec["name"] = self.string(t[src], _join(where, src))
        return spec

    def primitive_args(self, prim, t, where) -> dict:
        at = lambda k: _join(where, k)  # noqa: E731
        positive = {"lo": 0.0, "lo_open": True}
        if prim == "box":
            lo, hi = self.vector(t["lo"], at("lo")), self.vector(t["hi"], at("hi"))
            if any(h <= l for l, h in zip(lo, hi)):
                raise self.error(at("hi"), f"must exceed lo in every component, found lo = {_show(list(lo))}, hi = {_show(list(hi))}")
            return {"lo": lo, "hi": hi}
        if prim == "sphere":
            args = {"radius": self.number(t["radius"], at("radius"), **positive)}
            if "center" in t:
                args["center"] = self.vector(t["center"], at("center"))
            if "subdivisions" in t:
                lo, hi = SPHERE_SUBDIVISIONS
                args["subdivisions"] = self.number(t["subdivisions"], at("subdivisions"), lo=lo, hi=hi, integer=True)
            return args
        if prim == "torus":
            major = self.number(t["major_radius"], at("major_radius"), **positive)
            minor = self.number(t["minor_radius"], at("minor_radius"), **positive)
            if minor >= major:
                raise self.error(at("minor_radius"), f"must be smaller than major_radius = {major:g} (a self-intersecting torus bounds no region), found {minor:g}")
            args = {"major_radius": major, "minor_radius": minor}
            if "sections" in t:
                lo, hi = TORUS_SECTIONS
                args["sections"] = self.number(t["sections"], at("sections"), lo=lo, hi=hi, integer=True)
            return args
        args = {"radius": self.number(t["radius"], at("radius"), **positive),
                "height": self.number(t["height"], at("height"), **positive)}
        if "sections" in t:
            lo, hi = CYLINDER_SECTIONS
            args["sections"] = self.number(t["sections"], at("sections"), lo=lo, hi=hi, integer=True)
        return args

    def transfer_function(self, name, t, where) -> TransferFunction:
        self.keys(t, where, TF_KEYS)
        src = self.source(t, where, ("preset", "points"))
        kw = {}
        if "unit_distance" in t:
            kw["unit_distance"] = self.number(t["unit_distance"], _join(where, "unit_distance"), lo=0.0, lo_open=True)
        if "relative" in t:
            kw["relative"] = self.boolean(t["relative"], _join(where, "relative"))
        if src == "preset":
            preset = self.choice(t["preset"], _join(where, "preset"), tuple(PRESETS))
            with self.model(where):
                tf = TransferFunction.preset(preset, **kw)
            tf.name = name
            return tf
        pw = _join(where, "points")
        pts = t["points"]
        if not isinstance(pts, list) or not pts:
            raise self.error(pw, f"expected a non-empty array of [value, r, g, b, alpha] rows, found {_found(pts)}")
        rows = []
        for i, row in enumerate(pts):
            rw = _join(pw, i)
            if not isinstance(row, list) or len(row) != 5:
                raise self.error(rw, f"expected a row [value, r, g, b, alpha] of 5 numbers, found {_found(row)}")
            value = self.number(row[0], _join(rw, 0))
            rgba = [self.number(x, _join(rw, j + 1), lo=0.0, hi=1.0) for j, x in enumerate(row[1:])]
            if rows and value <= rows[-1][0]:
                raise self.error(_join(rw, 0), f"values must increase strictly: {value:g} follows {rows[-1][0]:g}")
            rows.append([value, *rgba])
        with self.model(where):
            return TransferFunction(np.array(rows, dtype=np.float64), name=name, **kw)

    def phong(self, t, where) -> Phong:
        kw = {}
        for k in ("ambient", "diffuse", "specular"):
            if k in t:
                kw[k] = self.number(t[k], _join(where, k), lo=0.0)
        if "shininess" in t:
            kw["shininess"] = self.number(t["shininess"], _join(where, "shininess"), lo=1.0)
        with self.model(where):
            return Phong(**kw)

    def material(self, name, t, where) -> Material:
        self.keys(t, where, MATERIAL_KEYS)
        kw = {}
        if "color" in t:
            kw["color"] = self.vector(t["color"], _join(where, "color"), lo=0.0, hi=1.0)
        if "extinction" in t:
            kw["extinction"] = self.number(t["extinction"], _join(where, "extinction"), lo=0.0)
        if "surface" in t:
            sw = _join(where, "surface")
            s = self.table(t["surface"], sw)
            self.keys(s, sw, SURFACE_KEYS)
            skw = {"phong": self.phong(s, sw)}
            if "color" in s:
                skw["color"] = self.vector(s["color"], _join(sw, "color"), lo=0.0, hi=1.0)
            if "opacity" in s:
                skw["opacity"] = self.number(s["opacity"], _join(sw, "opacity"), lo=0.0, hi=1.0)
            with self.model(sw):
                kw["surface"] = Surface(**skw)
        with self.model(where):
            return Material(name=name, **kw)

    # -- objects and csg

    def object_spec(self, t, where) -> dict:
        self.keys(t, where, OBJECT_KEYS)
        spec = {"where": where}
        if "volume" in t:
            spec["volume"] = self.ref(t, "volume", where, "volume", self.volume_specs, "volumes")
        if "transfer_function" in t:
            spec["transfer_function"] = self.ref(t, "transfer_function", where, "transfer function", self.tfs, "transfer_functions")
        if "material" in t:
            spec["material"] = self.ref(t, "material", where, "material", self.materials, "materials")
        if "boundary" in t:
            spec["boundary"] = self.ref(t, "boundary", where, "mesh", self.mesh_specs, "meshes")
        if "volume" in spec and "transfer_function" not in spec:
            raise self.error(where, f"a volume object needs transfer_function = \"NAME\"; defined in [transfer_functions]: {_names(self.tfs)}")
        if "volume" not in spec:
            if "transfer_function" in spec:
                raise self.error(_join(where, "transfer_function"), "given without volume = \"NAME\"; a transfer function maps a volume's values")
            if "material" not in spec:
                raise self.error(where, "needs volume = \"NAME\" (with transfer_function) or material = \"NAME\" (with boundary)")
            if "boundary" not in spec:
                raise self.error(where, "a material object needs boundary = \"MESH NAME\" (only a volume has a default boundary, its box)")
            if "shading" in t and t["shading"] is not False:
                raise self.error(_join(where, "shading"), "gradient shading needs a volume; a material object's surface is shaded by its material.surface")
        spec["shading"] = self.shading(t["shading"], _join(where, "shading")) if "shading" in t else None
        spec["emission_only"] = self.boolean(t["emission_only"], _join(where, "emission_only")) if "emission_only" in t else False
        spec["world_from_object"] = self.transform(t["transform"], _join(where, "transform")) if "transform" in t else np.eye(4)
        return spec

    def shading(self, v, where):
        if isinstance(v, bool):
            return Phong() if v else None
        if not isinstance(v, dict):
            raise self.error(where, f"expected true, false or a table of {', '.join(PHONG_KEYS)}, found {_found(v)}")
        self.keys(v, where, PHONG_KEYS)
        return self.phong(v, where)

    def transform(self, v, where) -> np.ndarray:
        t = self.table(v, where)
        self.keys(t, where, TRANSFORM_KEYS)
        if "matrix" in t:
            others = [k for k in ("translate", "rotate", "scale") if k in t]
            if others:
                raise self.error(where, f"matrix excludes translate, rotate and scale, found matrix with {', '.join(others)}; "
                                        "fold them into the matrix or drop it")
            mw = _join(where, "matrix")
            m = t["matrix"]
            if not isinstance(m, list) or len(m) != 4:
                raise self.error(mw, f"expected 4 rows of 4 numbers, found {_found(m)}")
            rows = [self.vector(r, _join(mw, i), 4) for i, r in enumerate(m)]
            return self.affine(np.array(rows), mw)
        s = (1.0, 1.0, 1.0)
        if "scale" in t:
            sw = _join(where, "scale")
            s = self.vector(t["scale"], sw, 3, scalar_ok=True)
            if any(x == 0 for x in s):
                raise self.error(sw, f"expected nonzero scale factors, found {_show(t['scale'])}: a zero scale flattens "
                                     "the object (singular transform)")
        r = self.vector(t["rotate"], _join(where, "rotate")) if "rotate" in t else (0.0, 0.0, 0.0)
        p = self.vector(t["translate"], _join(where, "translate")) if "translate" in t else (0.0, 0.0, 0.0)
        return self.affine(translation(p) @ euler_xyz(r) @ scaling(s), where, " (world_from_object = T @ R @ S; check scale)")

    def affine(self, m, where, hint="") -> np.ndarray:
        tag = "\x00"
        try:
            return as_affine(m, tag)
        except ValidationError as e:
            raise self.error(where, str(e).replace(f"{tag}: ", "", 1) + hint) from e

    def csg_spec(self, name, t, where) -> dict:
        self.keys(t, where, CSG_KEYS, required=CSG_KEYS)
        op = self.choice(t["op"], _join(where, "op"), CSG_OPS)
        cw = _join(where, "children")
        children = t["children"]
        if not isinstance(children, list) or not all(isinstance(c, str) for c in children):
            raise self.error(cw, f"expected an array of object or csg node names, found {_found(children)}")
        need = 2 if op == "difference" else 1
        if len(children) < need:
            raise self.error(cw, f"{op} needs at least {need} {'children' if need > 1 else 'child'}, found {len(children)}: {_show(children)}")
        for i, c in enumerate(children):
            if c not in self.object_specs and c not in self.csg_names:
                raise self.error(_join(cw, i), f"no object or csg node named {c!r}; {self.defined_items()}")
        return {"op": op, "children": list(children), "where": where}

    def separable_group(self, name, t, where, built) -> SeparableGroup:
        """A [separable.NAME] table: objects (by name) that the scene renders, the op, the tolerance."""
        self.keys(t, where, SEPARABLE_KEYS, required=("leaves",))
        lw = _join(where, "leaves")
        names = t["leaves"]
        if not isinstance(names, list) or not all(isinstance(c, str) for c in names):
            raise self.error(lw, f"expected an array of object names, found {_found(names)}")
        rendered = {node.name: node for node, _ in walk_items(built) if isinstance(node, Leaf)}
        for i, n in enumerate(names):
            if n not in self.object_specs:
                raise self.error(_join(lw, i), f"no object named {n!r}; defined objects: {_names(self.object_specs)}")
            if n not in rendered:
                raise self.error(_join(lw, i), f"object {n!r} is not rendered (not in render_items, nor under one)")
        op = self.choice(t["op"], _join(where, "op"), SEPARABLE_OPS) if "op" in t else "and"
        similarity = (self.number(t["similarity"], _join(where, "similarity"), lo=0.0, hi=1.0)
                      if "similarity" in t else SEPARABLE_SIMILARITY)
        with self.model(where):
            return SeparableGroup([rendered[n] for n in names], op, similarity, name=name)

    def defined_items(self) -> str:
        return f"defined objects: {_names(self.object_specs)}; csg nodes: {_names(self.csg_names)}"

    def check_graph(self) -> dict:
        """Each item used at most once, no cycles, csg nodes nested at most MAX_CSG_DEPTH levels.
        Returns child name -> key path of its use.

        Linear in the nodes and children: with one parent per node the parent links form chains,
        and every node is walked up from once (a walk stops at a node an earlier walk resolved).
        """
        parents, parent_of = {}, {}
        for name, spec in self.csg_specs.items():
            for i, c in enumerate(spec["children"]):
                at = _join(_join(spec["where"], "children"), i)
                if c == name:
                    raise self.error(at, f"cycle: csg node {name!r} contains itself")
                if c in parents:
                    raise self.error(at, f"{c!r} is already used at {parents[c]}; an object or csg node can appear only once "
                                         "in the scene (to draw the same volume or mesh again, define another object that "
                                         "references it)")
                parents[c], parent_of[c] = at, name
        # level[n]: csg nodes from the top-level node down to n, n included (a top-level node: 1).
        level, cycles = {}, []
        for start in self.csg_specs:
            path, on_path, node = [], set(), start
            while node is not None and node not in level and node not in on_path:
                path.append(node)
                on_path.add(node)
                node = parent_of.get(node)
            if node in on_path:  # the walk came back to a node of its own: a cycle
                cycles.append(path[path.index(node):])
                for n in path:
                    level[n] = 0  # resolved, so no later walk reports it again; the error below comes first
            else:
                above = 0 if node is None else level[node]
                for n in reversed(path):
                    above += 1
                    level[n] = above
        if cycles:
            # Named from its member first in file order, walking up the parents (each contains the next).
            order = {n: i for i, n in enumerate(self.csg_specs)}
            first = min((min(c, key=order.__getitem__) for c in cycles), key=order.__getitem__)
            chain, node = [first], parent_of[first]
            while node != first:
                chain.append(node)
                node = parent_of[node]
            raise self.error(_join(_join("csg", first), "children"),
                             f"cycle in csg nodes: {' -> '.join(reversed(chain + [first]))}")
        too_deep = [n for n in self.csg_specs if level[n] == MAX_CSG_DEPTH + 1]
        if too_deep:
            top, node = too_deep[0], too_deep[0]
            while top in parent_of:
                top = parent_of[top]
            raise self.error(_join("csg", node), f"lies {MAX_CSG_DEPTH + 1} CSG levels deep ({top} -> ... -> {node}) or "
                                                 f"deeper; at most {MAX_CSG_DEPTH} (MAX_CSG_DEPTH): flatten chains of one "
                                                 "op into one node: a union of unions is one union with all their "
                                                 "children, likewise intersections, and a difference whose first child is "
                                                 "a difference is one difference")
        return parents

    def render_items(self, parents: dict) -> list:
        if "render_items" not in self.data:
            items = [n for n in self.object_specs if n not in parents] + [n for n in self.csg_specs if n not in parents]
            if not items:
                raise self.error("", "the scene has nothing to render: define at least one [objects.NAME]")
            return items
        w = "render_items"
        v = self.data[w]
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.error(w, f"expected an array of object or csg node names, found {_found(v)}")
        if not v:
            raise self.error(w, "is empty: nothing to render (omit it to render every top-level object and csg node)")
        seen = {}
        for i, n in enumerate(v):
            at = _join(w, i)
            if n not in self.object_specs and n not in self.csg_specs:
                raise self.error(at, f"no object or csg node named {n!r}; {self.defined_items()}")
            if n in seen:
                raise self.error(at, f"{n!r} is listed twice (first at {seen[n]}); to draw the same volume or mesh again, "
                                     "define another object that references it")
            if n in parents:
                raise self.error(at, f"{n!r} is already used at {parents[n]}; list the csg node that contains it instead")
            seen[n] = at
        return list(v)

    # -- building

    def build(self, name):
        """The object or csg node ``name`` with everything under it, children first and in order.

        Iterative (a stack of names, each expanded once): a tree of any depth, one pass."""
        built = {}
        stack = [(name, False)]
        while stack:
            n, expanded = stack.pop()
            if n in self.object_specs:
                built[n] = self.build_leaf(n, self.object_specs[n])
            elif expanded:
                spec = self.csg_specs[n]
                with self.model(spec["where"]):
                    built[n] = CSGNode(spec["op"], [built.pop(c) for c in spec["children"]], name=n)
            else:
                stack.append((n, True))
                stack.extend((c, False) for c in reversed(self.csg_specs[n]["children"]))
        return built[name]

    def build_leaf(self, name, spec) -> Leaf:
        w = spec["where"]
        kw = {
            "volume": self.volume(spec["volume"]) if "volume" in spec else None,
            "transfer_function": self.tfs.get(spec.get("transfer_function")),
            "material": self.materials.get(spec.get("material")),
            "boundary": self.mesh(spec["boundary"]) if "boundary" in spec else None,
            "shading": spec["shading"],
            "emission_only": spec["emission_only"],
            "world_from_object": spec["world_from_object"],
        }
        with self.model(w):
            return Leaf(name=name, **kw)

    def volume(self, name) -> Volume:
        if name not in self.volumes:
            spec = self.volume_specs[name]
            w = spec["where"]
            src = spec["source"]
            if src == "path":
                with self.external(w, f"loading {spec['path']}"):
                    vol = Volume.load(spec["path"], spacing=spec["spacing"], name=name, series=spec["series"])
            else:
                module, func = ("datasets", "volume") if src == "dataset" else ("phantoms", "phantom_volume")
                vol = self.call_provider(module, func, spec["name"], _join(w, src))
                if not isinstance(vol, Volume):
                    raise self.error(_join(w, src), f"glvol.{module}.{func}({spec['name']!r}) returned {type(vol).__name__}, expected a Volume")
            self.volumes[name] = vol
        return self.volumes[name]

    def mesh(self, name) -> Mesh:
        if name not in self.meshes:
            spec = self.mesh_specs[name]
            w = spec["where"]
            src = spec["source"]
            if src == "path":
                with self.external(w, f"loading {spec['path']}"):
                    mesh = Mesh.load(spec["path"], repair=spec["repair"], name=name)
            elif src == "primitive":
                with self.external(w, f"making a {spec['primitive']}"):
                    mesh = getattr(Mesh, spec["primitive"])(name=name, **spec["args"])
            else:
                module, func = ("datasets", "mesh") if src == "dataset" else ("phantoms", "phantom_mesh")
                mesh = self.call_provider(module, func, spec["name"], _join(w, src))
                if not isinstance(mesh, Mesh):
                    raise self.error(_join(w, src), f"glvol.{module}.{func}({spec['name']!r}) returned {type(mesh).__name__}, expected a Mesh")
            self.meshes[name] = mesh
        return self.meshes[name]

    def call_provider(self, module: str, func: str, arg: str, where: str):
        import importlib

        package = __name__.rsplit(".", 2)[0]  # "glvol"
        try:
            mod = importlib.import_module(f"{package}.{module}")
        except ImportError as e:
            raise self.error(where, f"{package}.{module} is not available ({e}); use path = \"...\" instead") from e
        fn = getattr(mod, func, None)
        if fn is None:
            raise self.error(where, f"{package}.{module} has no function {func}()")
        with self.external(where, f"{package}.{module}.{func}({arg!r})"):
            return fn(arg)


def _default_name(file: str) -> str:
    if file == "<string>":
        return "scene"
    base = os.path.basename(file)
    return base[:-5] if base.lower().endswith(".toml") else base
