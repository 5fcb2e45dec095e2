"""Batch commands on Dask (docs/scale.md): ``glvol drr dataset``, and the cluster flags other commands share.

``add_cluster_args`` declares ``--workers``, ``--scheduler``, ``--scheduler-file`` and ``--quiet``;
``cluster_spec`` turns them into a :class:`glvol.batch.cluster.ClusterSpec`. Exit codes of a batch:
0 all tasks done, 1 some tasks failed (each named on stderr; the rest is kept), 2 a usage or input
error, 130 Ctrl-C or SIGTERM (what was done is kept; the same command resumes).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

#: Exit code after Ctrl-C (128 + SIGINT, as a shell reports it).
INTERRUPTED = 130
#: Exit code when some tasks of a batch failed (the others' results are kept).
TASKS_FAILED = 1


def _floats(n: int, what: str):
    """An argparse ``type``: one number (used for all ``n``) or ``n`` comma-separated finite numbers."""

    def parse(text: str) -> tuple:
        import math

        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) == 1:
            values = values * n
        if len(values) != n or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected {what}: one number or {n} separated by commas, got {text!r}")
        return tuple(values)

    parse.__name__ = what
    return parse


def _factors(text: str) -> tuple:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) == 1:
        values = values * 3
    if len(values) != 3 or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected F or FX,FY,FZ (integers >= 1), got {text!r}")
    return tuple(values)


def add_cluster_args(p, number, workers_default_text: str = "one per core") -> None:
    """The flags of where a batch runs, and of its progress."""
    group = p.add_argument_group("where it runs (Dask distributed, docs/scale.md)")
    group.add_argument("--workers", type=number(int, lo=0), metavar="N",
                       help=f"local Dask worker processes, each with LP_NUM_THREADS = cores // N (default "
                            f"{workers_default_text}); 0 runs the tasks in this process, without Dask")
    group.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use the workers of a running Dask scheduler")
    group.add_argument("--scheduler-file", metavar="PATH", help="use the scheduler of a Dask scheduler file")
    group.add_argument("--gpus-per-node", type=number(int, lo=1), metavar="G",
                       help="worker i of a node renders on EGL device i mod G (default: the node's hardware EGL "
                            "devices when there are two or more, else the default device; glvol info lists them)")
    group.add_argument("--quiet", action="store_true", help="no progress output (failures are still reported)")


def cluster_spec(args, workers_default=None):
    """The :class:`ClusterSpec` of the flags of :func:`add_cluster_args` (``workers_default`` when --workers is
    not given and no scheduler is)."""
    from glvol.batch.cluster import ClusterSpec

    workers = args.workers
    if workers is None and not (args.scheduler or args.scheduler_file):
        workers = workers_default
    return ClusterSpec(workers=workers, scheduler=args.scheduler, scheduler_file=args.scheduler_file,
                       backend=getattr(args, "backend", None), gpus_per_node=getattr(args, "gpus_per_node", None))


def add_parser(sub, number, backend_arg) -> None:
    """Declare ``glvol drr`` and its batch subcommands on the top-level subparsers ``sub``."""
    from glvol.batch.drr_dataset import DEFAULT_SHARD_SIZE, DISTRIBUTIONS

    p = sub.add_parser("drr", help="DRR batch work on Dask: glvol drr dataset (training sets with known poses)")
    actions = p.add_subparsers(dest="drr_command", required=True)
    q = actions.add_parser("dataset", help="N DRRs of a CT at poses from a distribution, with ground-truth pose, "
                                           "projection matrix and camera, as .npz shards and a manifest")
    q.add_argument("ct", help="CT in HU: a volume file glvol reads (glvol info FILE), a DICOM folder, or an installed "
                              "dataset name (glvol datasets), e.g. chest_ct")
    q.add_argument("-o", "--output", required=True, metavar="DIR", help="dataset folder: shard-NNNNN.npz, manifest.json")
    q.add_argument("--count", type=number(int, lo=1), required=True, help="DRRs")
    q.add_argument("--size", type=number(int, lo=1), default=128, help="detector pixels a side (default 128)")
    q.add_argument("--downsample", type=_factors, default=(1, 1, 1), metavar="F[,F,F]",
                   help="block-average the CT by these factors first (default 1: as it is)")
    q.add_argument("--step", type=number(float, lo=0.0, lo_open=True), metavar="MM",
                   help="sampling distance along the rays (default the smallest voxel edge)")
    poses = q.add_argument_group("poses (about the CT box centre at the isocentre)")
    poses.add_argument("--distribution", choices=DISTRIBUTIONS, default="box",
                       help="box: uniform translations and rotations, one C-arm view; carm: the same jitter and C-arm "
                            "angles uniform in --primary x --secondary (default box)")
    poses.add_argument("--translation", type=_floats(3, "MM"), default=(20.0,) * 3, metavar="MM[,MM,MM]",
                       help="t_x, t_y, t_z uniform in +-MM (default 20)")
    poses.add_argument("--rotation", type=_floats(3, "DEG"), default=(10.0,) * 3, metavar="DEG[,DEG,DEG]",
                       help="phi, theta, psi uniform in +-DEG (default 10)")
    poses.add_argument("--view", type=_floats(2, "PRIMARY,SECONDARY"), default=(0.0, 0.0), metavar="P,S",
                       help="box: the C-arm's primary and secondary angle in degrees (default 0,0: AP)")
    poses.add_argument("--primary", type=_floats(2, "LO,HI"), default=(-90.0, 90.0), metavar="LO,HI",
                       help="carm: primary angle range, degrees (default -90,90)")
    poses.add_argument("--secondary", type=_floats(2, "LO,HI"), default=(-30.0, 30.0), metavar="LO,HI",
                       help="carm: secondary angle range, degrees (default -30,30)")
    poses.add_argument("--seed", type=number(int, lo=0), default=0, help="seed of the poses and the noise (default 0)")
    image = q.add_argument_group("images")
    image.add_argument("--photons", type=number(float, lo=0.0, lo_open=True), metavar="I0",
                       help="Poisson noise at I0 photons per unattenuated pixel, log-converted (Eq. 5.2); default "
                            "none: noise-free line integrals")
    image.add_argument("--sdd", type=number(float, lo=0.0, lo_open=True), default=1000.0,
                       help="source-detector distance, mm (default 1000)")
    image.add_argument("--sid", type=number(float, lo=0.0, lo_open=True), default=750.0,
                       help="source-isocentre distance, mm (default 750)")
    q.add_argument("--shard-size", type=number(int, lo=1), default=DEFAULT_SHARD_SIZE,
                   help=f"DRRs per shard file and per task (default {DEFAULT_SHARD_SIZE})")
    q.add_argument("--overwrite", action="store_true", help="replace a dataset of another configuration in DIR")
    add_cluster_args(q, number)
    backend_arg(q)
    q.set_defaults(func=cmd_dataset)


def load_ct(text: str, downsample=(1, 1, 1)):
    """(AttenuationVolume, source dict) of a CT argument: a volume path, or an installed dataset's name."""
    from glvol import datasets, io
    from glvol.drr import AttenuationVolume
    from glvol.errors import ValidationError

    if Path(text).exists():
        volume, source = io.load_volume(text), {"path": str(Path(text).absolute())}
    elif text in datasets.names("volume"):
        volume, source = datasets.volume(text), {"dataset": text, "path": str(datasets.path(text))}
    else:
        raise ValidationError(f"CT {text!r}: no such file or folder, and not a volume dataset "
                              f"({', '.join(datasets.names('volume'))}; glvol datasets says which are installed)")
    mu = AttenuationVolume.from_hu(volume)
    if tuple(downsample) != (1, 1, 1):
        mu = mu.downsampled(tuple(downsample))
    return mu, dict(source, downsample=list(downsample), hu_shape=list(volume.shape))


def _stop(signum, frame):
    raise KeyboardInterrupt


def cmd_dataset(args):
    """``glvol drr dataset``; SIGTERM (a batch system's stop: preemption, scancel) is a Ctrl-C here."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _stop) if main_thread else None
    try:
        return _dataset(args)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def _dataset(args):
    from glvol.batch.cluster import note, open_cluster
    from glvol.batch.drr_dataset import Detector, PoseDistribution, write_dataset

    quiet = args.quiet
    distribution = PoseDistribution(args.distribution, args.translation, args.rotation, args.view, args.primary,
                                    args.secondary)
    spec = cluster_spec(args)
    try:
        with open_cluster(spec) as cluster:  # first: an unreachable scheduler fails before the CT is read
            note(cluster.description, quiet)
            renderers = sorted({f"{i['renderer']} ({i['backend']} device {i['device']}, "
                                f"LP_NUM_THREADS={i['LP_NUM_THREADS']})"
                                for i in cluster.worker_info()})  # a worker without OpenGL fails here
            note(f"workers' OpenGL: {'; '.join(renderers)}", quiet)
            t0 = time.perf_counter()
            volume, source = load_ct(args.ct, args.downsample)
            detector = Detector.fitting(volume, args.size, args.sdd, args.sid)
            note(f"drr dataset: CT {volume.shape} at {', '.join(f'{s:.3g}' for s in volume.spacing)} mm, {args.count} "
                 f"DRRs at {args.size}x{args.size}, {args.distribution} poses, seed {args.seed} "
                 f"({time.perf_counter() - t0:.1f} s to load)", quiet)
            report = write_dataset(volume, args.output, args.count, distribution=distribution, detector=detector,
                                   step_mm=args.step, photons=args.photons, seed=args.seed, shard_size=args.shard_size,
                                   cluster=cluster, progress="quiet" if quiet else "auto", source=source,
                                   overwrite=args.overwrite)
    except KeyboardInterrupt:  # before the batch started or while the cluster closed: nothing half-written
        print("glvol: interrupted", file=sys.stderr)
        return INTERRUPTED
    m = report.manifest
    for failure in report.failures:
        print(f"glvol: error: {failure.line()}", file=sys.stderr)
    if report.interrupted:
        print(f"glvol: interrupted: {m['drrs_written']} of {m['count']} DRRs kept in {report.path.parent}; run the "
              "same command again to finish", file=sys.stderr)
        return INTERRUPTED
    note(f"drr dataset: {m['drrs_written']} of {m['count']} DRRs in {len(m['shards'])} shards ({report.rendered} "
         f"rendered, {report.skipped} already there) in {report.elapsed_s:.1f} s = {report.drrs_per_s:.1f} DRRs/s -> "
         f"{report.path}", quiet)
    if report.failures:
        print(f"glvol: error: {len(report.failures)} shard(s) failed (listed above and in the manifest); the rest is "
              "kept, a rerun retries only them", file=sys.stderr)
        return TASKS_FAILED
    return 0
