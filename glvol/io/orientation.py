"""glvol's patient frame: RAS+ millimetres, the convention of NIfTI and nibabel.

Every :class:`glvol.scene.Volume` loaded from a file carries ``object_from_voxel``,
the affine from voxel indices (voxel centres at integers, index order i, j, k) to
patient coordinates in mm with

    +x toward the patient's Right, +y Anterior, +z Superior (RAS+).

DICOM, ITK, MetaImage and most NRRD files use LPS+ (+x Left, +y Posterior,
+z Superior); readers convert at the boundary with :data:`RAS_FROM_LPS`, writers
convert back. A file that states no patient frame (``.npy``, INR, NRRD without
``space``) is loaded with its affine as given and ``Volume.patient_frame = None``,
which ``glvol info`` reports as "not stated": the orientation is never guessed.
"""
from __future__ import annotations

import numpy as np

#: The patient frame of every ``object_from_voxel`` that a reader marks as known.
PATIENT_FRAME = "RAS"

#: LPS+ -> RAS+ (and back: it is its own inverse): x and y change sign.
RAS_FROM_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
#: LAS+ -> RAS+ (NRRD's "left-anterior-superior"): x changes sign.
RAS_FROM_LAS = np.diag([-1.0, 1.0, 1.0, 1.0])


def axis_codes(object_from_voxel) -> str:
    """The patient direction each voxel axis points to, e.g. ``"LAS"`` (nibabel's aff2axcodes).

    Parameters
    ----------
    object_from_voxel : (4, 4) float
        An affine into the RAS+ frame.
    """
    import nibabel.orientations

    return "".join(nibabel.orientations.aff2axcodes(np.asarray(object_from_voxel, np.float64)))
