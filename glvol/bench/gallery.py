"""``glvol bench gallery``: TF galleries (thesis 8.2): build time, thumbnail accuracy against time, and
how close the gallery gets to reference images made with hand-built TFs.

Sections
--------
``build``
    ``glvol gallery`` per case, split into load, analysis (α-histogram, PRH, the AND/OR
    homogeneity tests) and rendering; median of the runs.
``accuracy``
    One thumbnail (the bone of the chest CT) at each thumbnail size and step factor: render time
    (median) and the average pixel difference against a reference at step factor 0.25 (sizes:
    upsampled to the largest size's reference).
``evaluation``
    The thesis measured the pixel difference between a user's result and a reference image; here
    the "user" is a search. For each reference render (hand-built TFs: chest CT bone + vessels,
    head CT skull + skin, MNI T1 AND grey-matter map, CGAL liver lesion + liver): the best single
    thumbnail as it is; recoloured to the reference's mean colour (the page's colour picker: one
    colour for the whole combination, one more action); the best combination of up to three
    thumbnails (greedy: add the one that lowers the difference most, among the best
    ``combine_from``; in the thumbnails' own colours and recoloured, the closer reported, so it
    is never farther than the best thumbnail); then the opacity slider (scales 0.25-4) on it;
    the renderer's presets; random
    trapezoid TFs (as many as the gallery has thumbnails, at most the tier's count); an empty
    image (the floor). Ranked by the RGB difference (over black) as % of full scale averaged over
    pixels and channels, the thesis's measure; the alpha-channel difference (the silhouette) is
    reported beside it. ``actions``: thumbnails picked + the combination's render + colour and
    opacity adjustments.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..gallery.build import load_source, plan_gallery
from ..gallery.model import Layer, View, adjusted, and_volume, union_tf, view_camera, volume_bounds
from ..gallery.render import render_layers
from ..scene.transfer import TransferFunction
from .report import pyplot, save_figure

TIERS = {
    "quick": {"size": 32, "runs": 2, "sizes": (16, 32), "steps": (0.5, 1.0, 2.0), "ref_step": 0.25,
              "max_pairs": 4, "random": 4, "combine_from": 4},
    "default": {"size": 128, "runs": 2, "sizes": (32, 64, 128, 256), "steps": (0.25, 0.5, 1.0, 2.0, 4.0),
                "ref_step": 0.25, "max_pairs": 12, "random": 8, "combine_from": 6},
    "full": {"size": 128, "runs": 3, "sizes": (32, 64, 128, 256), "steps": (0.25, 0.5, 1.0, 2.0, 4.0),
             "ref_step": 0.125, "max_pairs": 12, "random": 16, "combine_from": 8},
}
#: Opacity scales the evaluation's search tries on its best combination (the page's opacity slider).
OPACITY_SCALES = (0.25, 0.5, 1.0, 2.0, 4.0)
IVORY, RED, SKIN, TAN = (1.0, 0.95, 0.85), (0.85, 0.15, 0.1), (0.95, 0.75, 0.6), (0.8, 0.6, 0.45)


def trapezoid(lo, p0, p1, hi, color, alpha, name):
    return TransferFunction(np.array([[lo, *color, 0.0], [p0, *color, alpha], [p1, *color, alpha],
                                      [hi, *color, 0.0]]), name=name)


@dataclass
class Case:
    """A reference: the volumes (dataset names, or phantom loaders for --quick) and its hand-built layers."""

    name: str
    data: tuple
    reference: object  # callable(volumes dict) -> (layers, extra volumes dict)


def _chest(v):
    return [Layer("chest_ct", trapezoid(300, 450, 1400, 1600, IVORY, 0.6, "bone")),
            Layer("chest_ct", trapezoid(150, 200, 280, 300, RED, 0.15, "vessels"))], {}


def _head(v):
    return [Layer("head_ct", trapezoid(350, 500, 1800, 2000, IVORY, 0.6, "skull")),
            Layer("head_ct", trapezoid(-300, -150, -60, 0, SKIN, 0.1, "skin"))], {}


def _mni(v):
    from ..tf import SeparableTF

    t1, gm = list(v)[:2]
    sep = SeparableTF([trapezoid(110, 130, 190, 210, TAN, 0.5, "t1_gm"),
                       trapezoid(100, 150, 255, 256, TAN, 0.5, "map_gm")], "and")
    volume, tf = and_volume(sep, [v[t1], v[gm]], "reference_and")
    return [Layer("reference_and", tf)], {"reference_and": volume}


def _liver(v):
    name = list(v)[0]
    return [Layer(name, trapezoid(80, 83, 87, 90, RED, 0.9, "lesion")),
            Layer(name, trapezoid(200, 245, 256, 260, TAN, 0.08, "liver"))], {}


CASES = [Case("chest_ct", ("chest_ct",), _chest), Case("head_ct", ("head_ct",), _head),
         Case("mni_t1+gm", ("mni_t1", "mni_gm"), _mni), Case("liver", ("liver",), _liver)]


def _quick_sources():
    """Small phantoms standing in for the datasets (--quick): the same names, so the same references."""
    from ..gallery.model import Source
    from ..phantoms import anatomy
    from ..scene.volume import Volume

    made = {
        "chest_ct": lambda: anatomy.chest_ct(shape=(48, 48, 24), spacing=(7.5, 7.5, 13.3)),
        "head_ct": lambda: anatomy.head_ct(shape=(40, 40, 32), spacing=(5.8, 5.8, 6.0)),
        "mni_t1": lambda: anatomy.mr_brain(shape=(40, 48, 40), spacing=4.8, tissue="t1"),
        "mni_gm": lambda: anatomy.mr_brain(shape=(40, 48, 40), spacing=4.8, tissue="gm"),
        "liver": lambda: anatomy.liver(shape=(44, 40, 24), spacing=(6.4, 6.2, 7.0)),
    }

    def load(name):
        v = made[name]()
        v = v if isinstance(v, Volume) else Volume(v)
        return Source(name, {"phantom": name}), v

    return load


def _diff(a, b) -> dict:
    """Average absolute difference, % of full scale: RGB over black and alpha."""
    rgb = lambda i: np.clip(i[..., :3], 0, 1)  # noqa: E731 (premultiplied = over black)
    return {"rgb_pct": 100 * float(np.abs(rgb(a) - rgb(b)).mean()),
            "alpha_pct": 100 * float(np.abs(np.clip(a[..., 3], 0, 1) - np.clip(b[..., 3], 0, 1)).mean())}


def _mean_color(image):
    w = np.clip(image[..., 3], 0, 1)
    return tuple(float(c) for c in np.clip(image[..., :3].reshape(-1, 3).sum(0) / max(w.sum(), 1e-9), 0, 1))


def _union_layers(entries):
    by_volume = {}
    for e in entries:
        for layer in e.layers:
            by_volume.setdefault(layer.volume, []).append(layer.tf)
    return [Layer(v, union_tf(tfs, f"u_{v}")) for v, tfs in by_volume.items()]


def _recolored(layers, color):
    return [Layer(l.volume, adjusted(l.tf, 1.0, color)) for l in layers]


def run(quick=False, full=False, backend=None):
    from ..gl.context import shared_context
    from .report import time_ms

    tier = TIERS["quick" if quick else "full" if full else "default"]
    glctx = shared_context(backend)
    glctx.make_current()
    loader = _quick_sources() if quick else (lambda name: load_source(name))
    records = []
    loaded_cache = {}

    for case in CASES:
        # ---- build: load, analysis, rendering (median of the runs) -------------------------
        runs = []
        for _ in range(tier["runs"]):
            t0 = time.perf_counter()
            loaded = [loader(n) for n in case.data]
            t1 = time.perf_counter()
            plan = plan_gallery(loaded, max_pairs=tier["max_pairs"])
            t2 = time.perf_counter()
            volumes = plan.volumes
            bounds = volume_bounds([volumes[s.name] for s in plan.sources])
            camera = view_camera(bounds, View(entries=("-",), size=tier["size"]))
            images = {e.id: render_layers(e.layers, volumes, camera, 1.0, glctx=glctx)[0] for e in plan.entries}
            t3 = time.perf_counter()
            runs.append((t1 - t0, t2 - t1, t3 - t2))
        loaded_cache[case.name] = (plan, images, camera)
        med = [statistics.median(r[k] for r in runs) for k in range(3)]
        records.append({"section": "build", "case": case.name, "size": tier["size"], "runs": len(runs),
                        "thumbnails": len(plan.entries), "dropped": len(plan.dropped),
                        "load_s": med[0], "analysis_s": med[1], "render_s": med[2],
                        "gallery_s": med[1] + med[2], "per_thumbnail_s": med[2] / max(len(plan.entries), 1)})

    # ---- accuracy against time: thumbnail size and step factor (one chest CT thumbnail) ---------
    plan, _, _ = loaded_cache["chest_ct"]
    bone = next((e for e in plan.entries if e.kind == "initial" and _holds(e, 700)), plan.entries[0])
    bounds = volume_bounds([plan.volumes[s.name] for s in plan.sources])
    big = max(tier["sizes"])
    cam = lambda size: view_camera(bounds, View(entries=("-",), size=size))  # noqa: E731
    ref = {s: render_layers(bone.layers, plan.volumes, cam(s), tier["ref_step"], glctx=glctx)[0]
           for s in sorted(set(tier["sizes"]) | {tier["size"]})}
    for step in tier["steps"]:
        image, ms = _timed(bone.layers, plan.volumes, cam(tier["size"]), step, glctx, time_ms)
        records.append({"section": "accuracy", "entry": bone.id, "size": tier["size"], "step_factor": step,
                        "median_ms": ms, **_diff(image, ref[tier["size"]])})
    import cv2

    for size in tier["sizes"]:
        image, ms = _timed(bone.layers, plan.volumes, cam(size), 1.0, glctx, time_ms)
        up = cv2.resize(image, (big, big), interpolation=cv2.INTER_LINEAR) if size != big else image
        records.append({"section": "accuracy", "entry": bone.id, "size": size, "step_factor": 1.0,
                        "median_ms": ms, "vs": f"{big} px, step {tier['ref_step']}", **_diff(up, ref[big])})

    # ---- evaluation against reference renders ----------------------------------------------------
    rng = np.random.default_rng(0)
    for case in CASES:
        plan, images, camera = loaded_cache[case.name]
        volumes = dict(plan.volumes)
        layers, extra = case.reference({s.name: volumes[s.name] for s in plan.sources})
        volumes.update(extra)
        reference = render_layers(layers, volumes, camera, 1.0, glctx=glctx)[0]
        color = _mean_color(reference)
        render = lambda ls: render_layers(ls, volumes, camera, 1.0, glctx=glctx)[0]  # noqa: E731
        base = {"section": "evaluation", "case": case.name, "thumbnails": len(plan.entries)}
        if not plan.entries:
            records.append({**base, "method": "gallery", "note": "no thumbnails"})
            continue
        # As the page offers them: a thumbnail as it is; recoloured (the colour picker, one colour for
        # the whole combination: the reference's mean colour); combined; the opacity slider.
        key = "rgb_pct"
        plain = {e.id: _diff(images[e.id], reference) for e in plan.entries}
        best = min(plan.entries, key=lambda e: plain[e.id][key])
        records.append({**base, "method": "best thumbnail", "choice": best.id, "actions": 1, **plain[best.id]})
        recolored = {e.id: _diff(render(_recolored(e.layers, color)), reference) for e in plan.entries}
        ranked = sorted(plan.entries, key=lambda e: recolored[e.id][key])
        first_pick = ranked[0]
        records.append({**base, "method": "best thumbnail, recoloured", "choice": first_pick.id, "actions": 2,
                        **recolored[first_pick.id]})
        # Greedy combinations in both colourings (the thumbnails' own colours; one colour, the
        # reference's mean): each starts from its best thumbnail; the closer one is reported.
        paths = []
        for recolor, scores in ((False, plain), (True, recolored)):
            paint = (lambda ls: _recolored(ls, color)) if recolor else (lambda ls: ls)
            ranked = sorted(plan.entries, key=lambda e: scores[e.id][key])
            chosen, current, renders = [ranked[0]], scores[ranked[0].id], 0
            for _ in range(2):  # up to three thumbnails
                trial = []
                for e in ranked[:tier["combine_from"]]:
                    if e not in chosen:
                        renders += 1
                        trial.append((_diff(render(paint(_union_layers(chosen + [e]))), reference), e))
                if not trial:
                    break
                score, e = min(trial, key=lambda t: t[0][key])
                if score[key] >= current[key]:
                    break
                chosen, current = chosen + [e], score
            paths.append((current, chosen, recolor, renders))
        current, chosen, recolor, renders = min(paths, key=lambda p: p[0][key])
        # actions: the thumbnails, the render of a combination, the colour
        picks = len(chosen) + (len(chosen) > 1) + recolor
        names = "+".join(e.id for e in chosen)
        records.append({**base, "method": "best combination (<= 3)", "choice": names, "recoloured": recolor,
                        "actions": picks, "searched_renders": sum(p[3] for p in paths), **current})
        tuned = []  # and the opacity slider: one more action
        for scale in OPACITY_SCALES:
            ls = [Layer(l.volume, adjusted(l.tf, scale, color if recolor else None)) for l in _union_layers(chosen)]
            tuned.append((_diff(render(ls), reference), scale))
        score, scale = min(tuned, key=lambda t: t[0][key])
        records.append({**base, "method": "best combination, opacity", "choice": f"{names} x{scale:g}",
                        "recoloured": recolor, "actions": picks + (scale != 1.0), **score})
        records.append({**base, "method": "nothing (empty image)", "actions": 0,
                        **_diff(np.zeros_like(reference), reference)})
        first = plan.sources[0].name
        preset_scores = []
        for name in ("ct_bone", "ct_soft_tissue", "mr_brain", "mip_ramp"):
            preset_scores.append((_diff(render([Layer(first, TransferFunction.preset(name))]), reference), name))
        score, name = min(preset_scores, key=lambda t: t[0][key])
        records.append({**base, "method": "best preset", "choice": name, "actions": 1, **score})
        lo, hi = np.percentile(volumes[first].data[::3, ::3, ::3], [1, 99.9])
        random_scores = []
        for k in range(min(tier["random"], len(plan.entries)) or 1):
            c = rng.uniform(lo, hi)
            w = rng.uniform(0.02, 0.2) * (hi - lo)
            tf = trapezoid(c - w, c - w / 3, c + w / 3, c + w, tuple(rng.uniform(0.2, 1.0, 3)), 0.5, f"random_{k}")
            random_scores.append(_diff(render([Layer(first, tf)]), reference))
        records.append({**base, "method": f"random TFs (best of {len(random_scores)})", "actions": 1,
                        **min(random_scores, key=lambda s: s[key])})
        records.append({**base, "method": f"random TFs (median of {len(random_scores)})", "actions": 1,
                        "alpha_pct": statistics.median(s["alpha_pct"] for s in random_scores),
                        "rgb_pct": statistics.median(s["rgb_pct"] for s in random_scores)})
    for r in records:
        r["device"] = glctx.info["renderer"]
    columns = {
        "build": ["case", "size", "thumbnails", "dropped", "load_s", "analysis_s", "render_s", "gallery_s",
                  "per_thumbnail_s", "runs"],
        "accuracy": ["entry", "size", "step_factor", "median_ms", "alpha_pct", "rgb_pct", "vs"],
        "evaluation": ["case", "method", "choice", "recoloured", "actions", "alpha_pct", "rgb_pct"],
    }
    return records, columns


def _holds(entry, value) -> bool:
    p = entry.layers[0].tf.points
    return p[0, 0] <= value < p[-1, 0]


def _timed(layers, volumes, camera, step, glctx, time_ms):
    """(image, median ms of the frame) for one renderer of ``layers`` (scene build not timed)."""
    from ..gallery.model import build_scene
    from ..render.fraglist import FragmentListRenderer
    from ..render.options import RenderOptions

    renderer = FragmentListRenderer(build_scene(layers, volumes), RenderOptions(step_factor=step), glctx=glctx)
    try:
        out = {}
        stats = time_ms(lambda: out.__setitem__("image", renderer.render(camera).image), repeats=3)
    finally:
        renderer.release()
    return out["image"], stats["median_ms"]


def plot(records: list, out_dir) -> list:
    """Accuracy against time (step factor, thumbnail size) as PNG, when matplotlib is installed."""
    plt = pyplot("gallery")
    if plt is None:
        return []
    rows = [r for r in records if r.get("section") == "accuracy"]
    if not rows:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for label, sel in (("step factor", [r for r in rows if "vs" not in r]), ("thumbnail size", [r for r in rows if "vs" in r])):
        ax.plot([r["median_ms"] for r in sel], [r["rgb_pct"] for r in sel], "o-", label=label)
        for r in sel:
            ax.annotate(f"{r['step_factor'] if label == 'step factor' else r['size']}", (r["median_ms"], r["rgb_pct"]),
                        fontsize=7)
    ax.set_xlabel("frame time, ms")
    ax.set_ylabel("RGB pixel difference, %")
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.legend()
    fig.tight_layout()
    path = out_dir / "gallery_accuracy.png"
    save_figure(fig, path)
    return [path]
