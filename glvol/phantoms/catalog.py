"""Phantoms by name: the tables that scene files (``phantom = ...``) and the dataset fallbacks
of :mod:`glvol.datasets` look names up in."""
from __future__ import annotations

from .analytic import blobs, sphere_shells
from .anatomy import chest_ct, head_ct, labels, liver, mr_brain
from .meshes import screw, tumor, vessel_tree

#: Phantom volumes by name; dataset names map to their stand-in.
PHANTOM_VOLUMES = {
    "chest_ct": chest_ct,
    "chest_labels": labels,
    "labels": labels,
    "head_ct": head_ct,
    "mr_brain": mr_brain,
    "mni_t1": lambda: mr_brain(tissue="t1"),
    "mni_gm": lambda: mr_brain(tissue="gm"),
    "mni_wm": lambda: mr_brain(tissue="wm"),
    "colin_t1": lambda: mr_brain(shape=(90, 108, 90), tissue="t1"),
    "aal": lambda: mr_brain(shape=(90, 108, 90), tissue="labels"),
    "liver": liver,
    "sphere_shells": sphere_shells,
    "blobs": blobs,
}

#: Phantom meshes by name.
PHANTOM_MESHES = {"vessel_tree": vessel_tree, "screw": screw, "tumor": tumor}


def phantom_volume(name: str):
    """The phantom volume for ``name`` (a phantom or a dataset name), default parameters.

    Raises
    ------
    KeyError
        No phantom for that name; the message lists the known ones.
    """
    try:
        make = PHANTOM_VOLUMES[name]
    except KeyError:
        raise KeyError(f"no phantom volume named {name!r}; known: {', '.join(PHANTOM_VOLUMES)}") from None
    return make()


def phantom_mesh(name: str):
    """The phantom mesh ``name`` ("vessel_tree", "screw", "tumor"), default parameters.

    Raises
    ------
    KeyError
        Unknown name; the message lists the known ones.
    """
    try:
        make = PHANTOM_MESHES[name]
    except KeyError:
        raise KeyError(f"no phantom mesh named {name!r}; known: {', '.join(PHANTOM_MESHES)}") from None
    return make()
