"""``glvol gallery DATA... -o DIR``: analyse volumes, render a thumbnail per TF found, write the page.

Steps (thesis 8.1-8.2): each volume is analysed (:func:`glvol.tf.analyze`, α-histogram and
partial range histograms); each structure's initial TF is a thumbnail; for two or more volumes
on one grid (registered and resampled), every pair of structures of two volumes is combined by
AND and by OR (:meth:`glvol.tf.SeparableTF.from_ranges`) and kept when the homogeneity test
passes (:func:`glvol.tf.homogeneity`), else listed with the test's reason. Every thumbnail is
rendered with the fragment-list renderer from one view that frames all the volumes.

The folder written, all or nothing (built beside DIR, then swapped in):

=====================  ==============================================================
``index.html``         the page (with ``gallery.css``, ``gallery.js``; no network)
``gallery-data.js``    the gallery as ``window.GALLERY = {...}`` (works from file://)
``gallery.json``       the same data (what ``glvol gallery serve`` reads)
``mode.js``            ``window.GLVOL_SERVER = false`` (the server answers ``true``)
``thumbs/ID.png``      the thumbnails
``tf/ID.json``         the entry's ``[transfer_functions]`` tables, as JSON
``scenes/ID.toml``     a scene file ``glvol render`` renders to the thumbnail
``volumes/``           derived volumes (none now: AND entries are an AND group of the sources' leaves)
``contact_sheet.png``  every thumbnail with its label
=====================  ==============================================================
"""
from __future__ import annotations

import datetime
import json
import os
import re
import shutil
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .. import validation
from ..errors import GlvolError, ValidationError
from .model import (AZIMUTH, ELEVATION, MAX_SIZE, MIN_SIZE, Entry, Layer, Source, View, replace_name,
                    scene_text, view_camera, volume_bounds)
from .render import render_layers

FORMAT = "glvol.gallery/1"
#: Page assets copied from the package (glvol/gallery/static/).
ASSETS = ("index.html", "gallery.css", "gallery.js")
#: Pairs of structures tested for AND/OR at most by default (each test reads every voxel once or twice).
MAX_PAIRS = 12


@dataclass
class Gallery:
    """A built gallery: what :func:`build_gallery` wrote and measured."""

    directory: Path
    entries: list
    dropped: list
    messages: list
    timings: dict = field(default_factory=dict)


def load_source(text: str, taken=()):
    """A gallery volume from a dataset name (``glvol datasets``) or a volume file: (Source, Volume)."""
    from .. import datasets
    from ..io import load_volume

    if text in datasets.names("volume"):
        volume, table, stem = datasets.volume(text), {"dataset": text}, text
    elif Path(text).exists():
        volume, table = load_volume(text), {"path": str(Path(text).resolve())}
        stem = Path(text).name.split(".")[0] or "volume"
    else:
        raise GlvolError(f"gallery: {text!r} is neither a volume dataset ({', '.join(datasets.names('volume'))}) "
                         "nor an existing volume file")
    name = re.sub(r"[^A-Za-z0-9_-]", "_", stem)
    base, k = name, 2
    while name in taken:
        name, k = f"{base}_{k}", k + 1
    return Source(name, table), volume


def _same_grid(a, b) -> bool:
    return a.shape == b.shape and np.allclose(a.object_from_voxel, b.object_from_voxel, atol=1e-4)


@dataclass
class Plan:
    """What the analysis of a gallery's volumes gives, before any rendering (:func:`plan_gallery`).

    ``volumes`` maps every layer's volume name (sources and AND entries' derived volumes) to its
    Volume; ``derived`` names the derived ones; ``analyses`` maps source names to their Analysis.
    """

    sources: list
    volumes: dict
    derived: dict
    analyses: dict
    entries: list
    dropped: list
    messages: list
    seconds: float


def plan_gallery(sources, max_pairs: int = MAX_PAIRS, opacity: float = 0.5, log=None) -> Plan:
    """Analyse loaded volumes (``sources``: (Source, Volume) pairs) into a gallery's entries (module docstring)."""
    from ..tf import SeparableTF, analyze, homogeneity

    log = log or (lambda line: None)
    max_pairs = validation.integer(max_pairs, "gallery max_pairs", lo=0)
    t0 = time.perf_counter()
    volumes = {s.name: v for s, v in sources}
    sources = [s for s, _ in sources]
    entries, dropped, messages, analyses = [], [], [], {}
    for s in sources:
        a = analyze(volumes[s.name])
        analyses[s.name] = a
        log(a.summary().replace(a.volume_name, s.name, 1))
        if not a.found:
            messages.append(f"{s.name}: {a.message}")
        for i, (r, tf) in enumerate(zip(a.structures, a.transfer_functions(opacity=opacity))):
            tf = replace_name(tf, f"{s.name}_{i}")
            entries.append(Entry(tf.name, f"{s.name} [{r.lo:g}, {r.hi:g})", "initial", (Layer(s.name, tf),),
                                 r.describe(), tuple(tf.points[1, 1:4])))

    derived = {}
    pairs = [(i, j) for i in range(len(sources)) for j in range(i + 1, len(sources))]
    off_grid = [(sources[i].name, sources[j].name) for i, j in pairs
                if not _same_grid(volumes[sources[i].name], volumes[sources[j].name])]
    for a_name, b_name in off_grid:
        messages.append(f"{a_name} and {b_name} are not on one grid (shape and affine): no AND/OR pairs of them "
                        "(resample one onto the other first)")
    candidates = []
    for i, j in pairs:
        sa, sb = sources[i], sources[j]
        if (sa.name, sb.name) in off_grid:
            continue
        for ia, ra in enumerate(analyses[sa.name].structures):
            for ib, rb in enumerate(analyses[sb.name].structures):
                candidates.append((ra.confidence * rb.confidence, sa, ia, ra, sb, ib, rb))
    candidates.sort(key=lambda c: -c[0])
    if len(candidates) > max_pairs:
        messages.append(f"{len(candidates)} structure pairs, tested the {max_pairs} most confident for AND/OR "
                        f"(max_pairs; {len(candidates) - max_pairs} skipped)")
    for _, sa, ia, ra, sb, ib, rb in candidates[:max_pairs]:
        vols = [volumes[sa.name], volumes[sb.name]]
        widths = [analyses[sa.name].binning.width, analyses[sb.name].binning.width]
        for mode in ("and", "or"):
            eid = f"{sa.name}_{ia}_{mode}_{sb.name}_{ib}"
            sep = SeparableTF.from_ranges([ra, rb], widths, mode=mode, opacity=opacity, name=eid)
            verdict = homogeneity(sep, vols)
            label = f"{sa.name} [{ra.lo:g}, {ra.hi:g}) {mode.upper()} {sb.name} [{rb.lo:g}, {rb.hi:g})"
            if not verdict.passed:
                dropped.append({"id": eid, "label": label, "reason": verdict.reason})
                log(f"dropped: {verdict.reason}")
                continue
            if mode == "or":
                layers = (Layer(sa.name, sep.transfer_functions[0]), Layer(sb.name, sep.transfer_functions[1]))
            else:  # one AND group: the ray kernel's colour test per sample (glsl/lib/separable_tf.glsl)
                layers = (Layer(sa.name, sep.transfer_functions[0], eid, sep.similarity),
                          Layer(sb.name, sep.transfer_functions[1], eid, sep.similarity))
            entries.append(Entry(eid, label, mode, layers, verdict.reason,
                                 tuple(sep.transfer_functions[0].points[1, 1:4])))
    return Plan(sources, volumes, derived, analyses, entries, dropped, messages, time.perf_counter() - t0)


def build_gallery(data, out_dir, size: int = 128, step_factor: float = 1.0, max_pairs: int = MAX_PAIRS,
                  opacity: float = 0.5, backend: str = None, progress: bool = True, log=None,
                  cluster=None) -> Gallery:
    """Analyse ``data`` (dataset names or volume files), render the thumbnails and write the gallery to ``out_dir``.

    Parameters
    ----------
    data : sequence of str
    out_dir : path
        Created, or replaced when it holds a gallery already (``gallery.json``); any other existing
        folder is refused.
    size : int, pixels
        Thumbnail edge.
    step_factor : float
        The renderer's sampling step (units of the smallest voxel edge).
    max_pairs : int >= 0
        Structure pairs tested for AND / OR at most (the most confident first); the rest are listed as skipped.
    opacity : float in (0, 1]
        Plateau opacity of the initial TFs.
    progress : bool
        A tqdm progress bar on stderr while rendering.
    log : callable(str), optional
        Receives one line per analysed volume and dropped combination (default: nothing).
    cluster : glvol.batch.cluster.Cluster, optional
        Render the thumbnails as batch tasks there (:mod:`glvol.batch.gallery_tasks`; the same files);
        default: in this process, one after the other.
    """
    if isinstance(data, (str, bytes)) or not data:
        raise ValidationError("gallery: give one or more volumes (dataset names or files)")
    size = validation.integer(size, "gallery thumbnail size", lo=MIN_SIZE, hi=MAX_SIZE)
    step_factor = validation.number(step_factor, "gallery step_factor", lo=0.0, lo_open=True)
    max_pairs = validation.integer(max_pairs, "gallery max_pairs", lo=0)
    out = Path(out_dir)
    _check_target(out)
    t_start = time.perf_counter()
    loaded = []
    for text in data:
        loaded.append(load_source(text, [s.name for s, _ in loaded]))
    t_loaded = time.perf_counter()
    plan = plan_gallery(loaded, max_pairs=max_pairs, opacity=opacity, log=log)
    sources, volumes, derived, analyses = plan.sources, plan.volumes, plan.derived, plan.analyses
    entries, dropped, messages = plan.entries, plan.dropped, plan.messages
    t_analysed = time.perf_counter()

    bounds = volume_bounds([volumes[s.name] for s in sources])
    camera = view_camera(bounds, View(entries=("-",), size=size, step_factor=step_factor))
    tables = {s.name: s.table for s in sources}
    tables.update({name: {"path": str((out / "volumes" / f"{name}.nii.gz").resolve())} for name in derived})
    images, render_log = {}, []
    if cluster is not None:  # thumbnails as Dask tasks (docs/scale.md)
        from ..batch.gallery_tasks import render_thumbnails

        images, render_log = render_thumbnails(entries, volumes, camera, step_factor, cluster=cluster,
                                               backend=backend, progress="auto" if progress else "quiet")
    else:
        for e in _progress(entries, progress):
            image, lines = render_layers(e.layers, volumes, camera, step_factor, backend=backend)
            images[e.id] = image
            render_log += [f"{e.id}: {line}" for line in lines]
    t_rendered = time.perf_counter()

    data_json = {
        "format": FORMAT,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "sources": [{"name": s.name, "table": s.table, "shape": list(volumes[s.name].shape),
                     "spacing": list(volumes[s.name].spacing), "summary": analyses[s.name].summary(),
                     "found": analyses[s.name].found, "message": analyses[s.name].message} for s in sources],
        "derived": {name: f"volumes/{name}.nii.gz" for name in derived},
        "entries": [{**e.to_json(), "thumbnail": f"thumbs/{e.id}.png", "scene": f"scenes/{e.id}.toml",
                     "tf": f"tf/{e.id}.json"} for e in entries],
        "dropped": dropped,
        "messages": messages + render_log,
        "view": {"size": size, "step_factor": step_factor, "azimuth": AZIMUTH, "elevation": ELEVATION},
        "bounds": bounds.tolist(),
    }
    timings = {"load_s": t_loaded - t_start, "analysis_s": t_analysed - t_loaded, "render_s": t_rendered - t_analysed}
    _write(out, data_json, entries, images, derived, tables, camera, step_factor)
    timings["write_s"] = time.perf_counter() - t_rendered
    timings["total_s"] = time.perf_counter() - t_start
    return Gallery(out, entries, dropped, messages + render_log, timings)


def _progress(entries, enabled: bool):
    if not enabled:
        return entries
    from tqdm import tqdm

    return tqdm(entries, desc="glvol gallery: rendering", unit="thumbnail", file=sys.stderr)


def _check_target(out: Path):
    if out.exists() and not out.is_dir():
        raise GlvolError(f"gallery: {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "gallery.json").is_file():
        raise GlvolError(f"gallery: {out} exists and is not a glvol gallery (no gallery.json); choose another -o")
    if not out.parent.exists():
        raise GlvolError(f"gallery: the folder {out.parent} of {out} does not exist")


def _write(out: Path, data_json, entries, images, derived, tables, camera, step_factor):
    """Everything into a temp folder beside ``out``, then swapped in (a failure leaves ``out`` as it was)."""
    from ..imageio import write_image
    from ..io import save_volume
    from ..tf import scene_table

    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for sub in ("thumbs", "tf", "scenes", "volumes"):
            (tmp / sub).mkdir(parents=True)
        static = resources.files("glvol.gallery") / "static"
        for name in ASSETS:
            (tmp / name).write_bytes((static / name).read_bytes())
        (tmp / "mode.js").write_text("window.GLVOL_SERVER = false;\n")
        text = json.dumps(data_json, indent=1)
        (tmp / "gallery.json").write_text(text)
        (tmp / "gallery-data.js").write_text(f"window.GALLERY = {text};\n")
        for name, volume in derived.items():
            save_volume(volume, tmp / "volumes" / f"{name}.nii.gz")
        for e in entries:
            write_image(tmp / "thumbs" / f"{e.id}.png", images[e.id])
            (tmp / "tf" / f"{e.id}.json").write_text(json.dumps(
                {"transfer_functions": {l.tf.name: scene_table(l.tf) for l in e.layers}}, indent=1))
            (tmp / "scenes" / f"{e.id}.toml").write_text(scene_text(e.layers, tables, camera, step_factor, e.id))
        contact_sheet(tmp / "contact_sheet.png", [(e.id if e.kind != "initial" else e.label, images[e.id])
                                                  for e in entries])
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    except OSError as exc:
        raise GlvolError(f"gallery: cannot write {out}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def contact_sheet(path, items, columns: int = None):
    """A PNG of the thumbnails ``items`` ((label, (H, W, 4) premultiplied RGBA)) in a grid, each labelled below."""
    from PIL import Image, ImageDraw

    from ..imageio import over_background

    if not items:
        sheet = Image.new("RGB", (320, 24), (24, 24, 24))
        ImageDraw.Draw(sheet).text((4, 6), "no structure found: no thumbnails", fill=(230, 230, 230))
        sheet.save(path)
        return
    h, w = items[0][1].shape[:2]
    columns = columns or int(np.ceil(np.sqrt(len(items))))
    rows = int(np.ceil(len(items) / columns))
    label_h = 14
    sheet = Image.new("RGB", (columns * (w + 4) + 4, rows * (h + label_h + 4) + 4), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    for k, (label, image) in enumerate(items):
        x, y = 4 + (k % columns) * (w + 4), 4 + (k // columns) * (h + label_h + 4)
        rgb = np.clip(over_background(image, np.zeros(3)) * 255 + 0.5, 0, 255).astype(np.uint8)
        sheet.paste(Image.fromarray(rgb[..., :3]), (x, y))
        draw.text((x + 1, y + h + 1), label[: max(4, w // 6)], fill=(230, 230, 230))
    sheet.save(path)
