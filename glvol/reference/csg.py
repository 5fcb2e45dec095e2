"""Inside state, fragment groups and CSG evaluation (docs/rendering-model.md; thesis 3.2.3, Fig. 3.5).

The fragments of a ray, grouped by the group epsilon, split it into *gaps*: gap 0 is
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

        def mark(node, item):
            if isinstance(node, Leaf):
                self.item_of_leaf[self.index[id(node)]] = item
            else:
                for c in node.children:
                    mark(c, item)

        for k, it in enumerate(self.items):
            mark(it, k)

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
        memo = {}

        def value(node):
            key = id(node)
            if key not in memo:
                if isinstance(node, Leaf):
                    memo[key] = inside[:, self.index[key]]
                else:
                    vals = [value(c) for c in node.children]
                    if node.op == "union":
                        memo[key] = np.logical_or.reduce(vals)
                    elif node.op == "intersection":
                        memo[key] = np.logical_and.reduce(vals)
                    else:  # difference: first and none of the others
                        memo[key] = vals[0] & ~np.logical_or.reduce(vals[1:])
            return memo[key]

        active = np.zeros_like(inside)

        def activate(node, ancestors_true):
            if isinstance(node, Leaf):
                i = self.index[id(node)]
                active[:, i] = inside[:, i] & ancestors_true
            else:
                ok = ancestors_true & value(node)
                for c in node.children:
                    activate(c, ok)

        all_true = np.ones(len(inside), bool)
        for it in self.items:
            activate(it, all_true)
        item_value = np.stack([value(it) for it in self.items], axis=1) if self.items else np.zeros((len(inside), 0), bool)
        return active, item_value


def build_gaps(frags: RayFragments, n_leaves: int, tables: CSGTables) -> Gaps:
    """Group the fragments of every ray and compute the inside/active state of every gap.

    Inside state at t = 0: counter_L = #back - #front fragments of L on the whole ray
    (closed meshes: the ray ends outside everything); crossing a front fragment adds 1,
    a back fragment subtracts 1; inside_L = counter_L > 0.
    """
    n_rays = frags.n_rays
    F = len(frags.t)
    ray, t = frags.ray, frags.t
    # Consecutive fragments of one ray within the group epsilon of the previous one
    # share a group (the epsilon is chained from fragment to fragment).
    new_group = np.ones(F, bool)
    if F > 1:
        new_group[1:] = (ray[1:] != ray[:-1]) | (t[1:] - t[:-1] > group_epsilon(t[:-1]))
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
