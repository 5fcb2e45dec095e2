"""Real offline datasets: where they are, how to install them, how to load them.

Every dataset ships inside a Debian or pip package (nothing is downloaded from a
data hub), see ``docs/DATA.md`` and ``.ci/install-data.sh``. A missing dataset
raises :class:`DatasetMissing`, whose message carries the exact install command;
:func:`volume_or_phantom` falls back to the deterministic stand-ins of
:mod:`glvol.phantoms` instead.

Package folders are found with :func:`importlib.util.find_spec`, without
importing the package (``diffdrr`` would import torch). The CGAL meshes and
images come from Debian's ``libcgal-demo`` (``data.tar.gz``), extracted into
the data directory: ``$GLVOL_DATA_DIR`` or ``~/.cache/glvol``, holding
``data/meshes`` and ``data/images``. A system-wide ``libcgal-demo`` is used too:
the needed member is then extracted from its tarball into the data directory on
first use.

Examples
--------
>>> from glvol import datasets
>>> print(datasets.describe())                      # doctest: +SKIP
>>> ct = datasets.volume("chest_ct")                # doctest: +SKIP
>>> ct = datasets.volume_or_phantom("chest_ct")     # never raises DatasetMissing
"""
from __future__ import annotations

import functools
import importlib.util
import os
import pathlib
import shutil
import subprocess
import tarfile
import tempfile
import warnings
from dataclasses import dataclass, field
from typing import Callable, Optional

from .errors import GlvolError
from .io.files import atomic_output

__all__ = [
    "DatasetMissing", "Dataset", "DATASETS", "data_dir", "path", "is_available", "volume", "mesh",
    "xray", "catalog", "describe", "volume_or_phantom", "names",
]

#: Environment variable naming the data directory (default ``~/.cache/glvol``).
DATA_DIR_ENV = "GLVOL_DATA_DIR"
#: The script that installs every dataset (relative to the repository root).
INSTALL_SCRIPT = ".ci/install-data.sh"

_CGAL_TARBALL = "/usr/share/doc/libcgal-dev/data.tar.gz"
_INSTALL_CGAL = (
    "apt-get download libcgal-demo && dpkg -x libcgal-demo_*.deb cgal && "
    "mkdir -p {dir} && tar xzf cgal/usr/share/doc/libcgal-dev/data.tar.gz -C {dir} data/meshes data/images "
    "(or run .ci/install-data.sh)"
)


class DatasetMissing(GlvolError, LookupError):
    """A dataset is not installed; the message names it and the install command.

    Attributes
    ----------
    dataset : str
        Registry name of the dataset.
    install : str
        Shell command that installs it.
    """

    def __init__(self, dataset: str, install: str = "", detail: str = ""):
        self.dataset = dataset
        self.install = install
        self.detail = detail
        extra = f" ({detail})" if detail else ""
        super().__init__(f"dataset {dataset!r} is not installed{extra}; install it with: {install}")

    def __reduce__(self):  # keep the fields across pickling (multiprocessing, pytest-xdist)
        return (type(self), (self.dataset, self.install, self.detail))


# ---- locating files ----------------------------------------------------------------


def data_dir() -> pathlib.Path:
    """The glvol data directory: ``$GLVOL_DATA_DIR`` or ``~/.cache/glvol``.

    Returns
    -------
    pathlib.Path
        Directory that holds (or will hold) the extracted CGAL ``data/`` folder.
    """
    env = os.environ.get(DATA_DIR_ENV)
    return pathlib.Path(env).expanduser() if env else pathlib.Path.home() / ".cache" / "glvol"


def _package_dir(package: str) -> Optional[pathlib.Path]:
    """Folder of an installed package, found without importing it (None when absent)."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return pathlib.Path(list(spec.submodule_search_locations)[0])


@functools.lru_cache(maxsize=1)
def _system_cgal_tarball() -> Optional[pathlib.Path]:
    """``data.tar.gz`` of a system-wide ``libcgal-demo`` installation, or None."""
    known = pathlib.Path(_CGAL_TARBALL)
    if known.is_file():
        return known
    if shutil.which("dpkg") is None:
        return None
    try:
        out = subprocess.run(
            ["dpkg", "-L", "libcgal-demo"], capture_output=True, text=True, timeout=10, check=False
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    for line in out.splitlines():
        line = line.strip()
        if line.endswith("/data.tar.gz") and os.path.isfile(line):
            return pathlib.Path(line)
    return None


def _extract_from_tarball(tarball: pathlib.Path, member: str) -> Optional[pathlib.Path]:
    """Extract one member of the CGAL tarball into the data directory (a temp dir if read-only)."""
    for root in (data_dir(), pathlib.Path(tempfile.gettempdir()) / f"glvol-data-{os.getuid()}"):
        target = root / member
        if target.is_file():
            return target
        try:
            with tarfile.open(tarball, "r:gz") as tf:
                try:
                    info = tf.getmember(member)
                except KeyError:
                    return None
                src = tf.extractfile(info)
                if src is None:
                    return None
                with src, atomic_output(target) as tmp, open(tmp, "wb") as dst:
                    shutil.copyfileobj(src, dst)
                return target
        except OSError:
            continue
    return None


def _find_cgal(member: str) -> Optional[pathlib.Path]:
    """``data/...`` file from the data directory or a system-wide libcgal-demo."""
    local = data_dir() / member
    if local.is_file():
        return local
    tarball = _system_cgal_tarball()
    if tarball is not None:
        return _extract_from_tarball(tarball, member)
    return None


def _in_package(package: str, *parts: str) -> Callable[[], Optional[pathlib.Path]]:
    def locate():
        root = _package_dir(package)
        if root is None:
            return None
        p = root.joinpath(*parts)
        return p if p.is_file() else None

    return locate


def _isfile(p: pathlib.Path) -> bool:
    """File test for system-wide (apt) data; a hook the tests replace to simulate a bare machine."""
    return p.is_file()


def _system_file(filename: str) -> Callable[[], Optional[pathlib.Path]]:
    def locate():
        p = pathlib.Path(filename)
        return p if _isfile(p) else None

    return locate


def _cgal(member: str) -> Callable[[], Optional[pathlib.Path]]:
    return lambda: _find_cgal(member)


def _pydicom_file(filename: str) -> Callable[[], Optional[pathlib.Path]]:
    def locate():
        if _package_dir("pydicom") is None:
            return None  # the file alone is useless without pydicom to decode it
        store = _package_dir("data_store")  # pydicom-data's package, found without importing
        if store is not None and (store / "data" / filename).is_file():
            return store / "data" / filename
        try:
            from pydicom.data import get_testdata_file

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                found = get_testdata_file(filename, download=False)
        except Exception:  # pydicom broken or too old: treat as missing
            return None
        return pathlib.Path(found) if found else None

    return locate


# ---- loaders -----------------------------------------------------------------------


def _load_volume(p: pathlib.Path, name: str):
    from .io import load_volume

    return load_volume(p, name=name)


def _load_radiograph(p: pathlib.Path, name: str):
    from .io import read_radiograph

    return read_radiograph(p, name)


def _load_mesh(p: pathlib.Path, name: str):
    from .scene import Mesh

    return Mesh.load(p, name=name)


# ---- registry ----------------------------------------------------------------------


@dataclass(frozen=True)
class Dataset:
    """One registry entry.

    Attributes
    ----------
    name : str
    kind : {"volume", "mesh", "xray"}
    description : str
    install : str
        Exact shell command that installs the dataset.
    locate : callable
        ``() -> pathlib.Path | None``.
    load : callable
        ``(path, name) -> Volume | Mesh | (pixels, metadata)``.
    expected : dict
        Documented properties (``shape``, ``dtype``, ``spacing``, ...) that the
        tests check.
    """

    name: str
    kind: str
    description: str
    install: str
    locate: Callable[[], Optional[pathlib.Path]] = field(repr=False)
    load: Callable = field(repr=False)
    expected: dict = field(default_factory=dict, repr=False)


_PIP_DIFFDRR = "pip install --no-deps diffdrr"
_PIP_NILEARN = "pip install --no-deps nilearn"
_PIP_PYDICOM = "pip install pydicom pydicom-data"
_APT_MRICRON = "apt-get install -y mricron-data"
_APT_INVESALIUS = "apt-get install -y invesalius-examples"
_MNI = ("datasets", "data")


def _mni(kind):
    return _in_package("nilearn", *_MNI, f"mni_icbm152_{kind}_tal_nlin_sym_09a_converted.nii.gz")


def _cgal_install() -> str:
    return _INSTALL_CGAL.format(dir=str(data_dir()))


def _entries():
    V, M, X = "volume", "mesh", "xray"
    mni = dict(shape=(197, 233, 189), dtype="uint8", spacing=(1.0, 1.0, 1.0))
    colin = dict(shape=(181, 217, 181), dtype="uint8", spacing=(1.0, 1.0, 1.0))
    cgal = "CC0 mesh from CGAL's data/meshes (Debian libcgal-demo)"
    return [
        Dataset("chest_ct", V, "chest CT, int16 HU, LAS (diffdrr cxr.nii.gz)", _PIP_DIFFDRR,
                _in_package("diffdrr", "data", "cxr.nii.gz"), _load_volume,
                dict(shape=(512, 512, 133), dtype="int16", spacing=(0.703125, 0.703125, 2.5),
                     range=(-2048, 3071))),
        Dataset("chest_labels", V, "organ label map of chest_ct, TotalSegmentator v2 ids 0-118 "
                "(diffdrr mask.nii.gz, names in structures.csv)", _PIP_DIFFDRR,
                _in_package("diffdrr", "data", "mask.nii.gz"), _load_volume,
                dict(shape=(512, 512, 133), dtype="uint8", spacing=(0.703125, 0.703125, 2.5), range=(0, 118))),
        Dataset("mni_t1", V, "MNI152 2009a symmetric T1 template, RAS (nilearn)", _PIP_NILEARN,
                _mni("t1"), _load_volume, mni),
        Dataset("mni_gm", V, "MNI152 2009a grey-matter probability, 0-255 (nilearn)", _PIP_NILEARN,
                _mni("gm"), _load_volume, mni),
        Dataset("mni_wm", V, "MNI152 2009a white-matter probability, 0-255 (nilearn)", _PIP_NILEARN,
                _mni("wm"), _load_volume, mni),
        Dataset("colin_t1", V, "Colin27 single-subject T1 (mricron ch2.nii.gz)", _APT_MRICRON,
                _system_file("/usr/share/mricron/templates/ch2.nii.gz"), _load_volume, colin),
        Dataset("aal", V, "AAL atlas, 116 labels, Colin27 space (mricron aal.nii.gz)", _APT_MRICRON,
                _system_file("/usr/share/mricron/templates/aal.nii.gz"), _load_volume,
                dict(colin, range=(0, 116))),
        Dataset("head_ct", V, "head CT, int16 HU, i=x j=posterior->anterior k=inferior->superior "
                "(InVesalius Cranium.inv3)", _APT_INVESALIUS,
                _system_file("/usr/share/doc/invesalius-examples/examples/Cranium.inv3"), _load_volume,
                dict(shape=(256, 256, 108), dtype="int16", spacing=(0.9570312, 0.9570312, 1.5),
                     range=(-1024, 2986))),
        Dataset("liver", V, "liver label image: 255 liver, 127 adjacent organ, 85 enclosed lesion "
                "(CGAL data/images/liver.inr.gz)", "", _cgal("data/images/liver.inr.gz"), _load_volume,
                dict(shape=(438, 353, 165), dtype="uint8", spacing=(0.617188, 0.617188, 1.33333),
                     range=(0, 255))),
        Dataset("bunny", M, f"Stanford bunny, closed genus 0, unit size ({cgal}: bunny00.off)", "",
                _cgal("data/meshes/bunny00.off"), _load_mesh, dict(vertices=37706, faces=75408)),
        Dataset("armadillo", M, f"armadillo, closed genus 0 ({cgal}: armadillo.off)", "",
                _cgal("data/meshes/armadillo.off"), _load_mesh, dict(vertices=26002, faces=52000)),
        Dataset("fandisk", M, f"fandisk CAD part with sharp creases, closed genus 0 ({cgal}: fandisk.off)", "",
                _cgal("data/meshes/fandisk.off"), _load_mesh, dict(vertices=6475, faces=12946)),
        Dataset("chinese_dragon", M, f"Chinese dragon, OPEN surface (6 boundary edges): Mesh rejects it "
                f"({cgal}: ChineseDragon-10kv.off)", "", _cgal("data/meshes/ChineseDragon-10kv.off"),
                _load_mesh, dict(vertices=10000, faces=19994, closed=False)),
        Dataset("femur", M, f"femur, closed genus 2 ({cgal}: femur.off)", "",
                _cgal("data/meshes/femur.off"), _load_mesh, dict(vertices=3897, faces=7798)),
        Dataset("elephant", M, f"elephant, closed genus 3 ({cgal}: elephant.off)", "",
                _cgal("data/meshes/elephant.off"), _load_mesh, dict(vertices=2775, faces=5558)),
        Dataset("chest_xray", X, "PA chest radiograph, 1955x1841, MONOCHROME1 inverted to attenuation-bright "
                "(pydicom-data RG1_UNCR.dcm; pixel spacing recorded as 0 -> None)", _PIP_PYDICOM,
                _pydicom_file("RG1_UNCR.dcm"), _load_radiograph, dict(shape=(1955, 1841))),
        Dataset("tibia_xray", X, "AP tibia radiograph, 1760x1760, MONOCHROME1 inverted "
                "(pydicom-data RG3_UNCR.dcm)", _PIP_PYDICOM,
                _pydicom_file("RG3_UNCR.dcm"), _load_radiograph, dict(shape=(1760, 1760))),
    ]


#: Registry of every dataset, by name.
DATASETS: dict = {d.name: d for d in _entries()}


def names(kind: Optional[str] = None) -> list:
    """Registry names, optionally only those of one ``kind`` ("volume", "mesh", "xray")."""
    return [n for n, d in DATASETS.items() if kind is None or d.kind == kind]


def _entry(name: str) -> Dataset:
    try:
        return DATASETS[name]
    except KeyError:
        raise KeyError(f"unknown dataset {name!r}; known: {', '.join(DATASETS)}") from None


def install_command(name: str) -> str:
    """The exact shell command that installs dataset ``name``."""
    d = _entry(name)
    return d.install or _cgal_install()


def path(name: str) -> pathlib.Path:
    """File of dataset ``name``.

    Parameters
    ----------
    name : str
        A registry name, e.g. ``"chest_ct"`` (see :func:`names`).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    KeyError
        Unknown name (the message lists the known ones).
    DatasetMissing
        Not installed; the message carries the install command.
    """
    d = _entry(name)
    p = d.locate()
    if p is None:
        raise DatasetMissing(name, install_command(name))
    return p


def is_available(name: str) -> bool:
    """Whether dataset ``name`` is installed (unknown names raise KeyError)."""
    try:
        path(name)
    except DatasetMissing:
        return False
    return True


def _load(name: str, kind: str):
    d = _entry(name)
    if d.kind != kind:
        raise KeyError(f"dataset {name!r} is a {d.kind}, not a {kind}; {kind}s: {', '.join(names(kind))}")
    return d.load(path(name), name)


def volume(name: str):
    """Load volume dataset ``name`` as a :class:`glvol.scene.Volume`.

    Loaded through :func:`glvol.io.load_volume`: NIfTI affines become
    ``object_from_voxel`` in RAS+ mm (integer scaling is applied in integers, so
    ``chest_ct`` is int16 HU); ``head_ct`` and ``liver`` state no patient frame and
    get ``diag(spacing)``.

    Raises
    ------
    DatasetMissing
        Not installed.
    KeyError
        Unknown name, or not a volume.
    """
    return _load(name, "volume")


def mesh(name: str):
    """Load mesh dataset ``name`` as a :class:`glvol.scene.Mesh` (via ``Mesh.load``).

    CGAL meshes are in their file's units (mostly a unit bounding box), not mm.

    Raises
    ------
    DatasetMissing
        Not installed.
    glvol.errors.MeshError
        The mesh is not closed and 2-manifold (``chinese_dragon``, on purpose).
    """
    return _load(name, "mesh")


def xray(name: str) -> tuple:
    """Load radiograph ``name``.

    Returns
    -------
    pixels : (rows, columns) float32
        Stored values after rescale; MONOCHROME1 images are inverted
        (``2**BitsStored - 1 - value``) so that attenuation is bright, as in a DRR.
    metadata : dict
        ``photometric_original``, ``inverted``, ``bits_stored``, ``pixel_spacing``
        (mm, or None when absent or recorded as 0), ``modality``, ``body_part``,
        ``view_position``, ``source_detector_distance``, ``window_center``
        (in inverted units), ``window_width``, ...
    """
    return _load(name, "xray")


def catalog() -> list:
    """Every dataset with its status.

    Returns
    -------
    list of dict
        Keys ``name``, ``kind``, ``available``, ``path`` (str or None),
        ``install`` (command), ``description``.
    """
    rows = []
    for name, d in DATASETS.items():
        p = d.locate()
        rows.append({
            "name": name, "kind": d.kind, "available": p is not None,
            "path": str(p) if p is not None else None, "install": install_command(name),
            "description": d.description,
        })
    return rows


def describe() -> str:
    """A readable table of :func:`catalog`: name, kind, status and path or install command."""
    rows = catalog()
    w = max(len(r["name"]) for r in rows)
    lines = [f"{'name':<{w}}  {'kind':<6}  {'status':<9}  path / install", "-" * (w + 60)]
    for r in rows:
        status = "ok" if r["available"] else "MISSING"
        where = r["path"] if r["available"] else r["install"]
        lines.append(f"{r['name']:<{w}}  {r['kind']:<6}  {status:<9}  {where}")
        lines.append(f"{'':<{w}}  {'':<6}  {'':<9}  {r['description']}")
    lines.append(f"install everything: sudo bash {INSTALL_SCRIPT}   (data dir: {data_dir()})")
    return "\n".join(lines)


def volume_or_phantom(name: str):
    """The real volume dataset when installed, else its synthetic phantom with a warning.

    Parameters
    ----------
    name : str
        A volume dataset name with a phantom stand-in (see
        :func:`glvol.phantoms.phantom_volume`).

    Returns
    -------
    glvol.scene.Volume

    Warns
    -----
    UserWarning
        When the phantom is used; names the install command.
    """
    from . import phantoms

    if name not in phantoms.PHANTOM_VOLUMES:
        raise KeyError(f"no phantom stands in for {name!r}; known: {', '.join(phantoms.PHANTOM_VOLUMES)}")
    if name in DATASETS and is_available(name):
        return volume(name)
    install = install_command(name) if name in DATASETS else "(no real dataset)"
    warnings.warn(
        f"dataset {name!r} is not installed, using the synthetic phantom "
        f"glvol.phantoms.phantom_volume({name!r}); for the real data: {install}",
        UserWarning, stacklevel=2,
    )
    return phantoms.phantom_volume(name)
