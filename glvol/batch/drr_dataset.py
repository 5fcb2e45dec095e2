"""DRR training sets: N DRRs of a CT at poses from a stated distribution, in shards, with a manifest.

``write_dataset`` (``glvol drr dataset``) renders DRR i (thesis Alg. 3, Eq. 5.3; Poisson noise and the
log conversion of Eq. 5.2 on request) of ``volume`` at the pose and C-arm angles drawn for i, and
writes them in shards of ``shard_size`` DRRs: ``shard-NNNNN.npz`` (uncompressed NumPy zips; why
not WebDataset tars: docs/scale.md) and ``manifest.json``. Every DRR carries its ground truth:
the pose x of thesis 5.2, world_from_volume, the C-arm's world_from_carm and intrinsics K, and the
3 × 4 projections world → pixel and CT frame → pixel. ``read_dataset`` reads them back with numpy
alone (no GL, no Dask); so does any training loop (docs/scale.md, "Reading without glvol").

Determinism: DRR i's pose, C-arm angles and noise come from generators seeded with (seed, i), so
DRR i is the same whatever the shard size, the worker that renders it, or how many workers there
are. A shard is one task (:func:`render_shard`), a pure function of its :class:`ShardTask`, whose
:func:`glvol.batch.store.task_key` is stored in the shard: a rerun skips shards whose key matches.

Pose distributions (:class:`PoseDistribution`), about the CT's box centre at the isocentre
(:meth:`glvol.drr.Pose.centred`):

* ``box``: t_x, t_y, t_z uniform in ±translation_mm, φ, θ, ψ uniform in ±rotation_deg, one C-arm view
  ``view_deg`` = (primary, secondary) (:func:`glvol.drr.carm_orientation`);
* ``carm``: the same pose jitter, and the C-arm's primary and secondary angles uniform in
  ``primary_deg`` and ``secondary_deg`` (an orbit of views around the patient).

A DRR whose pose puts the X-ray source inside the CT, or in which no ray meets the CT, is an
error of its shard's task (reported with the shard's input; the other shards go on).
"""
from __future__ import annotations

import json
import os
import re
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import validation
from ..drr import AttenuationVolume, CArm, Pose, carm_orientation, simulate_xray
from ..errors import GlvolError, ValidationError
from ..io.files import atomic_output, check_output_path, json_text
from .store import task_key

__all__ = ["PoseDistribution", "Detector", "DrrScene", "ShardTask", "DatasetReport", "DatasetError", "write_dataset",
           "render_shard", "sample_poses", "read_dataset", "read_shards", "load_manifest", "DATASET_FORMAT",
           "DISTRIBUTIONS", "DEFAULT_SHARD_SIZE", "FIELDS"]

#: ``format`` of the manifest.
DATASET_FORMAT = "glvol.drr-dataset/1"
MANIFEST = "manifest.json"
SHARD_NAME = "shard-{:05d}.npz"
_SHARD_RE = re.compile(r"^shard-(\d{5,})\.npz$")
_TEMP_RE = re.compile(r"^\.shard-\d{5,}\.npz\..*\.tmp\.npz$")
DISTRIBUTIONS = ("box", "carm")
#: DRRs per shard by default: 256 DRRs of 128² float32 = 16 MiB, a file a loader reads in one go.
DEFAULT_SHARD_SIZE = 256
#: Default detector field of view at the isocentre, times the CT's largest extent (as glvol bench registration).
FIELD_OF_VIEW = 1.2
#: Arrays of a shard: name -> (shape per DRR, meaning). n DRRs per shard.
FIELDS = {
    "image": ("(H, W) float32", "the DRR: line integrals I = d Σ μ (Eq. 5.3), or with noise the log-converted "
                                "Poisson X-ray −ln(N / I0) (Eq. 5.2)"),
    "index": ("() int64", "the DRR's number in the dataset (0 … count − 1)"),
    "pose_x": ("(6,) float64", "x = (t_x, t_y, t_z mm, φ, θ, ψ rad) of thesis 5.2, about the CT box centre at the "
                               "world origin (docs/drr.md, Pose)"),
    "world_from_volume": ("(4, 4) float64", "CT frame (mm; the volume file's object frame) -> world mm at x"),
    "carm_angles_deg": ("(2,) float64", "C-arm (primary, secondary) of carm_orientation, degrees"),
    "world_from_carm": ("(4, 4) float64", "C-arm frame (isocentre origin) -> world"),
    "intrinsics": ("(3, 3) float64", "K = [[SDD/du, 0, u0], [0, SDD/dv, v0], [0, 0, 1]], pixels"),
    "projection": ("(3, 4) float64", "P = K [R | t], world mm -> pixel (u w, v w, w); pixel (i, j) = image[j, i] "
                                     "has its centre at (i + 0.5, j + 0.5)"),
    "projection_volume": ("(3, 4) float64", "P · world_from_volume: CT frame mm -> pixel"),
}


class DatasetError(GlvolError):
    """A DRR dataset folder that cannot be written or read as asked."""


def _pair(value, what) -> tuple:
    v = validation.vector(value, what, 2)
    if v[0] > v[1]:
        raise ValidationError(f"{what}: expected LO <= HI, got {tuple(float(a) for a in v)}")
    return float(v[0]), float(v[1])


@dataclass(frozen=True)
class PoseDistribution:
    """Where the DRRs' poses come from (module docstring). Lengths in mm, angles in degrees.

    Parameters
    ----------
    kind : {"box", "carm"}
    translation_mm : (3,) float or float
        Half-widths of the uniform translation box (each of t_x, t_y, t_z in ±value).
    rotation_deg : (3,) float or float
        Half-widths of the uniform rotation box (φ, θ, ψ).
    view_deg : (2,) float
        ``box``: the C-arm's (primary, secondary) angles.
    primary_deg, secondary_deg : (2,) float
        ``carm``: ranges (LO, HI) of the C-arm angles, each uniform.
    """

    kind: str = "box"
    translation_mm: tuple = (20.0, 20.0, 20.0)
    rotation_deg: tuple = (10.0, 10.0, 10.0)
    view_deg: tuple = (0.0, 0.0)
    primary_deg: tuple = (-90.0, 90.0)
    secondary_deg: tuple = (-30.0, 30.0)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "kind", validation.choice(self.kind, "pose distribution", DISTRIBUTIONS))
        for name in ("translation_mm", "rotation_deg"):
            v = validation.vector(getattr(self, name), f"pose distribution {name}", 3, lo=0.0, broadcast=True)
            set_(self, name, tuple(float(a) for a in v))
        set_(self, "view_deg", tuple(float(a) for a in validation.vector(self.view_deg, "pose distribution view_deg", 2)))
        set_(self, "primary_deg", _pair(self.primary_deg, "pose distribution primary_deg"))
        set_(self, "secondary_deg", _pair(self.secondary_deg, "pose distribution secondary_deg"))

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.kind == "box":
            d.pop("primary_deg"), d.pop("secondary_deg")
        else:
            d.pop("view_deg")
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def sample_poses(distribution: PoseDistribution, seed: int, first: int, count: int) -> tuple:
    """Poses x (count, 6) and C-arm angles (count, 2) of DRRs first … first + count − 1.

    DRR i draws from ``numpy.random.default_rng([seed, i, 0])``: six uniforms in [−1, 1) scaling the
    half-widths (t mm, then φ, θ, ψ converted to radians), then for ``carm`` the primary and the
    secondary angle, uniform in their ranges.
    """
    half = np.array(distribution.translation_mm + tuple(np.radians(distribution.rotation_deg)))
    x = np.empty((count, 6))
    angles = np.empty((count, 2))
    for row, i in enumerate(range(first, first + count)):
        rng = np.random.default_rng([seed, i, 0])
        x[row] = rng.uniform(-1.0, 1.0, 6) * half
        if distribution.kind == "carm":
            angles[row] = (rng.uniform(*distribution.primary_deg), rng.uniform(*distribution.secondary_deg))
        else:
            angles[row] = distribution.view_deg
    return x, angles


@dataclass(frozen=True)
class Detector:
    """The C-arm's detector and distances (:class:`glvol.drr.CArm` without its placement).

    Parameters
    ----------
    size_px : (2,) int
        (width, height).
    pixel_mm : (2,) float, mm
    source_to_detector_mm, source_to_isocentre_mm : float, mm
        SDD and SID.
    """

    size_px: tuple
    pixel_mm: tuple
    source_to_detector_mm: float = 1000.0
    source_to_isocentre_mm: float = 750.0

    def __post_init__(self):
        carm = self.carm((0.0, 0.0))  # CArm checks every value
        object.__setattr__(self, "size_px", carm.detector_size_px)
        object.__setattr__(self, "pixel_mm", carm.pixel_spacing_mm)
        object.__setattr__(self, "source_to_detector_mm", carm.source_to_detector_mm)
        object.__setattr__(self, "source_to_isocentre_mm", carm.source_to_isocentre_mm)

    @classmethod
    def fitting(cls, volume, size_px, sdd: float = 1000.0, sid: float = 750.0, field_of_view: float = FIELD_OF_VIEW):
        """A detector of ``size_px`` whose field of view at the isocentre is ``field_of_view`` × the largest
        extent of ``volume``'s box (square pixels)."""
        size = tuple(validation.integer(s, "detector size", lo=1) for s in np.broadcast_to(np.asarray(size_px), 2))
        extent = float(np.max(np.asarray(volume.shape) * np.asarray(volume.spacing)))
        pixel = field_of_view * extent * sdd / sid / max(size)
        return cls(size, (pixel, pixel), sdd, sid)

    def carm(self, angles_deg) -> CArm:
        return CArm(self.size_px, self.pixel_mm, self.source_to_detector_mm, self.source_to_isocentre_mm,
                    world_from_carm=carm_orientation(*angles_deg))

    def to_dict(self) -> dict:
        return {"size_px": list(self.size_px), "pixel_mm": list(self.pixel_mm),
                "source_to_detector_mm": self.source_to_detector_mm,
                "source_to_isocentre_mm": self.source_to_isocentre_mm}


@dataclass(frozen=True, eq=False)
class DrrScene:
    """What every shard task of a dataset shares: the CT, its content hash, the step and the GL backend.

    Sent once to each worker (``Client.scatter``); a worker uploads it to its GPU once
    (:func:`glvol.batch.worker.scene_resource`, keyed by ``key``).
    """

    volume: AttenuationVolume
    key: str
    step_mm: float
    backend: str | None = None

    @classmethod
    def of(cls, volume: AttenuationVolume, step_mm: float = None, backend: str = None) -> "DrrScene":
        volume = validation.instance(volume, "DRR dataset volume", AttenuationVolume,
                                     "build one with AttenuationVolume.from_hu(glvol.io.load_volume(path))")
        step = (min(volume.spacing) if step_mm is None
                else validation.number(step_mm, "DRR step_mm", lo=0.0, lo_open=True))
        key = task_key("attenuation-volume", {"mu": volume.mu, "object_from_voxel": volume.object_from_voxel})
        return cls(volume, key, float(step), backend)


@dataclass(frozen=True, eq=False)
class ShardTask:
    """One shard's inputs: DRRs ``first`` … ``first + count − 1`` (see :func:`render_shard`).

    ``distribution`` (sampled on the worker by :func:`sample_poses`) or explicit ``x`` and
    ``angles_deg`` arrays; ``photons`` None: noise-free line integrals.
    """

    shard: int
    first: int
    count: int
    detector: Detector
    seed: int
    photons: float | None
    output: str
    scene_key: str
    step_mm: float
    distribution: PoseDistribution | None = None
    x: np.ndarray | None = field(default=None, repr=False)
    angles_deg: np.ndarray | None = field(default=None, repr=False)

    @property
    def key(self) -> str:
        inputs = {"scene": self.scene_key, "step_mm": self.step_mm, "detector": self.detector.to_dict(),
                  "seed": self.seed, "photons": self.photons, "first": self.first, "count": self.count}
        if self.distribution is not None:
            inputs["distribution"] = self.distribution.to_dict()
        else:
            inputs["x"], inputs["angles_deg"] = self.x, self.angles_deg
        return task_key("drr-shard", inputs)

    def poses(self) -> tuple:
        if self.distribution is not None:
            return sample_poses(self.distribution, self.seed, self.first, self.count)
        return self.x, self.angles_deg

    def describe(self) -> dict:
        d = {"shard": self.shard, "drrs": f"{self.first}-{self.first + self.count - 1}", "seed": self.seed}
        if self.distribution is None:
            d["poses"] = "explicit"
        return d


def _check_view(volume: AttenuationVolume, carm: CArm, pose: Pose, index: int, x, angles) -> None:
    """The source must be outside the CT's box (a DRR from inside the patient is no radiograph)."""
    voxel_from_world = np.linalg.inv(volume.object_from_voxel) @ pose.volume_from_world()
    s = voxel_from_world[:3, :3] @ carm.source_world + voxel_from_world[:3, 3]
    if np.all(s > -0.5) and np.all(s < np.asarray(volume.shape) - 0.5):
        raise ValidationError(f"DRR {index}: the X-ray source lies inside the CT at pose x = {np.round(x, 4).tolist()}, "
                              f"C-arm angles {np.round(angles, 3).tolist()} deg; narrow the pose distribution")


def _render_images(scene: DrrScene, task: ShardTask) -> tuple:
    """The shard's images (n, H, W) float32 and ground-truth arrays (on the GL thread)."""
    from ..drr.gpu import DrrRenderer
    from .worker import gl_context, gl_lock, scene_resource

    x_all, angles_all = task.poses()
    w, h = task.detector.size_px
    arrays = {name: np.empty((task.count,) + shape) for name, shape in (
        ("pose_x", (6,)), ("world_from_volume", (4, 4)), ("carm_angles_deg", (2,)), ("world_from_carm", (4, 4)),
        ("intrinsics", (3, 3)), ("projection", (3, 4)), ("projection_volume", (3, 4)))}
    images = np.empty((task.count, h, w), dtype=np.float32)
    with gl_lock():
        renderer = scene_resource(("drr", scene.key, scene.backend),
                                  lambda: DrrRenderer(scene.volume, gl_context(scene.backend), scene.step_mm))
        renderer.glctx.make_current()
        for row in range(task.count):
            index = task.first + row
            x, angles = x_all[row], angles_all[row]
            carm = task.detector.carm(angles)
            pose = Pose.centred(scene.volume, x)
            _check_view(scene.volume, carm, pose, index, x, angles)
            drr = renderer.render(carm, pose, task.step_mm)
            if not drr.mask.any():
                raise ValidationError(f"DRR {index}: no ray meets the CT at pose x = {np.round(x, 4).tolist()}, C-arm "
                                      f"angles {np.round(angles, 3).tolist()} deg; narrow the pose distribution")
            if task.photons is None:
                images[row] = drr.line_integral  # float32 on the GPU: exact
            else:
                noise = np.random.default_rng([task.seed, index, 1])
                images[row] = simulate_xray(drr.line_integral, i0=task.photons, log=True, noise=True, seed=noise)
            p = carm.projection_matrix()
            m = pose.world_from_volume()
            for name, value in (("pose_x", x), ("world_from_volume", m), ("carm_angles_deg", angles),
                                ("world_from_carm", carm.world_from_carm), ("intrinsics", carm.intrinsics()),
                                ("projection", p), ("projection_volume", p @ m)):
                arrays[name][row] = value
    return images, arrays


def render_shard(scene: DrrScene, task: ShardTask) -> dict:
    """Render and write one shard (a batch task; pure in ``scene`` and ``task``).

    Returns
    -------
    dict
        ``shard``, ``file``, ``count``, ``key``, ``render_s`` (GPU and noise), ``write_s``, ``worker``.

    Raises
    ------
    glvol.errors.ValidationError
        A DRR's source lies inside the CT, or no ray of it meets the CT (named with its index and pose).
    """
    from .worker import run_gl

    t0 = time.perf_counter()
    key = task.key
    images, arrays = run_gl(_render_images, scene, task)
    t1 = time.perf_counter()
    with atomic_output(task.output) as tmp:
        np.savez(tmp, image=images, index=np.arange(task.first, task.first + task.count, dtype=np.int64),
                 task_key=np.array(key), **arrays)
    return {"shard": task.shard, "file": Path(task.output).name, "first": task.first, "count": task.count, "key": key,
            "render_s": t1 - t0, "write_s": time.perf_counter() - t1, "worker": f"{socket.gethostname()}:{os.getpid()}"}


def _stored_key(path: Path) -> str | None:
    """The task key inside a shard file, or None when it has none or is not a readable shard."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["task_key"]) if "task_key" in z.files else None
    except (OSError, ValueError, KeyError, EOFError):
        return None


@dataclass
class DatasetReport:
    """What :func:`write_dataset` did: the manifest it wrote, the batch's figures and the results of the
    tasks it ran (:func:`render_shard`'s dicts, with their times and workers)."""

    manifest: dict
    rendered: int
    skipped: int
    failures: list
    interrupted: bool
    elapsed_s: float
    path: Path
    results: list = field(default_factory=list)
    shared_s: float = 0.0

    @property
    def drrs_per_s(self) -> float:
        return self.rendered / self.elapsed_s if self.elapsed_s > 0 else float("nan")


def write_dataset(volume: AttenuationVolume, output, count: int, *, distribution: PoseDistribution = None,
                  detector: Detector = None, size_px=128, step_mm: float = None, photons: float = None, seed: int = 0,
                  shard_size: int = DEFAULT_SHARD_SIZE, poses=None, cluster=None, progress: str = "auto",
                  source: dict = None, overwrite: bool = False) -> DatasetReport:
    """Render ``count`` DRRs of ``volume`` into the folder ``output`` (module docstring).

    Parameters
    ----------
    volume : AttenuationVolume
        μ in mm⁻¹ (``AttenuationVolume.from_hu`` of a CT).
    output : path-like
        The dataset folder (created); on a remote cluster, a folder every worker can write.
    count : int
        DRRs.
    distribution : PoseDistribution, optional
        Default ``PoseDistribution()`` (box: ±20 mm, ±10°, AP view).
    detector : Detector, optional
        Default :meth:`Detector.fitting` the CT with ``size_px``.
    size_px : int or (2,) int
        Detector size when ``detector`` is not given.
    step_mm : float, mm, optional
        Sampling distance d along the rays; default the smallest voxel edge.
    photons : float, optional
        I0: Poisson noise at I0 photons per unattenuated pixel, images log-converted (Eq. 5.2). None:
        noise-free line integrals.
    seed : int
        Seed of the poses and the noise.
    shard_size : int
        DRRs per shard (and per task).
    poses : (count, 6) array, or ((count, 6), (count, 2)) arrays, optional
        Explicit poses x (and C-arm angles; default the distribution's view) instead of a distribution.
    cluster : glvol.batch.cluster.Cluster, optional
        Where to render; None: in this process.
    progress : {"auto", "bar", "lines", "quiet"}
    source : dict, optional
        What the CT is (path, downsampling), copied into the manifest.
    overwrite : bool
        Replace a dataset of another configuration in ``output`` (otherwise refused).

    Returns
    -------
    DatasetReport
    """
    from .engine import run_tasks
    from .progress import Progress

    count = validation.integer(count, "DRR dataset count", lo=1)
    shard_size = validation.integer(shard_size, "DRR dataset shard_size", lo=1)
    seed = validation.integer(seed, "DRR dataset seed", lo=0)
    photons = None if photons is None else validation.number(photons, "DRR dataset photons (I0)", lo=0.0, lo_open=True)
    distribution = PoseDistribution() if distribution is None else validation.instance(
        distribution, "pose distribution", PoseDistribution)
    scene = DrrScene.of(volume, step_mm, getattr(getattr(cluster, "spec", None), "backend", None))
    detector = Detector.fitting(volume, size_px) if detector is None else validation.instance(
        detector, "detector", Detector)
    explicit = _explicit_poses(poses, count, distribution) if poses is not None else None
    out = Path(output).absolute()
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder; give a folder for the dataset")
    check_output_path(out / MANIFEST)
    out.mkdir(parents=True, exist_ok=True)

    config = {"scene": scene.key, "step_mm": scene.step_mm, "detector": detector.to_dict(), "seed": seed,
              "photons": photons, "shard_size": shard_size,
              "distribution": distribution.to_dict() if explicit is None else {"explicit": explicit}}
    config_key = task_key("drr-dataset", config)
    _check_folder(out, config_key, overwrite)

    tasks = []
    for shard, first in enumerate(range(0, count, shard_size)):
        n = min(shard_size, count - first)
        common = dict(shard=shard, first=first, count=n, detector=detector, seed=seed, photons=photons,
                      output=str(out / SHARD_NAME.format(shard)), scene_key=scene.key, step_mm=scene.step_mm)
        if explicit is None:
            tasks.append(ShardTask(distribution=distribution, **common))
        else:
            tasks.append(ShardTask(x=explicit[0][first:first + n], angles_deg=explicit[1][first:first + n], **common))
    _remove_leftovers(out, len(tasks))
    done, todo = {}, []
    for task in tasks:
        if _stored_key(Path(task.output)) == task.key:
            done[task.shard] = {"shard": task.shard, "file": Path(task.output).name, "first": task.first,
                                "count": task.count, "key": task.key}
        else:
            todo.append(task)
    skipped = sum(d["count"] for d in done.values())

    def keep(task, result):
        done[task.shard] = {k: result[k] for k in ("shard", "file", "first", "count", "key")}

    with Progress(len(todo), "glvol drr dataset", progress, unit="shards") as bar:
        batch = run_tasks(render_shard, todo, cluster=cluster, shared=(scene,), describe=ShardTask.describe,
                          on_result=keep, progress=bar,
                          key_of=lambda t: task_key("dask-key", {"task": t.key, "output": t.output})[:24])
    rendered = sum(r["count"] for r in batch.results)
    manifest = {
        "format": DATASET_FORMAT, "complete": len(done) == len(tasks), "count": count,
        "drrs_written": sum(d["count"] for d in done.values()), "shard_size": shard_size, "config_key": config_key,
        "ct": dict(source or {}, shape=list(volume.shape), spacing_mm=list(volume.spacing),
                   object_from_voxel=volume.object_from_voxel.tolist(), sha256=scene.key),
        "detector": detector.to_dict(), "step_mm": scene.step_mm, "seed": seed,
        "poses": distribution.to_dict() if explicit is None else {"kind": "explicit"},
        "image": ("line integral d Σ μ (Eq. 5.3), noise-free" if photons is None else
                  f"log-converted X-ray −ln(N / I0), N Poisson with I0 = {photons:g} photons per unattenuated pixel"),
        "photons": photons, "fields": {k: {"shape": s, "meaning": m} for k, (s, m) in FIELDS.items()},
        "conventions": "docs/drr.md (CArm, Pose) and docs/scale.md (the dataset layout)",
        "shards": [done[k] for k in sorted(done)],
        "failures": [{**f.task, "error": f.error, "worker": f.worker} for f in batch.failures],
        "run": {"cluster": getattr(cluster, "description", "this process"), "rendered": rendered, "skipped": skipped,
                "elapsed_s": batch.elapsed_s, "ct_to_workers_s": batch.shared_s, "interrupted": batch.interrupted,
                "drrs_per_s": rendered / batch.elapsed_s if batch.elapsed_s > 0 else None},
    }
    json_text(manifest, out / MANIFEST)
    return DatasetReport(manifest, rendered, skipped, batch.failures, batch.interrupted, batch.elapsed_s,
                         out / MANIFEST, batch.results, batch.shared_s)


def _explicit_poses(poses, count: int, distribution: PoseDistribution) -> tuple:
    if isinstance(poses, tuple) and len(poses) == 2:
        x, angles = poses
    else:
        x, angles = poses, None
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (count, 6):
        raise ValidationError(f"DRR dataset poses: expected ({count}, 6) pose vectors x, got shape {x.shape}")
    angles = (np.tile(np.asarray(distribution.view_deg, dtype=np.float64), (count, 1)) if angles is None
              else np.asarray(angles, dtype=np.float64))
    if angles.shape != (count, 2):
        raise ValidationError(f"DRR dataset C-arm angles: expected ({count}, 2), got shape {angles.shape}")
    return x, angles


def _check_folder(out: Path, config_key: str, overwrite: bool) -> None:
    """Refuse a folder that holds a dataset of another configuration (unless ``overwrite``)."""
    manifest = out / MANIFEST
    if not manifest.exists():
        return
    try:
        old = json.loads(manifest.read_text())
        old_key, old_format = old.get("config_key"), old.get("format")
    except (OSError, ValueError, AttributeError):
        old_key = old_format = None
    if old_format == DATASET_FORMAT and old_key == config_key:
        return
    if not overwrite:
        raise DatasetError(f"{out} holds a DRR dataset of another configuration (CT, detector, poses, noise, seed or "
                           "shard size differ); give another --output, or --overwrite to replace it")
    for path in out.iterdir():
        if _SHARD_RE.match(path.name):
            path.unlink()


def _remove_leftovers(out: Path, shards: int) -> None:
    """Remove temp files of killed writers, and shards past the planned ones (a smaller --count)."""
    for path in out.iterdir():
        m = _SHARD_RE.match(path.name)
        if _TEMP_RE.match(path.name) or (m and int(m.group(1)) >= shards):
            path.unlink()


# ---- reading ------------------------------------------------------------------------------------


def load_manifest(directory) -> dict:
    """The manifest of a dataset folder (``manifest.json``).

    Raises
    ------
    DatasetError
        No manifest, or not a glvol DRR dataset.
    """
    path = Path(directory) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{directory}: no {MANIFEST}; not a DRR dataset folder (glvol drr dataset writes one)") \
            from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not readable as JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != DATASET_FORMAT:
        raise DatasetError(f"{path}: format {manifest.get('format') if isinstance(manifest, dict) else None!r}, "
                           f"expected {DATASET_FORMAT!r}")
    return manifest


def read_shards(directory, fields=None):
    """Yield each shard of a dataset folder as a dict of arrays (n DRRs first), in order.

    Parameters
    ----------
    directory : path-like
    fields : sequence of str, optional
        Arrays to read (:data:`FIELDS`); default all.
    """
    yield from _read_listed(directory, load_manifest(directory)["shards"], _field_names(fields))


def _field_names(fields) -> list:
    return list(FIELDS) if fields is None else [validation.choice(f, "dataset field", list(FIELDS)) for f in fields]


def read_dataset(directory, fields=None, shuffle: bool = False, seed: int = 0):
    """Yield the DRRs of a dataset folder one by one: dicts of :data:`FIELDS` (one DRR's arrays).

    Parameters
    ----------
    directory : path-like
    fields : sequence of str, optional
        Default all.
    shuffle : bool
        Shards in a random order and the DRRs of each in a random order (``seed``), as a training
        loop that reads shard by shard shuffles.
    seed : int
    """
    manifest = load_manifest(directory)
    order = np.arange(len(manifest["shards"]))
    rng = np.random.default_rng(seed)
    if shuffle:
        rng.shuffle(order)
    names = _field_names(fields)
    shards = manifest["shards"]
    for k in order:
        for arrays in _read_listed(directory, [shards[k]], names):
            n = len(arrays[names[0]])
            rows = rng.permutation(n) if shuffle else range(n)
            for r in rows:
                yield {name: arrays[name][r] for name in names}


def _read_listed(directory, shards, names):
    for shard in shards:
        path = Path(directory) / shard["file"]
        try:
            with np.load(path, allow_pickle=False) as z:
                yield {name: z[name] for name in names}
        except FileNotFoundError:
            raise DatasetError(f"{path}: listed in the manifest but missing") from None
