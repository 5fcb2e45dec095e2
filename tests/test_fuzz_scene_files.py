"""Fuzzing the scene-file loader: generated TOML texts, valid and broken, load or fail in one line.

Three generators, each a claim (tests/fuzzing.py has the profiles and the checks):

* valid scene documents (volumes, meshes, transfer functions, materials, objects, csg trees,
  lights, camera, render options, names that need quoting) load, with the items they define;
* one mutation of a valid document (a value of another type or out of range, a key removed,
  an unknown key, a dangling reference, a cycle, a node used twice) loads or is refused in
  one line, and where the generator knows the mutation made the file invalid it is refused,
  naming the key path;
* the texts themselves cut, spliced and garbled (syntax errors, truncated files) load or are
  refused in one line.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzing import PROFILES, count, fuzz_settings, toml_text, toml_values, works_or_refuses
from glvol.errors import SceneError
from glvol.render.options import OPTIONS
from glvol.scene.io import _join, load_scene_text
from glvol.scene.mesh import CYLINDER_SECTIONS, SPHERE_SUBDIVISIONS, TORUS_SECTIONS

VOLUME_FILES = ("v0.npy", "v1.npy")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Small volumes and a mesh file that the generated scene files refer to."""
    import trimesh

    folder = tmp_path_factory.mktemp("fuzz_scene_files")
    rng = np.random.default_rng(0)
    np.save(folder / "v0.npy", rng.integers(-1000, 2000, size=(5, 4, 3)).astype(np.int16))
    np.save(folder / "v1.npy", rng.random((3, 3, 3), dtype=np.float32))
    trimesh.creation.icosphere(subdivisions=1, radius=2.0).export(folder / "ball.stl")
    return folder


def load(text, data_dir):
    return load_scene_text(text, path=str(data_dir / "fuzz.toml"))


# ---- valid documents ------------------------------------------------------------------------

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
positive = st.floats(min_value=0.05, max_value=50.0)
unit = st.floats(min_value=0.0, max_value=1.0)
vec3 = st.lists(finite, min_size=3, max_size=3)
rgb = st.lists(unit, min_size=3, max_size=3)
#: Names as a user might write them, quoted keys and non-ASCII included (never blank: refused).
names = st.one_of(st.from_regex(r"[a-z][a-z0-9_-]{0,6}", fullmatch=True),
                  st.text(st.characters(exclude_categories=("Cs", "Cc")), min_size=1, max_size=6)).filter(str.strip)


@st.composite
def unique_names(draw, n):
    out = draw(st.lists(names, min_size=n, max_size=n, unique=True))
    return out


def mesh_entry(draw):
    kind = draw(st.sampled_from(["sphere", "box", "torus", "cylinder", "path"]))
    if kind == "path":
        return {"path": "ball.stl"}
    t = {"primitive": kind}
    if kind == "sphere":
        t["radius"] = draw(positive)
        if draw(st.booleans()):
            t["center"] = draw(vec3)
        if draw(st.booleans()):
            t["subdivisions"] = draw(st.integers(SPHERE_SUBDIVISIONS[0], 2))  # small: the loader builds it
    elif kind == "box":
        lo = draw(vec3)
        t["lo"], t["hi"] = lo, [x + draw(positive) for x in lo]
    elif kind == "torus":
        t["major_radius"] = major = draw(positive)
        t["minor_radius"] = major * draw(st.floats(0.05, 0.9))
        if draw(st.booleans()):
            t["sections"] = draw(st.integers(TORUS_SECTIONS[0], 16))
    else:
        t["radius"], t["height"] = draw(positive), draw(positive)
        if draw(st.booleans()):
            t["sections"] = draw(st.integers(CYLINDER_SECTIONS[0], 16))
    return t


def tf_entry(draw):
    if draw(st.booleans()):
        t = {"preset": draw(st.sampled_from(["ct_bone", "ct_soft_tissue", "mr_brain", "mip_ramp"]))}
    else:
        values = sorted(draw(st.lists(finite, min_size=1, max_size=4, unique=True)))
        t = {"points": [[v] + draw(st.lists(unit, min_size=4, max_size=4)) for v in values]}
    if draw(st.booleans()):
        t["unit_distance"] = draw(positive)
    if draw(st.booleans()):
        t["relative"] = draw(st.booleans())
    return t


def material_entry(draw):
    t = {}
    if draw(st.booleans()):
        t["color"] = draw(rgb)
    if draw(st.booleans()):
        t["extinction"] = draw(st.floats(0.0, 1.0))
    if draw(st.booleans()):
        s = {}
        for key, values in (("color", rgb), ("opacity", unit), ("ambient", unit), ("diffuse", unit),
                            ("specular", unit), ("shininess", st.floats(1.0, 128.0))):
            if draw(st.booleans()):
                s[key] = draw(values)
        t["surface"] = s
    return t


def transform_entry(draw):
    if draw(st.booleans()):
        return {"translate": draw(vec3)}
    t = {}
    for key in ("translate", "rotate"):
        if draw(st.booleans()):
            t[key] = draw(vec3)
    if draw(st.booleans()):
        t["scale"] = draw(st.one_of(positive, st.lists(positive, min_size=3, max_size=3)))
    return t


def option_value(draw, spec):
    """A valid value of a render option, from its declaration."""
    if spec.choices is not None:
        return draw(st.sampled_from(spec.choices))
    if spec.kind is bool:
        return draw(st.booleans())
    lo = spec.lo if spec.lo is not None else -100
    hi = spec.hi if spec.hi is not None else lo + 100
    if spec.kind is int:
        return draw(st.integers(int(lo), int(min(hi, lo + 64))))
    x = draw(st.floats(lo, hi, exclude_min=spec.lo_open, exclude_max=spec.hi_open))
    return x


@st.composite
def scene_docs(draw):
    """A valid scene document (a dict that :func:`toml_text` writes) and its top-level item names."""
    n_vol, n_mesh, n_tf, n_mat = (draw(st.integers(0, 2)) for _ in range(4))
    if not (n_vol and n_tf) and not (n_mesh and n_mat):
        n_mesh, n_mat = max(n_mesh, 1), max(n_mat, 1)  # room for at least one object
    n_obj = draw(st.integers(1, 4))
    all_names = draw(unique_names(n_vol + n_mesh + n_tf + n_mat + n_obj + 3))
    take = iter(all_names)
    doc = {}
    if draw(st.booleans()):
        doc["name"] = draw(names)
    if draw(st.booleans()):
        doc["background"] = draw(rgb)
    volumes = {next(take): {"path": draw(st.sampled_from(VOLUME_FILES))} for _ in range(n_vol)}
    for t in volumes.values():
        if draw(st.booleans()):
            t["spacing"] = draw(st.one_of(positive, st.lists(positive, min_size=3, max_size=3)))
    meshes = {next(take): mesh_entry(draw) for _ in range(n_mesh)}
    tfs = {next(take): tf_entry(draw) for _ in range(n_tf)}
    materials = {next(take): material_entry(draw) for _ in range(n_mat)}
    objects = {}
    for _ in range(n_obj):
        volume_object = volumes and tfs and (not (meshes and materials) or draw(st.booleans()))
        if volume_object:
            o = {"volume": draw(st.sampled_from(sorted(volumes))), "transfer_function": draw(st.sampled_from(sorted(tfs)))}
            if meshes and draw(st.booleans()):
                o["boundary"] = draw(st.sampled_from(sorted(meshes)))
            if draw(st.booleans()):
                o["shading"] = draw(st.one_of(st.booleans(), st.fixed_dictionaries(
                    {}, optional={"ambient": unit, "diffuse": unit, "specular": unit, "shininess": st.floats(1, 64)})))
                if o["shading"] is not False and draw(st.booleans()):
                    o["emission_only"] = False
            elif draw(st.booleans()):
                o["emission_only"] = draw(st.booleans())
        else:
            o = {"material": draw(st.sampled_from(sorted(materials))), "boundary": draw(st.sampled_from(sorted(meshes)))}
        if draw(st.booleans()):
            o["transform"] = transform_entry(draw)
        objects[next(take)] = o
    # csg: repeatedly join some of the current top-level items under a new node
    top = list(objects)
    csg = {}
    for _ in range(draw(st.integers(0, 3))):
        if not top:
            break
        op = draw(st.sampled_from(["union", "intersection", "difference"]))
        need = 2 if op == "difference" else 1
        if len(top) < need:
            continue
        k = draw(st.integers(need, min(len(top), 3)))
        children = draw(st.permutations(top))[:k]
        node = next(take)
        csg[node] = {"op": op, "children": children}
        top = [t for t in top if t not in children] + [node]
    for key, section in (("volumes", volumes), ("meshes", meshes), ("transfer_functions", tfs),
                         ("materials", materials), ("objects", objects), ("csg", csg)):
        if section:
            doc[key] = section
    if draw(st.booleans()):
        doc["render_items"] = top = draw(st.permutations(top))[: draw(st.integers(1, len(top)))]
    if draw(st.booleans()):
        doc["lights"] = [draw(st.sampled_from([
            {"kind": "headlight"}, {"kind": "directional", "direction": [0.3, 1.0, -0.5], "intensity": 0.8},
            {"kind": "point", "position": [10.0, 20.0, 30.0], "color": [1.0, 0.5, 0.25]}])) for _ in range(draw(st.integers(0, 2)))]
    render = {}
    for name in draw(st.lists(st.sampled_from([n for n, s in OPTIONS.items() if s.scene_file]), max_size=4, unique=True)):
        render[name] = option_value(draw, OPTIONS[name])
    if draw(st.booleans()):
        render["width"], render["height"] = draw(st.integers(1, 64)), draw(st.integers(1, 64))
    if render:
        doc["render"] = render
    if draw(st.booleans()):
        target = draw(vec3)
        offset = [draw(st.floats(0.5, 100)) * draw(st.sampled_from([-1, 1])), draw(st.floats(-100, 100)), draw(finite)]
        doc["camera"] = {"eye": [t + o for t, o in zip(target, offset)], "target": target, "up": [0.0, 0.0, 1.0]}
        if draw(st.booleans()):
            doc["camera"]["fov_y"] = draw(st.floats(1.0, 170.0))
        if "width" in render and draw(st.booleans()):
            doc["camera"]["width"] = render["width"]
    return doc, top


@pytest.mark.parametrize("profile", PROFILES)
def test_every_generated_valid_scene_file_loads_with_its_items(profile, data_dir):
    @fuzz_settings(profile, short=40, long=3000)
    @given(scene_docs())
    def check(case):
        doc, top = case
        scene_file, error = works_or_refuses(load, toml_text(doc), data_dir)
        assert error is None, f"a valid scene file was refused: {error}\n{toml_text(doc)}"
        assert [item.name for item in scene_file.scene.items] == top
        count("valid scene files", "loaded")

    check()


# ---- one mutation of a valid document -------------------------------------------------------


def _vector(n, lo=-math.inf, hi=math.inf, scalar_ok=False, nonzero=False):
    def valid(v):
        if scalar_ok and _number(lo, hi)(v):
            return not (nonzero and v == 0)
        return (isinstance(v, list) and len(v) == n and all(_number(lo, hi)(x) for x in v)
                and not (nonzero and any(x == 0 for x in v)))
    return valid


def _number(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, integer=False):
    def valid(v):
        if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)):
            return False
        if not integer and not (abs(v) <= 1.7976931348623157e308):  # NaN, Inf and integers beyond float64
            return False
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    return valid


def _boolean(v):
    return isinstance(v, bool)


def _option(spec):
    def valid(v):
        if spec.choices is not None:
            return isinstance(v, str) and v in spec.choices
        if spec.kind is bool:
            return isinstance(v, bool)
        return _number(spec.lo if spec.lo is not None else -math.inf, spec.hi if spec.hi is not None else math.inf,
                       spec.lo_open, spec.hi_open, integer=spec.kind is int)(v)
    return valid


#: What the scene-file format documents each typed key to accept (glvol/scene/io.py docstring),
#: by key path ("*" a name, "#" an array index). A mutated value that fails its rule must be
#: refused; the loader is a separate implementation of the same rules.
RULES = {
    ("background",): _vector(3, 0.0, 1.0),
    ("camera", "eye"): _vector(3), ("camera", "target"): _vector(3), ("camera", "up"): _vector(3),
    ("camera", "fov_y"): _number(0.0, 180.0, True, True),
    ("camera", "width"): _number(1, 16384, integer=True), ("camera", "height"): _number(1, 16384, integer=True),
    ("render", "width"): _number(1, 16384, integer=True), ("render", "height"): _number(1, 16384, integer=True),
    **{("render", name): _option(spec) for name, spec in OPTIONS.items() if spec.scene_file},
    ("lights", "#", "intensity"): _number(0.0), ("lights", "#", "color"): _vector(3, 0.0),
    ("lights", "#", "position"): _vector(3),
    ("volumes", "*", "spacing"): _vector(3, 0.0, scalar_ok=True, nonzero=True),
    ("meshes", "*", "radius"): _number(0.0, lo_open=True), ("meshes", "*", "height"): _number(0.0, lo_open=True),
    ("meshes", "*", "major_radius"): _number(0.0, lo_open=True),
    ("meshes", "*", "minor_radius"): _number(0.0, lo_open=True),
    ("meshes", "*", "center"): _vector(3), ("meshes", "*", "lo"): _vector(3), ("meshes", "*", "hi"): _vector(3),
    ("meshes", "*", "subdivisions"): _number(*SPHERE_SUBDIVISIONS, integer=True),
    ("meshes", "*", "repair"): _boolean,
    ("transfer_functions", "*", "unit_distance"): _number(0.0, lo_open=True),
    ("transfer_functions", "*", "relative"): _boolean,
    ("materials", "*", "color"): _vector(3, 0.0, 1.0), ("materials", "*", "extinction"): _number(0.0),
    ("materials", "*", "surface", "color"): _vector(3, 0.0, 1.0),
    ("materials", "*", "surface", "opacity"): _number(0.0, 1.0),
    **{("materials", "*", "surface", k): _number(0.0) for k in ("ambient", "diffuse", "specular")},
    ("materials", "*", "surface", "shininess"): _number(1.0),
    ("objects", "*", "emission_only"): _boolean,
    ("objects", "*", "transform", "translate"): _vector(3), ("objects", "*", "transform", "rotate"): _vector(3),
    ("objects", "*", "transform", "scale"): _vector(3, scalar_ok=True, nonzero=True),
    ("csg", "*", "op"): lambda v: v in ("union", "intersection", "difference"),
}


def rule_for(path, table):
    """The rule of the key at ``path`` (None: no simple rule), with the primitive's own ranges."""
    if path[0] == "meshes" and path[-1] == "sections":
        lo, hi = TORUS_SECTIONS if table.get("primitive") == "torus" else CYLINDER_SECTIONS
        return _number(lo, hi, integer=True)
    pattern = tuple("#" if isinstance(p, int) else p for p in path)
    for key, rule in RULES.items():
        if len(key) == len(pattern) and all(k == p or (k == "*" and isinstance(p, str)) for k, p in zip(key, pattern)):
            return rule
    return None


def key_paths(doc, path=()):
    """Every (path, parent, key) in ``doc``: keys of tables and indices of arrays of tables."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        yield path + (k,), doc, k
        if isinstance(v, dict) or (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            yield from key_paths(v, path + (k,))


def at(path) -> str:
    """A key path as the loader's messages spell it (``meshes.ball.radius``, ``lights[1].color``)."""
    where = ""
    for p in path:
        where = _join(where, p)
    return where


@st.composite
def mutated_docs(draw):
    """A valid document with one mutation; returns (doc, must_refuse_at or None, what was done)."""
    doc, top = draw(scene_docs())
    doc = copy.deepcopy(doc)
    paths = [p for p in key_paths(doc)]
    kind = draw(st.sampled_from(["value", "value", "value", "drop", "unknown", "dangling", "cycle", "reuse"]))
    if kind == "value":
        path, parent, key = draw(st.sampled_from(paths))
        new = draw(toml_values)
        rule = rule_for(path, parent) if isinstance(parent, dict) else None
        parent[key] = new
        refuse = at(path) if rule is not None and not rule(new) else None
        return doc, refuse, f"{at(path)} = {new!r}"
    if kind == "drop":
        path, parent, key = draw(st.sampled_from(paths))
        del parent[key]
        return doc, None, f"drop {at(path)}"
    if kind == "unknown":
        tables = [(p, parent[k]) for p, parent, k in paths if isinstance(parent[k], dict)] + [((), doc)]
        path, table = draw(st.sampled_from(tables))
        # Not a table: in a section ([materials]) a table would be a new entry, and {} a valid material.
        table["zz_unknown"] = draw(toml_values.filter(lambda v: not isinstance(v, dict)))
        return doc, at(path + ("zz_unknown",)), f"unknown key at {at(path)}"
    refs = [(p, parent) for p, parent, k in paths if k in ("volume", "transfer_function", "material", "boundary")
            and isinstance(parent, dict)]
    if kind == "dangling" and refs:
        path, parent = draw(st.sampled_from(refs))
        parent[path[-1]] = "zz_missing"
        return doc, at(path), f"dangling {at(path)}"
    csg = doc.get("csg", {})
    if kind == "cycle" and csg:
        # The first node's children gain the node above it (or itself): a cycle.
        node = next(iter(csg))
        parents = [n for n, t in csg.items() if node in t["children"]]
        csg[node]["children"] = csg[node]["children"] + [parents[0] if parents else node]
        return doc, "csg.", f"cycle through {node!r}"
    if kind == "reuse" and csg and doc.get("objects"):
        node = draw(st.sampled_from(sorted(csg)))
        used = [c for t in csg.values() for c in t["children"]]
        child = draw(st.sampled_from(sorted(doc["objects"])))
        if child in used or child in csg[node]["children"]:
            csg[node]["children"] = csg[node]["children"] + [child]
            return doc, "csg.", f"{child!r} used twice"
    return doc, None, "no mutation"


@pytest.mark.parametrize("profile", PROFILES)
def test_every_mutated_scene_file_loads_or_fails_with_one_line_and_invalid_values_are_refused(profile, data_dir):
    @fuzz_settings(profile, short=80, long=5000)
    @given(mutated_docs())
    def check(case):
        doc, refuse_at, what = case
        text = toml_text(doc)
        scene_file, error = works_or_refuses(load, text, data_dir)
        if refuse_at is not None:
            assert error is not None, f"silently accepted: {what}\n{text}"
            assert isinstance(error, SceneError)
            assert f": {refuse_at}" in str(error), f"refused without naming {refuse_at!r}: {error}"
        count("mutated scene files", "loaded" if error is None else "refused")

    check()


# ---- garbled texts --------------------------------------------------------------------------


@st.composite
def garbled_texts(draw):
    """A valid scene text cut, spliced or garbled at character or line level, or arbitrary text."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=200))
    text = toml_text(draw(scene_docs())[0])
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cut", "insert", "replace", "dup-line", "drop-line", "swap-lines"]))
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 20)))
        lines = text.splitlines(keepends=True)
        k = draw(st.integers(0, max(len(lines) - 1, 0)))
        if op == "cut":
            text = text[:i]
        elif op == "insert":
            text = text[:i] + draw(st.text(st.sampled_from('[]{}=".,#\n \\\'-+0123456789aeinfrtu'), max_size=6)) + text[i:]
        elif op == "replace":
            text = text[:i] + draw(st.text(max_size=4)) + text[j:]
        elif lines and op == "dup-line":
            text = "".join(lines[:k + 1] + lines[k:])
        elif lines and op == "drop-line":
            text = "".join(lines[:k] + lines[k + 1:])
        elif len(lines) > 1:
            m = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[m] = lines[m], lines[k]
            text = "".join(lines)
    return text


@pytest.mark.parametrize("profile", PROFILES)
def test_every_garbled_scene_text_loads_or_fails_with_one_line(profile, data_dir):
    @fuzz_settings(profile, short=80, long=3000)
    @given(garbled_texts())
    def check(text):
        _, error = works_or_refuses(load, text, data_dir)
        count("garbled scene texts", "loaded" if error is None else "refused")

    check()
