"""Deterministic synthetic stand-ins for the real datasets of :mod:`glvol.datasets`, and the
DRR's test objects.

Every function here is a pure function of its arguments: the same call gives
bit-identical arrays (the only noise comes from generators with fixed seeds).
Value ranges are realistic so that transfer functions written for the real data
work on the phantoms too.

Volumes are centred on the origin (``object_from_voxel`` maps the middle of the
grid to (0, 0, 0)). Anatomical phantoms use RAS axes like NIfTI and the MNI
templates: i -> +x patient right, j -> +y anterior, k -> +z superior.
Anatomy is sized to the field of view, so a small grid still holds a whole
chest or head; shell thicknesses are in mm, widened to at least about 1.5
voxels so they never vanish on coarse grids.

Meshes are closed, consistently oriented 2-manifolds in mm that
:class:`glvol.scene.Mesh` accepts.

=================  ===========================================================================
module             phantoms
=================  ===========================================================================
:mod:`.anatomy`    :func:`chest_ct`, :func:`labels`, :func:`head_ct`, :func:`mr_brain`, :func:`liver`
:mod:`.analytic`   :func:`sphere_shells`, :func:`blobs`
:mod:`.meshes`     :func:`tumor`, :func:`screw`, :func:`vessel_tree`
:mod:`.drr`        :func:`pelvis_ct` (HU), :func:`pyramid_object` (μ, thesis Fig. 5.2)
:mod:`.catalog`    :func:`phantom_volume`, :func:`phantom_mesh`: the phantoms by name
:mod:`.grid`       the voxel grids the volumes are drawn on
=================  ===========================================================================
"""
from .analytic import blobs, sphere_shells
from .anatomy import (BRAIN_LABELS, CHEST_HU, CHEST_LABELS, LIVER_LABELS, TOTALSEG_IDS, chest_ct, head_ct, labels, liver,
                      mr_brain)
from .catalog import PHANTOM_MESHES, PHANTOM_VOLUMES, phantom_mesh, phantom_volume
from .drr import PELVIS_HU, pelvis_ct, pyramid_object
from .meshes import screw, tumor, vessel_tree

__all__ = [
    "CHEST_LABELS", "TOTALSEG_IDS", "LIVER_LABELS", "BRAIN_LABELS", "CHEST_HU", "chest_ct", "labels", "head_ct",
    "mr_brain", "liver", "sphere_shells", "blobs", "vessel_tree", "screw", "tumor", "phantom_volume", "phantom_mesh",
    "PHANTOM_VOLUMES", "PHANTOM_MESHES", "pelvis_ct", "pyramid_object", "PELVIS_HU",
]
