"""Files of a registration: CT volumes (NIfTI, NRRD, npy) and X-ray images (EXR, PNG, DICOM).

* CT values are Hounsfield units (→ μ by :func:`glvol.drr.hu_to_mu`). NIfTI keeps its
  affine (``object_from_voxel``); NRRD (read with pynrrd) uses ``space directions`` /
  ``space origin`` or ``spacings``; ``.npy``
  has no geometry, so ``spacing`` (mm) is given by the caller (default 1 mm).
* X-rays are returned as (rows, columns) float64, attenuation-bright (the "log" target kind
  of the registration: bright where the line integral is large). EXR/PNG: the mean of the
  colour channels (alpha ignored). DICOM (``pydicom``): MONOCHROME1 inverted so that
  attenuation is bright, optionally windowed by the file's (or a given) window centre /
  width and scaled to [0, 1] (:func:`preprocess_radiograph`).
* ``shape=(rows, columns)`` resamples an image to a detector by area averaging
  (``cv2.INTER_AREA``), for radiographs whose size is not the C-arm's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SceneError

__all__ = ["load_ct", "read_nrrd", "load_xray", "preprocess_radiograph", "resample_image"]

def read_nrrd(path):
    """A 3D NRRD file (pynrrd: attached or detached header, any encoding it reads) as a
    :class:`glvol.scene.Volume`; geometry from ``space directions`` / ``space origin`` or
    ``spacings`` (identity otherwise).

    Raises
    ------
    glvol.errors.SceneError
        Not a readable NRRD file, or not 3D.
    """
    import nrrd

    from ..scene import Volume

    path = Path(path)
    try:
        data, header = nrrd.read(str(path))  # index order (i, j, k), i fastest in the file
    except (nrrd.NRRDError, OSError, ValueError) as exc:
        raise SceneError(f"{path}: not a readable NRRD file: {exc}") from None
    if data.ndim != 3:
        raise SceneError(f"{path}: expected a 3D NRRD, got sizes {list(data.shape)}")
    m = np.eye(4)
    directions = header.get("space directions")
    if directions is not None:
        rows = [d for d in np.asarray(directions, dtype=object) if d is not None and np.all(np.isfinite(np.asarray(d, float)))]
        if len(rows) != 3:
            raise SceneError(f"{path}: NRRD space directions {directions!r} do not give three axes")
        m[:3, :3] = np.array(rows, dtype=np.float64).T  # column a: the step of voxel axis a
    elif header.get("spacings") is not None:
        m[:3, :3] = np.diag(np.asarray(header["spacings"], np.float64)[:3])
    if header.get("space origin") is not None:
        m[:3, 3] = np.asarray(header["space origin"], np.float64)
    data = np.ascontiguousarray(data)
    if data.dtype == np.float64 or data.dtype.kind == "u" and data.dtype.itemsize > 2 or data.dtype.kind == "i" and data.dtype.itemsize > 2:
        data = data.astype(np.float32)
    return Volume(data, object_from_voxel=m, name=path.name)


def load_ct(path, spacing=None):
    """A CT in Hounsfield units from NIfTI (.nii, .nii.gz), NRRD (.nrrd) or numpy (.npy).

    Parameters
    ----------
    path : path
    spacing : (3,) float or float, mm, optional
        Voxel size of a ``.npy`` array (default 1 mm); not allowed for the other formats.

    Returns
    -------
    glvol.scene.Volume
    """
    from ..datasets import _load_nifti
    from ..scene import Volume

    p = Path(path)
    if not p.is_file():
        raise SceneError(f"load_ct: no such file {str(p)!r}")
    name = p.name.lower()
    if name.endswith(".npy"):
        data = np.load(p, allow_pickle=False)
        if data.ndim != 3:
            raise SceneError(f"load_ct: {p} holds a {data.ndim}D array of shape {data.shape}; expected 3D HU")
        if data.dtype not in (np.int16, np.uint8, np.uint16, np.float32):
            data = data.astype(np.float32)
        return Volume(data, spacing=1.0 if spacing is None else spacing, name=p.name)
    if spacing is not None:
        raise SceneError(f"load_ct: spacing is only for .npy files; {p.name} carries its own geometry")
    if name.endswith((".nii", ".nii.gz")):
        return _load_nifti(p, p.name)
    if name.endswith(".nrrd"):
        return read_nrrd(p)
    raise SceneError(f"load_ct: unsupported CT file {p.name!r}; use .nii, .nii.gz, .nrrd or .npy")


def resample_image(image: np.ndarray, shape) -> np.ndarray:
    """Area-average (or bilinear, when enlarging) resampling of a (rows, columns) image to ``shape``."""
    import cv2

    rows, cols = (int(v) for v in shape)
    img = np.asarray(image, dtype=np.float32)
    if img.shape == (rows, cols):
        return img.astype(np.float64)
    shrink = rows <= img.shape[0] and cols <= img.shape[1]
    out = cv2.resize(img, (cols, rows), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return out.astype(np.float64)


def preprocess_radiograph(pixels: np.ndarray, metadata: dict = None, window=None, shape=None) -> np.ndarray:
    """Window a radiograph (already attenuation-bright) to [0, 1] and resample it.

    Parameters
    ----------
    pixels : (rows, columns) float
        Stored values, MONOCHROME1 already inverted (:func:`glvol.datasets.xray` does that).
    metadata : dict, optional
        ``window_center`` / ``window_width`` (inverted units) from the DICOM file.
    window : (centre, width) or None
        Overrides the file's window; when neither exists, the 0.5th–99.5th percentiles.
    shape : (rows, columns), optional
        Resample to a detector.

    Returns
    -------
    (rows, columns) float64 in [0, 1]
    """
    p = np.asarray(pixels, dtype=np.float64)
    meta = metadata or {}
    if window is not None:
        centre, width = (float(v) for v in window)
    elif meta.get("window_center") is not None and meta.get("window_width"):
        centre, width = float(meta["window_center"]), float(meta["window_width"])
    else:
        lo, hi = np.percentile(p, [0.5, 99.5])
        centre, width = (lo + hi) / 2.0, max(hi - lo, 1e-12)
    if not width > 0:
        raise SceneError(f"preprocess_radiograph: window width must be > 0, got {width!r}")
    out = np.clip((p - (centre - width / 2.0)) / width, 0.0, 1.0)
    return resample_image(out, shape) if shape is not None else out


def load_xray(path, shape=None, window=None) -> np.ndarray:
    """An X-ray image (attenuation-bright, (rows, columns) float64) from EXR, PNG or DICOM.

    Parameters
    ----------
    path : path
        ``.exr`` / ``.png``: colour channels averaged; ``.dcm`` (or a file with the DICOM
        preamble): MONOCHROME1 inverted, then windowed to [0, 1] (:func:`preprocess_radiograph`).
    shape : (rows, columns), optional
        Resample to this detector shape.
    window : (centre, width), optional
        DICOM window override.
    """
    from ..imageio import read_exr, read_png

    p = Path(path)
    if not p.is_file():
        raise SceneError(f"load_xray: no such file {str(p)!r}")
    suffix = p.suffix.lower()
    if suffix == ".exr":
        img = np.asarray(read_exr(p), dtype=np.float64)[..., :3].mean(axis=-1)
    elif suffix == ".png":
        img = read_png(p)
        img = img[..., :3].mean(axis=-1) if img.ndim == 3 else img
    elif suffix in (".dcm", ".dicom") or p.read_bytes()[128:132] == b"DICM":
        from ..datasets import _load_dicom

        pixels, meta = _load_dicom(p, p.name)
        return preprocess_radiograph(pixels, meta, window=window, shape=shape)
    else:
        raise SceneError(f"load_xray: unsupported X-ray file {p.name!r}; use .exr, .png or .dcm")
    return resample_image(img, shape) if shape is not None else img
