"""Deep and large CSG trees: every walk is iterative and linear, and the depth limit is one error.

glvol walks CSG trees in five places (Scene.leaves and its checks, the scene-file graph check and
build, the GPU records' post-order, the reference's CSG evaluation). Each was recursive or worse:
a chain of ~600 nested unions raised RecursionError and 3000 levels hung in the scene-file cycle
check (cubic in the depth). Now a tree nests at most ``MAX_CSG_DEPTH`` levels (glvol/scene/scene.py
says why), deeper ones are refused with one SceneError that names the fix, and trees at the limit
or with tens of thousands of nodes build, load and evaluate in a fraction of a second.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from glvol.errors import SceneError
from glvol.reference import render_reference
from glvol.reference.csg import CSGTables
from glvol.render.records import csg_layout
from glvol.scene import Camera, CSGNode, Leaf, Material, Mesh, Scene, Union
from glvol.scene.io import load_scene_text
from glvol.scene.scene import MAX_CSG_DEPTH

#: Wall-clock bound of a deep or large tree's walk. The walks take milliseconds; the bound only
#: has to tell linear from what was there (minutes for 3000 levels) on a loaded, shared machine.
FAST_S = 10.0

BOX = Mesh.box((0, 0, 0), (1, 1, 1), name="box")


def leaf(name="o"):
    return Leaf(material=Material((1.0, 0.5, 0.2), 0.5), boundary=BOX, name=name)


def chain(depth, ops=("union", "intersection")):
    """``depth`` single-child CSG nodes over one leaf, alternating ``ops``: the leaf lies ``depth`` deep."""
    node = leaf()
    for i in range(depth):
        node = CSGNode(ops[i % len(ops)], [node], name=f"u{i}")
    return node


def chain_text(depth, tops=1):
    """A scene file with ``tops`` chains of ``depth`` nested unions, each over its own object."""
    parts = ["[meshes.m]\nprimitive = 'box'\nlo = [0, 0, 0]\nhi = [1, 1, 1]\n[materials.g]\nextinction = 0.5\n"]
    for k in range(tops):
        parts.append(f"[objects.o{k}]\nmaterial = 'g'\nboundary = 'm'\n")
        for i in range(depth):
            child = f"o{k}" if i == 0 else f"c{k}_{i - 1}"
            parts.append(f"[csg.c{k}_{i}]\nop = 'union'\nchildren = ['{child}']\n")
    return "".join(parts)


def refused_fast(make):
    start = time.perf_counter()
    with pytest.raises(SceneError) as info:
        make()
    elapsed = time.perf_counter() - start
    msg = str(info.value)
    assert "\n" not in msg and f"at most {MAX_CSG_DEPTH}" in msg and "flatten" in msg, msg
    assert elapsed < FAST_S, f"{elapsed:.1f} s to refuse"
    return msg


@pytest.mark.parametrize("depth", [600, 3000])
def test_a_csg_chain_deeper_than_the_limit_is_one_scene_error_in_the_python_api(depth):
    msg = refused_fast(lambda: Scene([chain(depth)]))
    assert f"lies {MAX_CSG_DEPTH + 1} CSG levels deep" in msg


@pytest.mark.parametrize("depth", [600, 3000])
def test_a_csg_chain_deeper_than_the_limit_is_one_scene_error_in_a_scene_file(depth):
    msg = refused_fast(lambda: load_scene_text(chain_text(depth), path="deep.toml"))
    # Named at the first node that is too deep, counted from the top (c0_{depth-1} is level 1).
    assert msg.startswith(f"deep.toml: csg.c0_{depth - 1 - MAX_CSG_DEPTH}: lies {MAX_CSG_DEPTH + 1} CSG levels deep")


def test_a_chain_at_the_depth_limit_builds_loads_and_renders_like_the_reference(glctx):
    import glvol

    scene = Scene([chain(MAX_CSG_DEPTH)])
    assert len(scene.leaves()) == 1
    assert [i.name for i in load_scene_text(chain_text(MAX_CSG_DEPTH)).scene.items] == [f"c0_{MAX_CSG_DEPTH - 1}"]
    camera = Camera(eye=(0.5, 0.5, 5.0), target=(0.5, 0.5, 0.5), width=8, height=8)
    reference = render_reference(scene, camera)
    renderer = glvol.FragmentListRenderer(scene)
    try:
        image = renderer.render(camera).image
    finally:
        renderer.release()
    assert reference[..., 3].max() > 0.3  # the box is drawn: the chain of unions and intersections of one leaf is it
    # The material box through float32 on the GPU against float64: a few ulps of the alpha.
    np.testing.assert_allclose(image, reference, atol=1e-5)


def test_csg_records_are_post_order_with_parents_at_any_depth():
    scene = Scene([chain(MAX_CSG_DEPTH)])
    layout = csg_layout(scene, {id(scene.leaves()[0]): 0})
    nodes = layout.nodes
    assert len(nodes) == MAX_CSG_DEPTH
    # Post-order of a chain: the innermost node first; each node's parent is the next one, the root's -1.
    np.testing.assert_array_equal(nodes["parent"], [*range(1, MAX_CSG_DEPTH), -1])
    np.testing.assert_array_equal(layout.children, [0, *(-1 - np.arange(MAX_CSG_DEPTH - 1))])


def comb(teeth=200, depth=100):
    """A union of ``teeth`` chains ``depth`` deep: 20,000 CSG nodes under the depth limit."""
    return Union(*[chain(depth, ops=("union",)) for _ in range(teeth)], name="comb")


def test_a_tree_of_twenty_thousand_nodes_is_walked_in_linear_time():
    start = time.perf_counter()
    scene = Scene([comb()])
    leaves = scene.leaves()
    layout = csg_layout(scene, {id(l): i for i, l in enumerate(leaves)})
    tables = CSGTables(scene.items, leaves)
    inside = np.eye(len(leaves), dtype=bool)  # gap k inside leaf k only
    active, item_value = tables.evaluate(inside)
    elapsed = time.perf_counter() - start
    assert len(layout.nodes) == 200 * 100 + 1
    np.testing.assert_array_equal(active, inside)  # unions all the way up: each leaf active where inside
    assert item_value.all()
    assert elapsed < FAST_S, f"{elapsed:.1f} s"


def test_a_scene_file_of_ten_thousand_csg_nodes_loads_in_linear_time():
    text = chain_text(depth=100, tops=100)
    start = time.perf_counter()
    scene_file = load_scene_text(text)
    elapsed = time.perf_counter() - start
    assert len(scene_file.scene.items) == 100
    assert elapsed < FAST_S, f"{elapsed:.1f} s (the graph check was quadratic in the depth per node)"


def test_a_csg_node_that_contains_itself_is_refused_not_recursed_into():
    a = Union(leaf("a"), name="loop")
    a.children.append(a)  # children lists stay mutable
    with pytest.raises(SceneError, match="csg node 'loop' appears twice in scene 'scene' \\(or contains itself\\)"):
        Scene([a])
    scene = Scene([Union(leaf("b"), name="later")])
    scene.items[0].children.append(scene.items[0])  # after the scene was made: every walk checks again
    with pytest.raises(SceneError, match="contains itself"):
        scene.leaves()


def test_a_csg_node_used_twice_is_refused():
    shared = Union(leaf("s"), name="shared")
    with pytest.raises(SceneError, match="appears twice"):
        Scene([shared, Union(shared, name="other")])
