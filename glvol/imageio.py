"""Image files: PNG (8/16-bit, composited over the background) and EXR (float RGBA).

Renderers return premultiplied RGBA, (H, W, 4) float, row 0 = top.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import GlvolError
from .io.files import atomic_output, check_output_path

IMAGE_SUFFIXES = (".png", ".exr")


def over_background(image: np.ndarray, background=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Premultiplied RGBA over an opaque background colour: (H, W, 3) = C + (1 - alpha) B."""
    img = np.asarray(image, np.float64)
    return img[..., :3] + (1.0 - img[..., 3:4]) * np.asarray(background, np.float64)


def check_image_path(path) -> Path:
    """``path`` as a Path if glvol can write that image type, else GlvolError."""
    path = check_output_path(path)  # a folder, a parent that is a file, an unwritable folder: one clear error
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise GlvolError(f"unsupported image type {path.name!r}; use one of {IMAGE_SUFFIXES}")
    return path


def write_image(path, image: np.ndarray, background=(0.0, 0.0, 0.0), bits: int = 8) -> Path:
    """Write ``image`` to ``path`` (.png or .exr), atomically (temp file, then rename).

    PNG: colour over ``background``, 8 or 16 bits per channel, no alpha.
    EXR: the premultiplied float RGBA as rendered (half floats are not used).
    """
    path = check_image_path(path)
    suffix = path.suffix.lower()
    try:
        img = np.asarray(image, np.float32)
        background = np.broadcast_to(np.asarray(background, np.float64), (3,))
    except (TypeError, ValueError):
        raise GlvolError(f"write_image: expected an (H, W, 4) RGBA array of numbers and a background of 3 numbers, "
                         f"got {type(image).__name__} and {background!r}") from None
    if img.ndim != 3 or img.shape[2] != 4 or min(img.shape) < 1:
        raise GlvolError(f"expected an (H, W, 4) RGBA image with H, W >= 1, got shape {img.shape}")
    with atomic_output(path) as tmp:
        if suffix == ".png":
            write_png(tmp, over_background(img, background), bits)
        else:
            write_exr(tmp, img)
    return path


def write_png(path, rgb: np.ndarray, bits: int = 8) -> None:
    import cv2

    if bits not in (8, 16):
        raise GlvolError(f"PNG bits must be 8 or 16, got {bits}")
    scale = 255.0 if bits == 8 else 65535.0
    q = np.round(np.clip(rgb, 0.0, 1.0) * scale).astype(np.uint8 if bits == 8 else np.uint16)
    channels = q[..., ::-1] if q.ndim == 3 else q  # OpenCV writes BGR
    if not cv2.imwrite(str(path), np.ascontiguousarray(channels)):
        raise GlvolError(f"could not write {path}")


def read_png(path) -> np.ndarray:
    """(H, W, C) float64 in [0, 1] from an 8- or 16-bit PNG (RGB order)."""
    import cv2

    q = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if q is None:
        raise GlvolError(f"could not read {path}")
    scale = 255.0 if q.dtype == np.uint8 else 65535.0
    if q.ndim == 3:
        q = q[..., ::-1] if q.shape[2] == 3 else q[..., [2, 1, 0, 3]]
    return q.astype(np.float64) / scale


def write_exr(path, rgba: np.ndarray) -> None:
    import OpenEXR

    rgba = np.ascontiguousarray(rgba, np.float32)
    channels = {"R": rgba[..., 0].copy(), "G": rgba[..., 1].copy(), "B": rgba[..., 2].copy(), "A": rgba[..., 3].copy()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


def read_exr(path) -> np.ndarray:
    """(H, W, 4) float32 RGBA from an EXR written by :func:`write_exr`."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        ch = f.channels()
        if "RGBA" in ch:
            return np.asarray(ch["RGBA"].pixels, np.float32)
        return np.stack([np.asarray(ch[c].pixels, np.float32) for c in "RGBA"], axis=-1)
