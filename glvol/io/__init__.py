"""Volume files: one loader table for every format, one patient frame (RAS+ mm).

>>> from glvol import io
>>> ct = io.load_volume("chest.nii.gz")            # doctest: +SKIP
>>> io.save_volume(ct, "chest.nrrd")               # doctest: +SKIP

Formats (:data:`FORMATS`): NIfTI, NRRD, MetaImage, DICOM series (a folder), NumPy,
INRIMAGE and InVesalius projects; writers for NIfTI, NRRD, MetaImage (``.mha``)
and NumPy (``.npz``). The renderer (scene files, ``Volume.load``), the registration
(``glvol register --ct``), the datasets and ``glvol convert`` / ``glvol info FILE``
all load through :func:`load_volume`.
"""
from .dicom import SeriesInfo, list_series, read_radiograph
from .files import OutputPathError, atomic_output, check_output_path
from .orientation import PATIENT_FRAME, RAS_FROM_LPS, axis_codes
from .table import FORMATS, VolumeFormat, describe_volume, format_of, load_volume, read_suffixes, save_volume, write_suffixes

__all__ = [
    "FORMATS", "VolumeFormat", "load_volume", "save_volume", "describe_volume", "format_of",
    "read_suffixes", "write_suffixes", "list_series", "SeriesInfo", "read_radiograph",
    "PATIENT_FRAME", "RAS_FROM_LPS", "axis_codes", "atomic_output", "check_output_path", "OutputPathError",
]
