"""``glvol bench io``: what each volume format costs to read and write, and what it keeps.

For each writer of :mod:`glvol.io` (NIfTI-1/2 plain and gzip, NRRD gzip, MetaImage
zlib, NumPy npz): the median write and read time of the chest CT (512 x 512 x 133
int16; ``--quick`` a 128 x 128 x 66 crop), the file size, and whether the data and the
affine come back exactly (the largest affine error in mm at the far corner of the
box). The peer is nibabel reading the same ``.nii`` without glvol's checks (its
``dataobj`` as an array), measured in the same run; the baseline every ratio refers to
is glvol reading the uncompressed ``.nii``.

The accuracy rows: a rotated affine (30 degrees about z) written as NIfTI-1 would be
rounded to float32 in the header's srow fields; glvol writes NIfTI-2 instead, and the
table states the error NIfTI-1 would have had at the box's far corner.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from .report import time_ms

COLUMNS = ["format", "case", "median_ms", "min_ms", "mb_per_s", "file_mb", "ratio_to_nii_read",
           "data_exact", "affine_error_mm"]
FORMATS = [("NIfTI", ".nii"), ("NIfTI gzip", ".nii.gz"), ("NRRD gzip", ".nrrd"), ("MetaImage zlib", ".mha"),
           ("NumPy npz", ".npz")]


def _ct(quick: bool):
    from .. import datasets
    from ..scene import Volume

    ct = datasets.volume_or_phantom("chest_ct")
    if not quick:
        return ct
    m = ct.object_from_voxel.copy()
    start = np.array([192, 192, 33])
    m[:3, 3] = (m @ np.r_[start, 1.0])[:3]
    data = ct.data[192:320, 192:320, 33:99]
    return Volume(np.ascontiguousarray(data), object_from_voxel=m, name=f"{ct.name} crop", patient_frame=ct.patient_frame)


def _far_corner_error(a, b, shape) -> float:
    far = np.r_[np.asarray(shape, np.float64) - 0.5, 1.0]
    return float(np.max(np.abs((np.asarray(a) - np.asarray(b)) @ far)))


def run(quick=False, full=False, backend=None):
    import nibabel

    from .. import io

    repeats = 3 if quick else 5
    volume = _ct(quick)
    megabytes = volume.data.nbytes / 1e6
    base = {"volume": f"{volume.name} {'x'.join(map(str, volume.shape))} {volume.data.dtype}"}
    records = []
    with tempfile.TemporaryDirectory(prefix="glvol-bench-io-") as folder:
        folder = Path(folder)
        for fmt, suffix in FORMATS:
            path = folder / f"ct{suffix}"
            write = time_ms(lambda: io.save_volume(volume, path), repeats)
            read = time_ms(lambda: io.load_volume(path), repeats)
            back = io.load_volume(path)
            exact = bool(np.array_equal(back.data, volume.data) and back.data.dtype == volume.data.dtype)
            error = _far_corner_error(back.object_from_voxel, volume.object_from_voxel, volume.shape)
            size = path.stat().st_size / 1e6
            for case, timing in (("write", write), ("read", read)):
                records.append({**base, "format": fmt, "case": case, **timing,
                                "mb_per_s": megabytes / (timing["median_ms"] / 1e3), "file_mb": size,
                                "data_exact": exact, "affine_error_mm": error})
        nii = folder / "ct.nii"
        peer = time_ms(lambda: np.asarray(nibabel.load(str(nii)).dataobj), repeats)
        records.append({**base, "format": "NIfTI (nibabel alone, peer)", "case": "read", **peer,
                        "mb_per_s": megabytes / (peer["median_ms"] / 1e3), "file_mb": nii.stat().st_size / 1e6})
        baseline = next(r for r in records if r["format"] == "NIfTI" and r["case"] == "read")["median_ms"]
        for r in records:
            if r["case"] == "read":
                r["ratio_to_nii_read"] = r["median_ms"] / baseline

        # accuracy: a rotated affine through NIfTI-1's float32 header fields vs glvol's NIfTI-2
        c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
        rotated = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ volume.object_from_voxel
        from ..scene import Volume

        turned = Volume(volume.data, object_from_voxel=rotated, name="rotated", patient_frame=volume.patient_frame)
        nifti1 = folder / "rotated1.nii"
        nibabel.save(nibabel.Nifti1Image(turned.data, rotated), str(nifti1))
        as_float32 = nibabel.load(str(nifti1)).affine
        glvol_path = folder / "rotated.nii"
        write = time_ms(lambda: io.save_volume(turned, glvol_path), repeats)
        kept = io.load_volume(glvol_path).object_from_voxel
        records.append({**base, "format": "NIfTI-1, rotated affine (float32 srow)", "case": "accuracy",
                        "affine_error_mm": _far_corner_error(as_float32, rotated, volume.shape)})
        records.append({**base, "format": "NIfTI-2 as glvol writes it, rotated affine", "case": "accuracy", **write,
                        "affine_error_mm": _far_corner_error(kept, rotated, volume.shape)})
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """``volume_io.png``: read and write throughput per format (MB/s of voxel data) and the file size."""
    from .report import pyplot, save_figure

    rows = [r for r in records if r.get("case") in ("read", "write") and r.get("mb_per_s")]
    plt = pyplot("volume I/O") if rows else None
    if plt is None:
        return []
    formats = list(dict.fromkeys(r["format"] for r in rows))
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    y = np.arange(len(formats))
    for offset, case in ((-0.2, "read"), (0.2, "write")):
        by = {r["format"]: r["mb_per_s"] for r in rows if r["case"] == case}
        a.barh(y + offset, [by.get(f, 0.0) for f in formats], height=0.4, label=case)
    a.set_yticks(y, formats, fontsize=8)
    a.invert_yaxis()
    a.set(xlabel="MB/s of voxel data", title="read and write")
    a.legend()
    sizes = {r["format"]: r["file_mb"] for r in rows if r.get("file_mb")}
    b.barh(y, [sizes.get(f, 0.0) for f in formats], color="tab:grey")
    b.set_yticks(y, formats, fontsize=8)
    b.invert_yaxis()
    b.set(xlabel="file size (MB)", title=rows[0]["volume"])
    fig.tight_layout()
    return [save_figure(fig, Path(out_dir) / "volume_io.png")]
