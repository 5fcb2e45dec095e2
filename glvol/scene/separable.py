"""Separable groups: volume leaves classified together per sample (thesis 8.1, Fig. 8.3).

A :class:`SeparableGroup` names two or more volume leaves of a scene (registered volumes, one 1D
TF each: the leaves' own transfer functions) and the rule that combines them at each sample, the
rule of :class:`glvol.tf.SeparableTF`:

* ``op = "or"``: the renderer's own blend of intersecting volumes (extinctions add, colours mix by
  extinction; thesis 3.2.3). An OR group changes nothing in the image; it records the intent.
* ``op = "and"``: at a sample where every leaf of the group is active, the leaves' TF colours
  c_i and opacities α_i (per the common unit distance) pass the colour test when every α_i > 0
  and ``max(max_i c_i - min_i c_i (per channel, the largest), 1 - min α / max α) <= similarity``;
  a passing sample contributes once, with opacity min α_i and the extinction-weighted colour; a
  failing sample, or one where a leaf of the group is not active, gets nothing from the group's
  leaves. The test compares TF colours; a shaded leaf's sample colour (its TF colour, Phong-shaded)
  is what the weighted mean mixes, so without shading the colour is SeparableTF's.
  :meth:`glvol.tf.SeparableTF.evaluate` is the float64 definition; the ray kernel's
  specialization (``HAS_SEPARABLE``, glsl/lib/separable_tf.glsl) and the reference renderer
  implement it.

What a group needs (checked by :func:`check_groups`, called by :class:`~glvol.scene.Scene`):
its leaves are distinct volume leaves of the scene, each in one group at most, with one common
unit distance (their TFs' ``unit_distance``, or the
leaves' smallest voxel edge where that is None: α = 1 - exp(-σ unit) must mean one thing for
all). The leaves may lie on different grids: each is sampled at the same world point.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation
from ..errors import SceneError

OPS = ("and", "or")
#: AND's default tolerance, the one of glvol.tf.SeparableTF (a quarter of the colour scale and of the larger opacity).
SIMILARITY = 0.25
#: Relative difference up to which two leaves' unit distances count as one.
UNIT_TOLERANCE = 1e-9


@dataclass(eq=False)
class SeparableGroup:
    """Volume leaves combined per sample by AND or OR (module docstring).

    Parameters
    ----------
    leaves : sequence of Leaf or str
        Two or more volume leaves of the scene, as objects or by their (unique) names.
    op : {"and", "or"}
    similarity : float in [0, 1]
        AND's tolerance; unused by OR.
    name : str
    """

    leaves: list
    op: str = "and"
    similarity: float = SIMILARITY
    name: str = "separable"

    def __post_init__(self):
        from .scene import Leaf

        self.name = validation.name(self.name, "separable group name")
        what = f"separable group {self.name!r}"
        if isinstance(self.leaves, (str, bytes, Leaf)) or not hasattr(self.leaves, "__iter__"):
            raise SceneError(f"{what}: leaves must be a list of leaves or leaf names, got {validation.shown(self.leaves)}")
        self.leaves = list(self.leaves)
        for x in self.leaves:
            if not isinstance(x, (Leaf, str)):
                raise SceneError(f"{what}: leaves must be Leaf objects or leaf names, got {type(x).__name__}")
        if len(self.leaves) < 2:
            raise SceneError(f"{what}: needs two or more volume leaves, got {len(self.leaves)}")
        self.op = validation.choice(self.op, f"{what}: op", OPS)
        self.similarity = validation.number(self.similarity, f"{what}: similarity", lo=0.0, hi=1.0)


def _unit(leaf) -> float:
    tf = leaf.transfer_function
    return float(tf.unit_distance) if tf.unit_distance is not None else leaf.world_step()


def check_groups(groups, leaves, scene_name: str = "scene") -> list:
    """The groups with their leaves resolved to Leaf objects of ``leaves`` (the scene's), checked.

    Raises :class:`SceneError` naming the group and the fix: a name no leaf has or several
    leaves share, a leaf not in the scene, a material leaf, a leaf twice, a leaf in two groups,
    unit distances that differ.
    """
    groups = validation.items(groups, f"scene {scene_name!r}: separable", SeparableGroup,
                              "pass a list: separable=[SeparableGroup([leaf_a, leaf_b], 'and')]")
    by_name = {}
    for leaf in leaves:
        by_name.setdefault(leaf.name, []).append(leaf)
    in_scene = {id(l) for l in leaves}
    owner = {}
    for g in groups:
        what = f"separable group {g.name!r}"
        resolved = []
        for x in g.leaves:
            if isinstance(x, str):
                found = by_name.get(x, [])
                if not found:
                    raise SceneError(f"{what}: no leaf named {x!r} in scene {scene_name!r}; leaves: "
                                     f"{', '.join(sorted(by_name)) or 'none'}")
                if len(found) > 1:
                    raise SceneError(f"{what}: {len(found)} leaves are named {x!r}; give the Leaf objects, or unique names")
                x = found[0]
            elif id(x) not in in_scene:
                raise SceneError(f"{what}: leaf {x.name!r} is not in scene {scene_name!r}; add it first")
            if not x.is_volume:
                raise SceneError(f"{what}: leaf {x.name!r} is a material leaf; a separable group combines volume leaves")
            if any(x is r for r in resolved):
                raise SceneError(f"{what}: leaf {x.name!r} is listed twice")
            if id(x) in owner:
                raise SceneError(f"{what}: leaf {x.name!r} is already in separable group {owner[id(x)]!r}; "
                                 "a leaf belongs to one group at most")
            resolved.append(x)
        units = [_unit(l) for l in resolved]
        if max(units) - min(units) > UNIT_TOLERANCE * max(units):
            listed = ", ".join(f"{l.name!r}: {u:.6g} mm" for l, u in zip(resolved, units))
            raise SceneError(f"{what}: the leaves' unit distances differ ({listed}); opacities compare per one "
                             "unit distance: give their transfer functions the same unit_distance")
        for l in resolved:
            owner[id(l)] = g.name
        g.leaves = resolved
    return groups


def group_index(groups, order) -> np.ndarray:
    """Per GPU leaf of ``order``: the index of its AND group, or -1 (OR groups need no kernel code)."""
    index = np.full(len(order), -1, np.int64)
    position = {id(l): i for i, l in enumerate(order)}
    for k, g in enumerate(and_groups(groups)):
        for leaf in g.leaves:
            index[position[id(leaf)]] = k
    return index


def refuse_mip(groups, mode: str) -> None:
    """MIP takes the largest value of any volume and classifies nothing to combine: a scene with an
    AND group is refused in MIP mode (SceneError), by every renderer."""
    groups = and_groups(groups)
    if groups and mode == "mip":
        raise SceneError(f"separable AND group {groups[0].name!r}: MIP mode takes the largest value and combines no "
                         "classification; render in composite mode or drop the group")


def and_groups(groups) -> list:
    """The AND groups, in order: the groups the ray kernel combines (``NUM_SEPARABLE_GROUPS``)."""
    return [g for g in groups if g.op == "and"]
