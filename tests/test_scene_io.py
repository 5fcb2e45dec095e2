"""The TOML scene format: a full file round-trips, and every class of error names its key path."""
from __future__ import annotations

import importlib
import os
import pathlib
import re
import textwrap
import tomllib

import numpy as np
import pytest

from glvol.errors import MeshError, SceneError, ValidationError
from glvol.render.options import OPTIONS, RenderOptions
from glvol.scene import CSGNode, Leaf, Mesh, Phong, Scene
from glvol.scene.io import SceneFile, load_scene, load_scene_text
from glvol.scene.transform import euler_xyz, scaling, transform_points, translation

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))


@pytest.fixture
def data_dir(tmp_path):
    """A folder with small volumes and meshes the scene texts below refer to."""
    rng = np.random.default_rng(0)
    np.save(tmp_path / "ct.npy", rng.integers(-1000, 2000, size=(6, 5, 4)).astype(np.int16))
    np.save(tmp_path / "mr.npy", rng.random((4, 4, 4), dtype=np.float32))
    np.save(tmp_path / "flat.npy", np.zeros((4, 4), np.float32))
    bad = np.ones((3, 3, 3), np.float32)
    bad[1, 1, 1] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    import nibabel

    nibabel.save(nibabel.Nifti1Image(np.zeros((4, 4, 4), np.int16), np.eye(4)), str(tmp_path / "ct.nii.gz"))
    import trimesh

    trimesh.creation.icosphere(subdivisions=1, radius=5.0).export(tmp_path / "ball.stl")
    open_box = trimesh.creation.box(extents=(1, 1, 1))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # drop a triangle: not closed
    open_box.export(tmp_path / "open.stl")
    return tmp_path


def load(text, tmp_path, name="scene.toml"):
    return load_scene_text(textwrap.dedent(text), path=str(tmp_path / name))


#: The least a scene needs: one volume object.
MINIMAL_OBJECTS = """
[volumes.v]
path = "mr.npy"
[transfer_functions.t]
preset = "mip_ramp"
[objects.o]
volume = "v"
transfer_function = "t"
"""


FULL = """
name = "full"
background = [0.1, 0.2, 0.3]

[camera]
eye = [0, -500, 100]
target = [0, 0, 0]
up = [0, 0, 1]
fov_y = 40
width = 320
height = 200

[render]
step_factor = 0.5
max_fragments = 32
early_termination = 0.95
mode = "composite"

[[lights]]
kind = "directional"
direction = [0, 0, -2]
intensity = 0.5

[[lights]]
kind = "point"
position = [10, 20, 30]
color = [1, 0.5, 0.25]

[[lights]]
kind = "headlight"

[volumes.ct]
path = "ct.npy"
spacing = [0.5, 0.75, 2.0]

[volumes.mr]
path = "mr.npy"
spacing = 1.5

[volumes.unused]
path = "flat.npy"            # validated (exists) but never loaded: no object uses it

[meshes.block]
primitive = "box"
lo = [-1, -2, -3]
hi = [1, 2, 3]

[meshes.ball]
primitive = "sphere"
radius = 4
center = [1, 1, 1]
subdivisions = 2

[meshes.ring]
primitive = "torus"
major_radius = 5
minor_radius = 1
sections = 24

[meshes.can]
primitive = "cylinder"
radius = 2
height = 6

[meshes.file_ball]
path = "ball.stl"

[transfer_functions.bone]
preset = "ct_bone"
unit_distance = 2.0

[transfer_functions.ramp]
points = [[0, 0, 0, 0, 0], [0.5, 1, 1, 1, 0.5], [1, 1, 1, 1, 1]]
relative = true

[materials.glass]
color = [0.5, 0.75, 1]
extinction = 0.25
[materials.glass.surface]
color = [1, 1, 0]
opacity = 0.5
ambient = 0.1
diffuse = 0.6
specular = 0.9
shininess = 50

[materials.plain]

[objects.bones]
volume = "ct"
transfer_function = "bone"
shading = true
transform = { translate = [10, 20, 30], rotate = [30, 45, 60], scale = [2, 3, 4] }

[objects.bones_again]
volume = "ct"
transfer_function = "bone"
material = "glass"
boundary = "ball"
shading = { ambient = 0.3, shininess = 8 }

[objects.brain]
volume = "mr"
transfer_function = "ramp"
transform = { matrix = [[0, -1, 0, 5], [1, 0, 0, 6], [0, 0, 1, 7], [0, 0, 0, 1]] }

[objects.block]
material = "glass"
boundary = "block"
transform = { scale = 2 }

[objects.ring]
material = "plain"
boundary = "ring"

[objects.can]
material = "plain"
boundary = "can"
transform = { rotate = [90, 0, 0] }

[objects.stl]
material = "plain"
boundary = "file_ball"

[objects.ball2]
material = "glass"
boundary = "ball"
transform = { translate = [3, 0, 0] }

[csg.inner]
op = "union"
children = ["ring", "can"]

[csg.cut]
op = "difference"
children = ["block", "inner", "ball2"]

[csg.both]
op = "intersection"
children = ["bones", "bones_again"]
"""


def test_full_file_round_trips(data_dir):
    f = load(FULL, data_dir)
    assert isinstance(f, SceneFile) and isinstance(f.scene, Scene)
    s = f.scene
    assert s.name == "full"
    assert s.background == (0.1, 0.2, 0.3)
    assert f.path == str(data_dir / "scene.toml")

    # Top-level items: objects not used as children, then csg roots, each in file order.
    assert [type(i).__name__ for i in s.items] == ["Leaf", "Leaf", "CSGNode", "CSGNode"]
    assert [i.name for i in s.items] == ["brain", "stl", "cut", "both"]
    assert len(s.leaves()) == 8
    cut = s.items[2]
    assert cut.op == "difference"
    assert [c.name for c in cut.children] == ["block", "inner", "ball2"]
    inner = cut.children[1]
    assert isinstance(inner, CSGNode) and inner.op == "union"
    assert [c.name for c in inner.children] == ["ring", "can"]
    assert s.items[3].op == "intersection"

    leaves = {l.name: l for l in s.leaves()}
    # Instancing: one Volume / Mesh object per name.
    assert leaves["bones"].volume is leaves["bones_again"].volume
    assert leaves["bones_again"].boundary is leaves["ball2"].boundary
    assert leaves["block"].material is leaves["ball2"].material
    assert leaves["bones"].transfer_function is leaves["bones_again"].transfer_function
    assert leaves["brain"].volume is not leaves["bones"].volume

    ct = leaves["bones"].volume
    assert ct.name == "ct" and ct.shape == (6, 5, 4) and ct.spacing == (0.5, 0.75, 2.0)
    assert leaves["brain"].volume.spacing == (1.5, 1.5, 1.5)
    assert leaves["stl"].boundary.name == "file_ball"
    assert np.allclose(np.linalg.norm(leaves["stl"].boundary.vertices, axis=1), 5.0)

    # Transforms: T @ Rz Ry Rx @ S.
    expected = translation([10, 20, 30]) @ euler_xyz([30, 45, 60]) @ scaling([2, 3, 4])
    assert np.allclose(leaves["bones"].world_from_object, expected)
    # ... spelled out on points: scale first, then rotate, then translate.
    can = leaves["can"].world_from_object  # rotate 90 degrees about x: y -> z
    assert np.allclose(transform_points(can, [[0, 1, 0]]), [[0, 0, 1]])
    m = load("""
        [meshes.b]
        primitive = "box"
        lo = [0, 0, 0]
        hi = [1, 1, 1]
        [objects.o]
        material = "m"
        boundary = "b"
        transform = { translate = [1, 0, 0], rotate = [0, 0, 90], scale = 2 }
        [materials.m]
    """, data_dir).scene.leaves()[0].world_from_object
    # (1, 0, 0) --scale--> (2, 0, 0) --rotz 90--> (0, 2, 0) --translate--> (1, 2, 0)
    assert np.allclose(transform_points(m, [[1, 0, 0]]), [[1, 2, 0]])
    # Rz Ry Rx: x rotation applies first.
    r = load("""
        [materials.m]
        [meshes.b]
        primitive = "sphere"
        radius = 1
        [objects.o]
        material = "m"
        boundary = "b"
        transform = { rotate = [90, 0, 90] }
    """, data_dir).scene.leaves()[0].world_from_object
    # (0, 1, 0) --rotx 90--> (0, 0, 1) --rotz 90--> (0, 0, 1)
    assert np.allclose(transform_points(r, [[0, 1, 0]]), [[0, 0, 1]])
    # (1, 0, 0) --rotx--> (1, 0, 0) --rotz 90--> (0, 1, 0)
    assert np.allclose(transform_points(r, [[1, 0, 0]]), [[0, 1, 0]])
    assert np.allclose(leaves["brain"].world_from_object[:3, 3], [5, 6, 7])
    assert np.allclose(leaves["block"].world_from_object, scaling(2))
    assert np.allclose(leaves["ring"].world_from_object, np.eye(4))

    # Default boundary of a volume leaf: its box.
    assert np.allclose(leaves["bones"].boundary.bounds(), [[-0.25, -0.375, -1.0], [2.75, 3.375, 7.0]])
    assert leaves["ball2"].boundary.name == "ball"
    assert np.allclose(leaves["ball2"].boundary.bounds(), [[-3, -3, -3], [5, 5, 5]], atol=0.2)

    # Transfer functions.
    bone = leaves["bones"].transfer_function
    assert bone.name == "bone" and bone.unit_distance == 2.0 and not bone.relative
    ramp = leaves["brain"].transfer_function
    assert ramp.relative and ramp.points.shape == (3, 5) and ramp.name == "ramp"

    # Materials and shading.
    glass = leaves["block"].material
    assert glass.name == "glass" and glass.color == (0.5, 0.75, 1.0) and glass.extinction == 0.25
    assert glass.surface.color == (1.0, 1.0, 0.0) and glass.surface.opacity == 0.5
    assert glass.surface.phong.as_vec4() == (0.1, 0.6, 0.9, 50.0)
    assert leaves["ring"].material.extinction == 0.0 and not leaves["ring"].material.surface.visible
    assert isinstance(leaves["bones"].shading, Phong) and leaves["bones"].shading.as_vec4() == Phong().as_vec4()
    sh = leaves["bones_again"].shading
    assert (sh.ambient, sh.diffuse, sh.shininess) == (0.3, Phong().diffuse, 8.0)
    assert leaves["brain"].shading is None

    # Lights, camera, render options.
    kinds = [l.kind for l in s.lights]
    assert kinds == ["directional", "point", "headlight"]
    assert np.allclose(s.lights[0].direction, [0, 0, -1]) and s.lights[0].intensity == 0.5
    assert np.allclose(s.lights[1].position, [10, 20, 30]) and np.allclose(s.lights[1].color, [1, 0.5, 0.25])
    cam = f.camera
    assert cam is s.camera
    assert np.allclose(cam.eye, [0, -500, 100]) and cam.fov_y == 40 and (cam.width, cam.height) == (320, 200)
    assert cam.projection == "perspective"
    assert f.render == {"step_factor": 0.5, "max_fragments": 32, "early_termination": 0.95, "mode": "composite"}
    assert "full" in repr(f) or "scene.toml" in repr(f)


def test_defaults_and_minimal_file(data_dir):
    f = load(MINIMAL_OBJECTS, data_dir, name="tiny.toml")
    assert f.camera is None and f.render == {}
    assert f.scene.name == "tiny"
    assert [l.kind for l in f.scene.lights] == ["headlight"]
    assert f.scene.background == (0.0, 0.0, 0.0)
    assert f.scene.leaves()[0].transfer_function.relative  # preset default kept
    assert f.scene.leaves()[0].volume.spacing == (1.0, 1.0, 1.0)
    cam = f.resolved_camera()  # no [camera]: the default camera at 512 x 512
    assert (cam.width, cam.height) == (512, 512)
    g = load_scene_text("[render]\nwidth = 64\nheight = 32\n" + MINIMAL_OBJECTS, path=str(data_dir / "s.toml"))
    assert g.camera is None and (g.resolved_camera().width, g.resolved_camera().height) == (64, 32)


def test_no_lights_and_render_size_feeds_camera(data_dir):
    f = load("""
        lights = []
        [render]
        width = 100
        height = 50
        mode = "mip"
        [camera]
        eye = [0, 0, 10]
        target = [0, 0, 0]
        projection = "orthographic"
        ortho_height = 20
    """ + MINIMAL_OBJECTS, data_dir)
    assert f.scene.lights == []
    assert (f.camera.width, f.camera.height) == (100, 50)
    assert f.camera.projection == "orthographic" and f.camera.ortho_height == 20
    assert f.render == {"width": 100, "height": 50, "mode": "mip"}


def test_render_items_select_and_order(data_dir):
    text = """
        render_items = ["c", "a"]
        [materials.m]
        [meshes.s]
        primitive = "sphere"
        radius = 1
        [meshes.never]
        path = "open.stl"            # not closed, but never built: not an error
        [objects.a]
        material = "m"
        boundary = "s"
        [objects.b]
        material = "m"
        boundary = "never"
        [objects.c]
        material = "m"
        boundary = "s"
    """
    f = load(text, data_dir)
    assert [i.name for i in f.scene.items] == ["c", "a"]
    assert f.scene.items[0].boundary is f.scene.items[1].boundary


def test_load_scene_resolves_paths_relative_to_the_file(data_dir, tmp_path, monkeypatch):
    sub = tmp_path / "scenes"
    sub.mkdir()
    (sub / "s.toml").write_text(textwrap.dedent("""
        [volumes.v]
        path = "../ct.npy"
        [transfer_functions.t]
        preset = "ct_bone"
        [objects.o]
        volume = "v"
        transfer_function = "t"
    """))
    elsewhere = tmp_path / "a" / "b"  # ../ct.npy does not exist from here
    elsewhere.mkdir(parents=True)
    monkeypatch.chdir(elsewhere)
    f = load_scene(sub / "s.toml")
    assert f.scene.leaves()[0].volume.shape == (6, 5, 4)
    assert f.path == str(sub / "s.toml")
    # load_scene_text: relative to base_dir, or the working directory.
    text = (sub / "s.toml").read_text()
    assert load_scene_text(text, base_dir=sub).scene.leaves()[0].volume.shape == (6, 5, 4)
    with pytest.raises(SceneError, match=r"<string>: volumes\.v\.path: volume file not found"):
        load_scene_text(text)


def test_load_scene_missing_and_unreadable(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        load_scene(tmp_path / "nope.toml")
    (tmp_path / "bom.toml").write_bytes(b'\xef\xbb\xbfname = "x"\n[materials.m]\n[meshes.b]\nprimitive = "sphere"\nradius = 1\n'
                                      b'[objects.o]\nmaterial = "m"\nboundary = "b"\n')
    assert load_scene(tmp_path / "bom.toml").scene.name == "x"
    (tmp_path / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(SceneError, match=r"latin1\.toml: line 1: not UTF-8"):
        load_scene(tmp_path / "latin1.toml")


def test_toml_syntax_error_names_file_and_line(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('name = "x"\n\n[objects.a]\nmaterial = \n')
    with pytest.raises(SceneError) as e:
        load_scene(p)
    msg = str(e.value)
    assert "broken.toml: line 4, column" in msg and "TOML syntax error" in msg and "material =" in msg
    with pytest.raises(SceneError, match=r"scene\.toml: line 2, column \d+: TOML syntax error: Cannot overwrite"):
        load_scene_text("a = 1\na = 2\n", path="scene.toml")
    with pytest.raises(SceneError, match=r"line 2 \(end of file\)"):
        load_scene_text("a = 1\nb = [1,\n", path="scene.toml")


# ---- every class of error names the key path ------------------------------------------

BASE = """
[volumes.ct]
path = "ct.npy"
[transfer_functions.bone]
preset = "ct_bone"
[materials.m]
[meshes.s]
primitive = "sphere"
radius = 1
"""

OBJ = """
[objects.ct]
volume = "ct"
transfer_function = "bone"
"""

CASES = {
    # unknown keys, at every level
    "top-level": ("nmae = 1" + BASE + OBJ, ["scene.toml: nmae: unknown key", "allowed keys in the top level", "did you mean 'name'"]),
    "after-table": (BASE + OBJ + 'background = [0, 0, 0]', ["objects.ct.background: unknown key", "must come before the first [table]"]),
    "object-key": (BASE + OBJ + "trnasform = {}", ["scene.toml: objects.ct.trnasform: unknown key", "boundary, emission_only, material, shading, transfer_function, transform, volume", "did you mean 'transform'"]),
    "transform-key": (BASE + OBJ + "transform = { translate = [0, 0, 0], shear = 1 }", ["objects.ct.transform.shear: unknown key", "matrix, rotate, scale, translate"]),
    "surface-key": (BASE + OBJ + "[materials.x.surface]\nglossy = 1", ["materials.x.surface.glossy: unknown key"]),
    "shading-key": (BASE + OBJ + "shading = { shine = 3 }", ["objects.ct.shading.shine: unknown key", "did you mean 'shininess'"]),
    "volume-key": (BASE + OBJ + "[volumes.b]\npath = 'ct.npy'\ncolor = 1", ["volumes.b.color: unknown key", "dataset, path, phantom, series, spacing"]),
    "mesh-key": (BASE + OBJ + "[meshes.b]\npth = 'ball.stl'", ["meshes.b.pth: unknown key", "did you mean 'path'"]),
    "primitive-key": (BASE + OBJ + "[meshes.b]\nprimitive = 'box'\nlo = [0,0,0]\nhi = [1,1,1]\nradius = 1", ["meshes.b.radius: unknown key for primitive = \"box\"", "hi, lo, primitive"]),
    "primitive-missing": (BASE + OBJ + "[meshes.b]\nprimitive = 'torus'\nmajor_radius = 2", ["meshes.b: missing required key 'minor_radius' for primitive = \"torus\""]),
    "path-mesh-key": (BASE + OBJ + "[meshes.b]\npath = 'ball.stl'\nradius = 1", ["meshes.b.radius: unknown key for a path mesh", "path, repair"]),
    "camera-key": ("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov = 30" + BASE + OBJ, ["camera.fov: unknown key", "did you mean 'fov_y'"]),
    "render-key": ("[render]\nsteps = 3" + BASE + OBJ, ["render.steps: unknown key", "brick_size, early_termination, empty_space_skipping, height, lighting, max_fragments, mode, scatter_g, scatter_samples, shadow_geometry, shadow_length, shadow_step_factor, step_factor, truncation, width"]),
    "light-key": ("[[lights]]\nkind = 'headlight'\ndirection = [0, 0, 1]" + BASE + OBJ, ["lights[0].direction: unknown key for kind = \"headlight\"", "color, intensity, kind"]),
    "csg-key": (BASE + OBJ + "[csg.c]\nop = 'union'\nchildren = ['ct']\nname = 'x'", ["csg.c.name: unknown key", "children, op"]),
    "tf-key": (BASE + OBJ + "[transfer_functions.t]\npreset = 'ct_bone'\nunit = 1", ["transfer_functions.t.unit: unknown key", "did you mean 'unit_distance'"]),
    # unknown references list what exists
    "ref-volume": (BASE + OBJ.replace('volume = "ct"', 'volume = "nope"'), ["objects.ct.volume: no volume named 'nope'", "defined in [volumes]: ct"]),
    "ref-tf": (BASE + OBJ.replace('"bone"', '"bones"'), ["objects.ct.transfer_function: no transfer function named 'bones'", "defined in [transfer_functions]: bone"]),
    "ref-material": (BASE + OBJ + 'material = "glass"', ["objects.ct.material: no material named 'glass'", "defined in [materials]: m"]),
    "ref-boundary": (BASE + OBJ + 'boundary = "cube"', ["objects.ct.boundary: no mesh named 'cube'", "defined in [meshes]: s"]),
    "ref-none-defined": (OBJ, ["objects.ct.volume: no volume named 'ct': the file has no [volumes.NAME] tables"]),
    "ref-csg-child": (BASE + OBJ + "[csg.c]\nop = 'union'\nchildren = ['ct', 'cx']", ["csg.c.children[1]: no object or csg node named 'cx'", "defined objects: ct; csg nodes: c"]),
    "ref-render-item": ("render_items = ['ct', 'q']" + BASE + OBJ, ["render_items[1]: no object or csg node named 'q'", "defined objects: ct"]),
    # csg structure
    "cycle": (BASE + OBJ + "[csg.a]\nop = 'union'\nchildren = ['b']\n[csg.b]\nop = 'union'\nchildren = ['c', 'ct']\n[csg.c]\nop = 'union'\nchildren = ['a']",
              ["cycle in csg nodes: a -> b -> c -> a", "scene.toml: csg.a.children"]),
    "self-cycle": (BASE + OBJ + "[csg.a]\nop = 'union'\nchildren = ['ct', 'a']", ["csg.a.children[1]: cycle: csg node 'a' contains itself"]),
    "used-twice": (BASE + OBJ + "[csg.a]\nop = 'union'\nchildren = ['ct']\n[csg.b]\nop = 'union'\nchildren = ['ct']",
                   ["csg.b.children[0]: 'ct' is already used at csg.a.children[0]", "define another object"]),
    "used-twice-same-list": (BASE + OBJ + "[csg.a]\nop = 'union'\nchildren = ['ct', 'ct']", ["csg.a.children[1]: 'ct' is already used at csg.a.children[0]"]),
    "item-and-child": ("render_items = ['a', 'ct']" + BASE + OBJ + "[csg.a]\nop = 'union'\nchildren = ['ct']", ["render_items[1]: 'ct' is already used at csg.a.children[0]"]),
    "item-twice": ("render_items = ['ct', 'ct']" + BASE + OBJ, ["render_items[1]: 'ct' is listed twice (first at render_items[0])"]),
    "items-empty": ("render_items = []" + BASE + OBJ, ["render_items: is empty"]),
    "items-type": ("render_items = 'ct'" + BASE + OBJ, ['render_items: expected an array of object or csg node names, found "ct" (string)']),
    "name-clash": (BASE + OBJ + "[csg.ct]\nop = 'union'\nchildren = ['ct']", ["csg.ct: the name 'ct' is also used by objects.ct"]),
    "difference-one-child": (BASE + OBJ + "[csg.d]\nop = 'difference'\nchildren = ['ct']", ["csg.d.children: difference needs at least 2 children, found 1"]),
    "csg-op": (BASE + OBJ + "[csg.d]\nop = 'minus'\nchildren = ['ct']", ['csg.d.op: expected one of "union", "intersection", "difference", found "minus" (string)']),
    "csg-missing-op": (BASE + OBJ + "[csg.d]\nchildren = ['ct']", ["csg.d: missing required key 'op'"]),
    "children-type": (BASE + OBJ + "[csg.d]\nop = 'union'\nchildren = 'ct'", ['csg.d.children: expected an array of object or csg node names, found "ct" (string)']),
    "nothing": (BASE, ["scene.toml: the scene has nothing to render"]),
    # TOML integers are unbounded: one beyond float64 is not finite (it raised OverflowError; found by fuzzing)
    # a path quoted in a message keeps it on one line (a newline in a file name is escaped)
    "path-newline": (BASE.replace('"ct.npy"', '"c\\nt.npy"') + OBJ, ["volumes.ct.path: volume file not found: ", "c\\nt.npy"]),
    "huge-integer": ("background = [1" + "0" * 400 + ", 0, 0]\n" + BASE + OBJ,
                     ["background[0]: expected a finite number in [0, 1], found 1000"]),
    # types, lengths, NaN, ranges
    "rotate-string": (BASE + OBJ + 'transform = { rotate = "90" }', ['scene.toml: objects.ct.transform.rotate: expected an array of 3 numbers, found "90" (string)']),
    "rotate-element": (BASE + OBJ + 'transform = { rotate = [0, "x", 0] }', ['objects.ct.transform.rotate[1]: expected a number, found "x" (string)']),
    "translate-length": (BASE + OBJ + "transform = { translate = [1, 2] }", ["objects.ct.transform.translate: expected an array of 3 numbers, found 2: [1, 2]"]),
    "translate-nan": (BASE + OBJ + "transform = { translate = [nan, 0, 0] }", ["objects.ct.transform.translate[0]: expected a finite number, found nan"]),
    "translate-inf": (BASE + OBJ + "transform = { translate = [0, -inf, 0] }", ["objects.ct.transform.translate[1]: expected a finite number, found -inf"]),
    "bool-number": ("background = [0, true, 0]" + BASE + OBJ, ["background[1]: expected a number in [0, 1], found true (boolean)"]),
    "background-range": ("background = [0, 2, 0]" + BASE + OBJ, ["background[1]: expected a number in [0, 1], found 2"]),
    "transform-type": (BASE + OBJ + "transform = [1, 2, 3]", ["objects.ct.transform: expected a table, found [1, 2, 3] (array of 3)"]),
    "spacing-zero": (BASE.replace('path = "ct.npy"', 'path = "ct.npy"\nspacing = [1, 0, 1]') + OBJ, ["volumes.ct.spacing[1]: expected a number > 0, found 0"]),
    "spacing-negative": (BASE.replace('path = "ct.npy"', 'path = "ct.npy"\nspacing = -1') + OBJ, ["volumes.ct.spacing: expected a number > 0, found -1"]),
    "spacing-string": (BASE.replace('path = "ct.npy"', 'path = "ct.npy"\nspacing = "1mm"') + OBJ, ['volumes.ct.spacing: expected a number or an array of 3 numbers, found "1mm" (string)']),
    "scale-zero": (BASE + OBJ + "transform = { scale = 0 }", ["objects.ct.transform.scale: expected nonzero scale factors, found 0", "singular"]),
    "scale-zero-component": (BASE + OBJ + "transform = { scale = [1, 0, 1] }", ["objects.ct.transform.scale: expected nonzero scale factors", "singular"]),
    "scale-tiny": (BASE + OBJ + "transform = { scale = [1e-200, 1, 1] }", ["objects.ct.transform: singular transform (det of linear part = 1e-200)", "check scale"]),
    "matrix-exclusive": (BASE + OBJ + "transform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], scale = 2 }", ["objects.ct.transform: matrix excludes translate, rotate and scale, found matrix with scale"]),
    "matrix-shape": (BASE + OBJ + "transform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0]] }", ["objects.ct.transform.matrix: expected 4 rows of 4 numbers"]),
    "matrix-row": (BASE + OBJ + "transform = { matrix = [[1,0,0,0],[0,1,0],[0,0,1,0],[0,0,0,1]] }", ["objects.ct.transform.matrix[1]: expected an array of 4 numbers, found 3"]),
    "matrix-last-row": (BASE + OBJ + "transform = { matrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]] }", ["objects.ct.transform.matrix: last row must be [0, 0, 0, 1], got [0.0, 0.0, 1.0, 1.0]"]),
    "matrix-singular": (BASE + OBJ + "transform = { matrix = [[1,0,0,0],[2,0,0,0],[0,0,1,0],[0,0,0,1]] }", ["objects.ct.transform.matrix: singular transform (det of linear part = 0)"]),
    "section-type": ("volumes = 3" + OBJ, ["scene.toml: volumes: expected a table, found 3 (integer)"]),
    "entry-type": ("[volumes]\nct = 'ct.npy'" + OBJ, ['volumes.ct: expected a table, found "ct.npy" (string)']),
    "quoted-name": (BASE + '[objects."my obj"]\nvolume = "ct"\ntransfer_function = "bone"\ntransform = { scale = "big" }', ['objects."my obj".transform.scale: expected a number or an array of 3 numbers']),
    # files
    "volume-missing-file": (BASE.replace("ct.npy", "data/missing.npy") + OBJ, ["volumes.ct.path: volume file not found:", "missing.npy", "relative to the scene file's folder"]),
    "mesh-missing-file": (BASE + OBJ + "boundary = 'b'\n[meshes.b]\npath = 'nope.stl'", ["meshes.b.path: mesh file not found"]),
    "volume-suffix": (BASE.replace("ct.npy", "ball.stl") + OBJ, ["volumes.ct.path: unsupported volume file type \"ball.stl\"; expected .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, .npz, .inr, .inr.gz, .inv3"]),
    "volume-dir": (BASE.replace("ct.npy", ".") + OBJ, ["volumes.ct: ", "no DICOM image files in this folder"]),  # a folder is read as a DICOM series
    "spacing-nifti": (BASE.replace('path = "ct.npy"', 'path = "ct.nii.gz"\nspacing = 1') + OBJ,
                      ["volumes.ct.spacing: this file type carries its own geometry (its affine); remove spacing"]),
    "series-file": (BASE.replace('path = "ct.npy"', 'path = "ct.npy"\nseries = "1.2.3"') + OBJ,
                    ["volumes.ct.series: chooses a series of a DICOM folder; path is a file"]),
    "two-sources": (BASE.replace('path = "ct.npy"', 'path = "ct.npy"\nphantom = "chest_ct"') + OBJ, ["volumes.ct: needs exactly one of path, dataset, phantom; found path and phantom"]),
    "no-source": (BASE + OBJ + "[meshes.b]\nrepair = true", ["meshes.b: needs exactly one of path, primitive, dataset, phantom; found none"]),
    "spacing-dataset": (BASE + OBJ + "[volumes.d]\ndataset = 'chest_ct'\nspacing = 1", ["volumes.d.spacing: applies only to path volumes"]),
    # objects
    "volume-without-tf": (BASE + "[objects.o]\nvolume = 'ct'", ["objects.o: a volume object needs transfer_function", "defined in [transfer_functions]: bone"]),
    "tf-without-volume": (BASE + "[objects.o]\nmaterial = 'm'\nboundary = 's'\ntransfer_function = 'bone'", ["objects.o.transfer_function: given without volume"]),
    "material-without-boundary": (BASE + "[objects.o]\nmaterial = 'm'", ["objects.o: a material object needs boundary"]),
    "empty-object": (BASE + "[objects.o]", ["objects.o: needs volume"]),
    "shading-material": (BASE + "[objects.o]\nmaterial = 'm'\nboundary = 's'\nshading = true", ["objects.o.shading: gradient shading needs a volume"]),
    "shading-type": (BASE + OBJ + "shading = 'phong'", ['objects.ct.shading: expected true, false or a table']),
    "shininess-range": (BASE + OBJ + "shading = { shininess = 0.5 }", ["objects.ct.shading.shininess: expected a number >= 1, found 0.5"]),
    # resources
    "preset-unknown": (BASE + OBJ + "[transfer_functions.t]\npreset = 'bone'", ['transfer_functions.t.preset: expected one of "ct_bone", "ct_soft_tissue"']),
    "tf-both": (BASE + OBJ + "[transfer_functions.t]\npreset = 'ct_bone'\npoints = [[0, 0, 0, 0, 0]]", ["transfer_functions.t: needs exactly one of preset, points; found preset and points"]),
    "tf-row": (BASE + OBJ + "[transfer_functions.t]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1]]", ["transfer_functions.t.points[1]: expected a row [value, r, g, b, alpha] of 5 numbers, found [1, 1, 1, 1] (array of 4)"]),
    "tf-order": (BASE + OBJ + "[transfer_functions.t]\npoints = [[0, 0, 0, 0, 0], [0, 1, 1, 1, 1]]", ["transfer_functions.t.points[1][0]: values must increase strictly: 0 follows 0"]),
    "tf-colour": (BASE + OBJ + "[transfer_functions.t]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1.5, 1, 1]]", ["transfer_functions.t.points[1][2]: expected a number in [0, 1], found 1.5"]),
    "tf-unit": (BASE + OBJ + "[transfer_functions.t]\npreset = 'ct_bone'\nunit_distance = 0", ["transfer_functions.t.unit_distance: expected a number > 0, found 0"]),
    "tf-relative": (BASE + OBJ + "[transfer_functions.t]\npreset = 'ct_bone'\nrelative = 1", ["transfer_functions.t.relative: expected true or false, found 1 (integer)"]),
    "material-colour": (BASE + OBJ + "[materials.x]\ncolor = [1, 1]", ["materials.x.color: expected an array of 3 numbers, found 2"]),
    "material-extinction": (BASE + OBJ + "[materials.x]\nextinction = -0.1", ["materials.x.extinction: expected a number >= 0, found -0.1"]),
    "surface-opacity": (BASE + OBJ + "[materials.x.surface]\nopacity = 2", ["materials.x.surface.opacity: expected a number in [0, 1], found 2"]),
    "surface-type": (BASE + OBJ + "[materials.x]\nsurface = 1", ["materials.x.surface: expected a table, found 1 (integer)"]),
    "primitive-unknown": (BASE + OBJ + "[meshes.b]\nprimitive = 'cube'", ['meshes.b.primitive: expected one of "box", "sphere", "torus", "cylinder", found "cube"']),
    "box-order": (BASE + OBJ + "[meshes.b]\nprimitive = 'box'\nlo = [0, 0, 0]\nhi = [1, 0, 1]", ["meshes.b.hi: must exceed lo in every component"]),
    "torus-radii": (BASE + OBJ + "[meshes.b]\nprimitive = 'torus'\nmajor_radius = 1\nminor_radius = 2", ["meshes.b.minor_radius: must be smaller than major_radius"]),
    "sphere-radius": (BASE + OBJ + "[meshes.b]\nprimitive = 'sphere'\nradius = 0", ["meshes.b.radius: expected a number > 0, found 0"]),
    "subdivisions-int": (BASE + OBJ + "[meshes.b]\nprimitive = 'sphere'\nradius = 1\nsubdivisions = 2.0", ["meshes.b.subdivisions: expected an integer in [0, 7], found 2.0 (float)"]),
    "repair-type": (BASE + OBJ + "[meshes.b]\npath = 'ball.stl'\nrepair = 'yes'", ['meshes.b.repair: expected true or false, found "yes" (string)']),
    # camera, render, lights
    "camera-missing-eye": ("[camera]\ntarget = [0, 0, 0]" + BASE + OBJ, ["camera: missing required key 'eye'"]),
    "camera-fov": ("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nfov_y = 180" + BASE + OBJ, ["camera.fov_y: expected a number in (0, 180), found 180"]),
    "camera-ortho": ("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\northo_height = 5" + BASE + OBJ, ['camera.ortho_height: applies only with projection = "orthographic"']),
    "camera-projection": ("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nprojection = 'fisheye'" + BASE + OBJ, ['camera.projection: expected one of "perspective", "orthographic", found "fisheye"']),
    "camera-width-conflict": ("[render]\nwidth = 100\n[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nwidth = 200" + BASE + OBJ, ["camera.width: 200 disagrees with render.width = 100"]),
    "camera-model": ("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 0]\nup = [0, 0, 2]" + BASE + OBJ, ["scene.toml: camera: camera: up [0.0, 0.0, 2.0] is parallel to the view direction"]),
    "render-mode": ("[render]\nmode = 'MIP'" + BASE + OBJ, ['render.mode: expected one of "composite", "mip", found "MIP" (string)']),
    "render-early": ("[render]\nearly_termination = 1.5" + BASE + OBJ, ["render.early_termination: expected a number in (0, 1], found 1.5"]),
    "render-early-zero": ("[render]\nearly_termination = 0" + BASE + OBJ, ["render.early_termination: expected a number in (0, 1], found 0"]),
    "render-fragments": ("[render]\nmax_fragments = 1.5" + BASE + OBJ, ["render.max_fragments: expected an integer in [1, 256], found 1.5 (float)"]),
    "render-fragments-range": ("[render]\nmax_fragments = 300" + BASE + OBJ, ["render.max_fragments: expected an integer in [1, 256], found 300"]),
    "render-step": ("[render]\nstep_factor = 0" + BASE + OBJ, ["render.step_factor: expected a number > 0, found 0"]),
    "render-width": ("[render]\nwidth = 0" + BASE + OBJ, ["render.width: expected an integer in [1, 16384], found 0"]),
    "render-type": ("render = 3" + BASE + OBJ, ["render: expected a table, found 3 (integer)"]),
    "lights-table": ("[lights]\nkind = 'headlight'" + BASE + OBJ, ["lights: expected an array of tables (write [[lights]], not [lights])"]),
    "light-kind": ("[[lights]]\nkind = 'spot'" + BASE + OBJ, ['lights[0].kind: expected one of "directional", "point", "headlight", found "spot"']),
    "light-no-kind": ("[[lights]]\nintensity = 1" + BASE + OBJ, ["lights[0]: missing required key 'kind'"]),
    "light-direction-missing": ("[[lights]]\nkind = 'headlight'\n[[lights]]\nkind = 'directional'" + BASE + OBJ, ["lights[1]: missing required key 'direction' for kind = \"directional\""]),
    "light-zero-direction": ("[[lights]]\nkind = 'directional'\ndirection = [0, 0, 0]" + BASE + OBJ, ["lights[0].direction: expected a nonzero vector"]),
    "light-intensity": ("[[lights]]\nkind = 'point'\nposition = [0, 0, 0]\nintensity = -1" + BASE + OBJ, ["lights[0].intensity: expected a number >= 0, found -1"]),
    "name-type": ("name = 3" + BASE + OBJ, ["scene.toml: name: expected a string, found 3 (integer)"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_error_names_key_path(case, data_dir):
    text, expected = CASES[case]
    with pytest.raises(SceneError) as e:
        load_scene_text(text, path=str(data_dir / "scene.toml"))
    msg = str(e.value)
    assert str(data_dir / "scene.toml") in msg
    assert len(msg.splitlines()) == 1, f"not one line: {msg!r}"
    for part in expected:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_model_errors_keep_class_and_message(data_dir):
    # MeshError from Mesh.load: class and original message kept, key path prefixed.
    with pytest.raises(MeshError) as e:
        load(BASE + OBJ + "boundary = 'b'\n[meshes.b]\npath = 'open.stl'", data_dir)
    msg = str(e.value)
    assert msg.startswith(f"{data_dir / 'scene.toml'}: meshes.b: mesh 'b' is not closed and 2-manifold")
    assert "boundary edges" in msg and isinstance(e.value.__cause__, MeshError)
    # SceneError from Volume.load / Volume.
    with pytest.raises(SceneError, match=r"scene\.toml: volumes\.ct: volume 'ct': expected a 3D array, got shape \(4, 4\)"):
        load(BASE.replace("ct.npy", "flat.npy") + OBJ, data_dir)
    with pytest.raises(SceneError, match=r"scene\.toml: volumes\.ct: volume 'ct': 1 NaN/Inf voxels"):
        load(BASE.replace("ct.npy", "nan.npy") + OBJ, data_dir)
    # A corrupt file: the reader's one-line error, prefixed with the key path.
    (data_dir / "junk.npy").write_bytes(b"not a numpy file")
    with pytest.raises(SceneError, match=r"scene\.toml: volumes\.ct: .*junk\.npy: not a readable NumPy file"):
        load(BASE.replace("ct.npy", "junk.npy") + OBJ, data_dir)


def test_errors_are_not_prefixed_twice(data_dir):
    with pytest.raises(SceneError) as e:
        load(BASE + OBJ + "transform = { rotate = 'x' }", data_dir)
    assert str(e.value).count("scene.toml") == 1


def test_dataset_sources_are_lazy_and_report_missing_modules(data_dir, monkeypatch):
    text = BASE + OBJ + "[volumes.d]\ndataset = 'chest_ct'\n[meshes.m]\nphantom = 'torso'\n"
    # Not referenced: never imported.
    f = load(text, data_dir)
    assert len(f.scene.leaves()) == 1
    # Referenced, with the provider stubbed.
    import sys
    import types

    fake = types.ModuleType("glvol.phantoms")
    made = []

    def phantom_mesh(name):
        made.append(name)
        return Mesh.sphere(2.0, name=name)

    fake.phantom_mesh = phantom_mesh
    def phantom_volume(name):  # like glvol.phantoms: a KeyError that lists the names
        raise KeyError(f"no phantom volume named {name!r}; known: a, b")

    fake.phantom_volume = phantom_volume
    monkeypatch.setitem(sys.modules, "glvol.phantoms", fake)
    f = load(text + "[objects.p]\nmaterial = 'm'\nboundary = 'm'\n[objects.q]\nmaterial = 'm'\nboundary = 'm'\n", data_dir)
    leaves = {l.name: l for l in f.scene.leaves()}
    assert made == ["torso"] and leaves["p"].boundary is leaves["q"].boundary
    with pytest.raises(SceneError, match=r"scene\.toml: volumes\.p\.phantom: glvol\.phantoms\.phantom_volume\('nope'\) "
                                         r"failed: no phantom volume named 'nope'; known: a, b$"):
        load(BASE + "[volumes.p]\nphantom = 'nope'\n[objects.o]\nvolume = 'p'\ntransfer_function = 'bone'", data_dir)
    monkeypatch.setitem(sys.modules, "glvol.datasets", None)  # import fails
    with pytest.raises(SceneError, match=r"scene\.toml: volumes\.d\.dataset: glvol\.datasets is not available"):
        load(text + "[objects.o]\nvolume = 'd'\ntransfer_function = 'bone'", data_dir)


# ---- examples --------------------------------------------------------------------------


def _providers_needed(path) -> set:
    data = tomllib.loads(path.read_text())
    needed = set()
    for section in ("volumes", "meshes"):
        for spec in data.get(section, {}).values():
            if "dataset" in spec:
                needed.add("glvol.datasets")
            if "phantom" in spec:
                needed.add("glvol.phantoms")
    return needed


def test_examples_exist():
    names = {p.name for p in EXAMPLES}
    assert {"two_volumes.toml", "csg_cut.toml"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_loads(path):
    for module in sorted(_providers_needed(path)):
        try:
            importlib.import_module(module)
        except ImportError:
            pytest.skip(f"{path.name} needs {module}, which is not available")
    from glvol.datasets import DatasetMissing

    try:
        f = load_scene(path)
    except SceneError as exc:
        if isinstance(exc.__cause__, DatasetMissing):   # a real dataset this machine has not installed
            pytest.skip(str(exc))
        raise
    assert f.scene.items and f.scene.leaves()
    cam = f.camera or f.scene.default_camera()
    assert cam.width >= 1


def test_csg_cut_example_structure():
    f = load_scene(ROOT / "examples" / "csg_cut.toml")
    assert [i.name for i in f.scene.items] == ["ring", "cut"]
    cut = f.scene.items[1]
    assert cut.op == "difference" and [c.name for c in cut.children] == ["rounded_cube", "rods"]
    rods = cut.children[1].children
    assert len({id(r.boundary) for r in rods}) == 1  # one mesh, three objects
    assert len(f.scene.leaves()) == 6
    # rod_x: the cylinder's z axis turned onto x.
    assert np.allclose(transform_points(rods[0].world_from_object, [[0, 0, 1]]), [[1, 0, 0]])


def test_docstring_example_loads(tmp_path, monkeypatch):
    """The full example in the module docstring is a valid scene file."""
    import sys
    import types

    import glvol.scene.io as sio
    from glvol.scene import Volume

    doc = sio.__doc__
    block = doc.split("Full example\n------------\n::\n", 1)[1].split("\nSections\n", 1)[0]
    text = textwrap.dedent(block)
    (tmp_path / "data").mkdir()
    np.save(tmp_path / "data" / "chest.npy", np.zeros((8, 8, 8), np.int16))
    fake = types.ModuleType("glvol.phantoms")
    fake.phantom_volume = lambda name: Volume(np.zeros((4, 4, 4), np.uint8), name=name)
    monkeypatch.setitem(sys.modules, "glvol.phantoms", fake)
    f = load_scene_text(text, path=str(tmp_path / "doc.toml"))
    assert [i.name for i in f.scene.items] == ["bones", "cut_skin"]
    leaves = {l.name: l for l in f.scene.leaves()}
    assert leaves["bones"].volume is leaves["skin"].volume
    assert f.camera.width == 800 and f.render["mode"] == "composite"


def test_docstring_example_shows_every_render_key():
    """Every key the [render] reader accepts appears in the module docstring's example."""
    import glvol.scene.io as sio

    block = sio.__doc__.split("\n    [render]", 1)[1].split("\n    [[lights]]", 1)[0]
    missing = [k for k in sio.RENDER_KEYS if not re.search(rf"^\s*#?\s*{k} = ", block, flags=re.M)]
    assert missing == []


# ---- SceneFile.render_setup: what glvol render and glvol orbit render -----------------

SETUP_SCENE = '[render]\nwidth = 100\nheight = 50\nmode = "mip"\nstep_factor = 0.5\n' + MINIMAL_OBJECTS


def test_render_setup_takes_the_file_then_the_overrides(data_dir):
    f = load(SETUP_SCENE, data_dir)
    scene, camera, options = f.render_setup()
    assert scene is f.scene and (camera.width, camera.height) == (100, 50)
    assert np.allclose(camera.eye, f.resolved_camera().eye)  # no [camera]: the default one
    assert (options.mode, options.step_factor, options.max_fragments) == ("mip", 0.5, 64)
    # Each viewport side on its own over the file's; options over the file's [render].
    assert (f.render_setup(width=64).camera.width, f.render_setup(width=64).camera.height) == (64, 50)
    assert (f.render_setup(64, 32).camera.width, f.render_setup(64, 32).camera.height) == (64, 32)
    changed = f.render_setup(step_factor=2.0, lighting="l1").options
    assert (changed.mode, changed.step_factor, changed.lighting) == ("mip", 2.0, "l1")
    with pytest.raises(SceneError, match="unknown render options"):
        f.render_setup(steps=3)
    with pytest.raises(ValidationError, match=r"camera viewport width must lie in 1\.\.16384, got 0"):
        f.render_setup(width=0)


def test_render_setup_keeps_the_file_camera(data_dir):
    f = load("[camera]\neye = [0, 0, 10]\ntarget = [0, 0, 0]\nwidth = 40\nheight = 30\n" + MINIMAL_OBJECTS, data_dir)
    camera = f.render_setup(height=20).camera
    assert np.allclose(camera.eye, [0, 0, 10]) and (camera.width, camera.height) == (40, 20)


def _render_table_values(spec):
    """Values around the declared range or choices of a [render] option, valid and not."""
    if spec.choices is not None:
        return [*spec.choices, "nope", 1]
    if spec.kind is bool:
        return [True, False, 1, "yes"]
    values = ([] if spec.default is None else [spec.default]) + ["1", True]
    for bound in (spec.lo, spec.hi):
        if bound is not None:
            step = 1 if spec.kind is int else 1e-3
            values += [bound - step, bound, bound + step]
    return values + ([1.5] if spec.kind is int else [])


@pytest.mark.parametrize("name", [name for name, spec in OPTIONS.items() if spec.scene_file])
def test_render_table_accepts_what_render_options_accept(name, data_dir):
    for value in _render_table_values(OPTIONS[name]):
        try:
            RenderOptions(**{name: value})
            options_ok = True
        except ValidationError:
            options_ok = False
        toml_value = f'"{value}"' if isinstance(value, str) else str(value).lower()
        try:
            loaded = load(f"[render]\n{name} = {toml_value}\n" + MINIMAL_OBJECTS, data_dir)
            file_ok = True
        except SceneError:
            file_ok = False
        assert file_ok == options_ok, f"[render] {name} = {toml_value}: scene file {file_ok}, RenderOptions {options_ok}"
        if file_ok:
            assert loaded.render[name] == value
