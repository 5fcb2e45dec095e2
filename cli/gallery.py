"""``glvol gallery``: transfer-function galleries (thesis Ch. 8), a thin layer over :mod:`glvol.gallery`.

``glvol gallery DATA... -o DIR`` builds the static page; ``glvol gallery serve DIR`` serves it
with rendering on demand. (``serve`` as the first DATA selects the server: a dataset or file
called ``serve`` is given as ``./serve``.)
"""
from __future__ import annotations

import sys


def add_parser(sub, number, backend_arg) -> None:
    """Declare ``glvol gallery`` on the top-level subparsers ``sub``."""
    from glvol.gallery.build import MAX_PAIRS

    p = sub.add_parser("gallery", help="transfer-function gallery (thesis Ch. 8): glvol gallery DATA... -o DIR, "
                                       "or glvol gallery serve DIR [--port N] [--host H]",
                       description="Build a gallery: analyse DATA (dataset names from glvol datasets, or volume "
                                   "files), render a thumbnail per TF found and per useful AND/OR pair, write a "
                                   "static page. Or serve one: glvol gallery serve DIR.")
    p.add_argument("data", nargs="+", metavar="DATA", help="volumes (dataset names or files); or: serve DIR")
    p.add_argument("-o", "--output", metavar="DIR", help="build: the gallery folder (created or replaced)")
    p.add_argument("--size", type=number(int, lo=16, hi=1024), default=128, help="build: thumbnail edge, px (default 128)")
    p.add_argument("--step-factor", type=number(float, lo=0.0, lo_open=True), default=1.0,
                   help="build: sampling step in units of the smallest voxel edge (default 1)")
    p.add_argument("--max-pairs", type=number(int, lo=0), default=MAX_PAIRS,
                   help=f"build: structure pairs tested for AND/OR at most (default {MAX_PAIRS})")
    p.add_argument("--opacity", type=number(float, lo=0.0, hi=1.0, lo_open=True), default=0.5,
                   help="build: plateau opacity of the initial TFs (default 0.5)")
    p.add_argument("--no-progress", action="store_true", help="build: no progress bar")
    p.add_argument("--host", default="127.0.0.1", help="serve: interface (default 127.0.0.1, loopback only)")
    p.add_argument("--port", type=number(int, lo=0, hi=65535), default=8000, help="serve: port (default 8000; 0: any free)")
    from cli.batch import add_cluster_args

    add_cluster_args(p, number, "none: the thumbnails one after the other in this process")  # build only
    backend_arg(p)
    p.set_defaults(func=cmd_gallery)


def cmd_gallery(args):
    from glvol.errors import GlvolError

    if args.data[0] == "serve":
        if len(args.data) != 2:
            raise GlvolError("gallery serve: give one gallery folder: glvol gallery serve DIR")
        if args.output:
            raise GlvolError("gallery serve: -o is for building; serve reads DIR")
        if args.workers is not None or args.scheduler or args.scheduler_file:
            raise GlvolError("gallery serve: --workers/--scheduler/--scheduler-file are for building; serve renders "
                             "in this process")
        return _serve(args)
    if not args.output:
        raise GlvolError("gallery: give the output folder: glvol gallery DATA... -o DIR")
    from glvol.gallery import build_gallery

    log = lambda line: print(f"glvol: {line}", file=sys.stderr)  # noqa: E731
    kwargs = dict(size=args.size, step_factor=args.step_factor, max_pairs=args.max_pairs, opacity=args.opacity,
                  backend=args.backend, progress=not (args.no_progress or args.quiet), log=log)
    if args.workers is None and not (args.scheduler or args.scheduler_file):
        g = build_gallery(args.data, args.output, **kwargs)
    else:  # the thumbnails as Dask tasks (glvol.batch.gallery_tasks, docs/scale.md)
        from cli.batch import INTERRUPTED, cluster_spec
        from glvol.batch.cluster import note, open_cluster

        try:
            with open_cluster(cluster_spec(args)) as cluster:
                note(f"gallery: {cluster.description}", args.quiet)
                g = build_gallery(args.data, args.output, cluster=cluster, **kwargs)
        except KeyboardInterrupt:  # the gallery is written all or nothing: nothing was
            print("glvol: interrupted; nothing written", file=sys.stderr)
            return INTERRUPTED
    for m in g.messages:
        print(f"glvol: gallery: {m}", file=sys.stderr)
    t = g.timings
    kinds = {k: sum(e.kind == k for e in g.entries) for k in ("initial", "or", "and")}
    print(f"glvol: gallery of {len(g.entries)} thumbnails ({kinds['initial']} initial, {kinds['or']} OR, "
          f"{kinds['and']} AND; {len(g.dropped)} combinations dropped) in {t['total_s']:.1f} s: load "
          f"{t['load_s']:.1f} s, analysis {t['analysis_s']:.1f} s, rendering {t['render_s']:.1f} s, writing "
          f"{t['write_s']:.1f} s -> {g.directory / 'index.html'}", file=sys.stderr)
    return 0


def _serve(args):
    from glvol.gallery import GalleryServer
    from glvol.gallery.server import is_loopback

    if not is_loopback(args.host):
        print(f"glvol: warning: gallery serve: listening on {args.host}, not loopback: anyone who can reach it "
              "can use this machine's renderer", file=sys.stderr)
    server = GalleryServer(args.data[1], host=args.host, port=args.port, backend=args.backend)
    print(f"glvol: gallery serve: {server.url} (Ctrl-C stops)", file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("glvol: gallery serve: stopped", file=sys.stderr)
    finally:
        server.close()
    return 0
