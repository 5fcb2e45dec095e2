"""Inside state, fragment groups and CSG evaluation (docs/rendering-model.md; thesis 3.2.3, Fig. 3.5).

The fragments of a ray, grouped by the group epsilon (anchored at each group's first
fragment, :func:`group_starts`), split it into *gaps*: gap 0 is
``[0, first group)``, gap j is between group j-1 and group j, and the last gap runs to
infinity. Every gap has one inside state per leaf, from which the CSG tree gives the
active leaves and the values of the top-level items.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene.scene import Leaf
from .intersect import RayFragments, group_epsilon


@dataclass
class Gaps:
    """Per-ray gaps between fragment groups, flat over all rays.

    Attributes
    ----------
    ray : (NG,) int64
        Ray of each gap; the gaps of ray r are ``offsets[r]:offsets[r + 1]`` in t order.
    t0, t1 : (NG,) float64, mm
        Gap start (end of the previous group, or 0) and end (start of the next group,
        or inf for the last gap of a ray).
    inside : (NG, n_leaves) bool
        counter_L > 0 on the gap.
    active : (NG, n_leaves) bool
        Inside and every CSG ancestor true.
    item_value : (NG, n_items) bool
        Value of each top-level item (leaf: inside; node: its CSG value).
    offsets : (N + 1,) int64
    frag_group : (F,) int64
        Global group index of each fragment; fragment f lies between gaps
        ``offsets[ray] + local_group`` and the one after (see ``gap_before``).
    gap_before : (F,) int64
        Gap just before the fragment's group (the gap just after is ``gap_before + 1``).
    """

    ray: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    inside: np.ndarray
    active: np.ndarray
    item_value: np.ndarray
    offsets: np.ndarray
    frag_group: np.ndarray
    gap_before: np.ndarray


class CSGTables:
    """The scene's tree flattened for evaluation on boolean (gaps x leaves) arrays.

    Parameters
    ----------
    items : list of Leaf | CSGNode
        ``scene.items``.
    leaves : list of Leaf
        ``scene.leaves()`` (depth first in item order), defines the leaf indices.
    """

    def __init__(self, items, leaves):
        self.items = list(items)
        self.index = {id(l): i for i, l in enumerate(leaves)}
        self.item_of_leaf = np.zeros(len(leaves), np.int64)
        #: Every CSG node, children before parents (post-order): :meth:`evaluate` runs over this
        #: list instead of recursing, so a tree of any depth costs one pass (as glsl/lib/csg.glsl).
        self.postorder = []
        for k, item in enumerate(self.items):
            stack = [(item, False)]
            while stack:
                node, expanded = stack.pop()
                if isinstance(node, Leaf):
                    self.item_of_leaf[self.index[id(node)]] = k
                elif expanded:
                    self.postorder.append(node)
                else:
                    stack.append((node, True))
                    stack.extend((c, False) for c in reversed(node.children))

    def evaluate(self, inside: np.ndarray):
        """Active leaves and top-level item values.

        Parameters
        ----------
        inside : (S, n_leaves) bool

        Returns
        -------
        active : (S, n_leaves) bool
        item_value : (S, n_items) bool
        """
        node_value = {}

        def value(node):
            return inside[:, self.index[id(node)]] if isinstance(node, Leaf) else node_value[id(node)]

        for node in self.postorder:  # children first: their values are known
            vals = [value(c) for c in node.children]
            if node.op == "union":
                node_value[id(node)] = np.logical_or.reduce(vals)
            elif node.op == "intersection":
                node_value[id(node)] = np.logical_and.reduce(vals)
            else:  # difference: first and none of the others
                node_value[id(node)] = vals[0] & ~np.logical_or.reduce(vals[1:])

        active = np.zeros_like(inside)
        all_true = np.ones(len(inside), bool)
        ancestors_true = {}  # id(node) -> every CSG node above it holds
        for it in self.items:
            if isinstance(it, Leaf):
                i = self.index[id(it)]
                active[:, i] = inside[:, i]
            else:
                ancestors_true[id(it)] = all_true
        for node in reversed(self.postorder):  # parents first: a node is active where it and its ancestors hold
            ok = ancestors_true.pop(id(node)) & node_value[id(node)]
            for c in node.children:
                if isinstance(c, Leaf):
                    i = self.index[id(c)]
                    active[:, i] = inside[:, i] & ok
                else:
                    ancestors_true[id(c)] = ok
        item_value = np.stack([value(it) for it in self.items], axis=1) if self.items else np.zeros((len(inside), 0), bool)
        return active, item_value


def group_starts(frags: RayFragments) -> np.ndarray:
    """(F,) bool: the fragments that open a group.

    A group is its first fragment and every later fragment of the ray within the group epsilon
    of that first one, ``t - t_first <= group_epsilon(t_first)``: anchored at the first fragment
    as in the GPU walks (``glsl/lib/fragment_record.glsl``), not chained from fragment to
    fragment, so a group spans at most one epsilon (docs/rendering-model.md).
    """
    ray, t = frags.ray, frags.t
    F = len(t)
    new_group = np.ones(F, bool)
    if F < 2:
        return new_group
    # Where no fragment lies within the epsilon of its predecessor, every fragment opens a group
    # under either rule; only rays with such a pair need the walk along the ray.
    joined = (ray[1:] == ray[:-1]) & (t[1:] - t[:-1] <= group_epsilon(t[:-1]))
    rays = np.unique(ray[1:][joined])
    if len(rays) == 0:
        return new_group
    counts = frags.counts[rays]
    order = np.argsort(-counts, kind="stable")
    rays, counts = rays[order], counts[order]
    first = frags.offsets[rays]
    anchor = t[first].copy()
    for k in range(1, int(counts[0])):
        m = int(np.searchsorted(-counts, -k, side="left"))  # the first m rays have a fragment k
        f = first[:m] + k
        opens = t[f] - anchor[:m] > group_epsilon(anchor[:m])
        new_group[f] = opens
        anchor[:m] = np.where(opens, t[f], anchor[:m])
    return new_group


def build_gaps(frags: RayFragments, n_leaves: int, tables: CSGTables) -> Gaps:
    """Group the fragments of every ray and compute the inside/active state of every gap.

    Inside state at t = 0: counter_L = #back - #front fragments of L on the whole ray
    (closed meshes: the ray ends outside everything); crossing a front fragment adds 1,
    a back fragment subtracts 1; inside_L = counter_L > 0.
    """
    n_rays = frags.n_rays
    F = len(frags.t)
    ray, t = frags.ray, frags.t
    new_group = group_starts(frags)
    frag_group = np.cumsum(new_group) - 1
    G = int(new_group.sum())
    group_ray = ray[new_group]
    group_t_start = t[new_group]
    group_t_end = np.full(G, -np.inf)
    np.maximum.at(group_t_end, frag_group, t)

    delta = np.zeros((G, n_leaves), np.int64)
    np.add.at(delta, (frag_group, frags.leaf), np.where(frags.is_back, -1, 1))
    groups_per_ray = np.bincount(group_ray, minlength=n_rays)
    group_off = np.zeros(n_rays + 1, np.int64)
    group_off[1:] = np.cumsum(groups_per_ray)
    # Integer cumulative sums are exact, so "global cumsum minus the ray's start" is safe.
    # cum[g] sums the groups before g (row 0 is zero), so rays without any group (and a
    # frame in which no ray hits anything) need no special case.
    cum = np.zeros((G + 1, n_leaves), np.int64)
    cum[1:] = np.cumsum(delta, axis=0)
    cum_before_ray = cum[group_off[:-1]]
    ray_total = cum[group_off[1:]] - cum_before_ray
    counter0 = -ray_total  # #back - #front

    gaps_per_ray = groups_per_ray + 1
    gap_off = np.zeros(n_rays + 1, np.int64)
    gap_off[1:] = np.cumsum(gaps_per_ray)
    NG = int(gap_off[-1])
    gap_ray = np.repeat(np.arange(n_rays), gaps_per_ray)
    j = np.arange(NG) - gap_off[gap_ray]  # local gap index
    prev_group = group_off[gap_ray] + j - 1  # valid where j > 0
    next_group = group_off[gap_ray] + j  # valid where j < groups_per_ray
    has_prev_g = j > 0
    has_next_g = j < groups_per_ray[gap_ray]
    t0 = np.zeros(NG)
    t0[has_prev_g] = group_t_end[prev_group[has_prev_g]]
    t1 = np.full(NG, np.inf)
    t1[has_next_g] = group_t_start[next_group[has_next_g]]
    counter = counter0[gap_ray].copy()
    counter[has_prev_g] += cum[prev_group[has_prev_g] + 1] - cum_before_ray[gap_ray[has_prev_g]]
    inside = counter > 0
    active, item_value = tables.evaluate(inside)
    gap_before = gap_off[ray] + (frag_group - group_off[ray]) if F else np.zeros(0, np.int64)
    return Gaps(ray=gap_ray, t0=t0, t1=t1, inside=inside, active=active, item_value=item_value,
                offsets=gap_off, frag_group=frag_group, gap_before=gap_before)
