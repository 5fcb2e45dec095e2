"""``glvol bench lighting``: what shadows and single scattering cost (thesis 3.4, Table 3.3).

Sections (each a table; records carry ``section``):

``table33``
    The Table 3.3 twin: two registered volumes (the MNI152 T1 template and its grey-matter map,
    ``glvol.datasets.volume("mni_t1")`` / ``("mni_gm")``, both 197x233x189 at 1 mm, nilearn),
    four transfer-function pairs T1-T4 (T1 both opaque; T2 T1-map opaque, grey matter
    translucent; T3 both half-opaque / half-scattering; T4 both translucent), lighting models
    Phong, L1 (shadow rays) and L2 (L1 + single scattering), one point light. Median frame time
    over a few views, its ratio to Phong measured in the same run, and frames per second.
``shadow_step``
    accuracy against time of the shadow-ray step (``shadow_step_factor``), L1 on T3: image
    error against the finest step of the sweep.
``scatter_samples``
    the same for the number of scatter samples (L2 on T3), error against 15 samples.
``gradients``
    Phong on T3 with gradients by central differences (6 fetches per shaded sample) against the
    precomputed gradient atlas (one RGB16F fetch; ``RenderOptions.gradients``): frame time, its
    ratio to central, the GPU memory of the value atlas and of the gradient atlas, and the
    image difference to central.

Side-by-side images (Phong | L1 | L2) of each TF pair are written as PNG by :func:`plot`
(``results/`` or the folder of ``--json``).

Sizes: ``--quick`` shrinks the volumes 4x (about 50^3) and renders 128x96; the default shrinks
them 2x and renders 256x192; ``--full`` uses the full volumes at the thesis's 1024x768. When the
MNI volumes are not installed their phantom stand-ins are used (``volume_or_phantom``).
"""
from __future__ import annotations

import time

import numpy as np

from ..gl.context import shared_context
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from ..scene import Leaf, Light, Phong, Scene, TransferFunction, Volume

MODELS = ("phong", "l1", "l2")
TIERS = {
    "quick": {"shrink": 4, "viewport": (128, 96), "views": 2},
    "default": {"shrink": 2, "viewport": (256, 192), "views": 3},
    "full": {"shrink": 1, "viewport": (1024, 768), "views": 3},
}
SHADOW_STEPS = (0.5, 1.0, 2.0, 4.0)
SCATTER_SAMPLES = (1, 4, 8, 15)

COLUMNS = {
    "table33": [("tf", "TF"), ("viewport", "viewport"), ("volumes", "volumes"), ("phong_ms", "Phong ms"),
                ("l1_ms", "L1 ms"), ("l2_ms", "L2 ms"), ("phong_fps", "Phong fps"), ("l1_fps", "L1 fps"),
                ("l2_fps", "L2 fps"), ("l1_ratio", "L1 / Phong time"), ("l2_ratio", "L2 / Phong time"),
                ("thesis_l1_ratio", "thesis L1/Phong"), ("thesis_l2_ratio", "thesis L2/Phong")],
    "shadow_step": [("value", "shadow_step_factor"), ("tf", "TF"), ("median_ms", "frame ms"),
                    ("max_abs", "max abs error"), ("rms", "RMS error")],
    "scatter_samples": [("value", "scatter_samples"), ("tf", "TF"), ("median_ms", "frame ms"),
                        ("max_abs", "max abs error"), ("rms", "RMS error")],
    "gradients": [("value", "gradients"), ("model", "model"), ("tf", "TF"), ("median_ms", "frame ms"),
                  ("ratio", "time / central"), ("atlas_mib", "value atlas MiB"),
                  ("gradient_atlas_mib", "gradient atlas MiB"), ("max_abs", "max abs vs central"),
                  ("rms", "RMS vs central")],
}
GRADIENT_SOURCES = ("central", "precomputed")

#: Table 3.3 of the thesis, frames per second (Phong, L1, L2) per TF, three Quadro 6000.
THESIS_FPS = {"T1": (45, 21, 11), "T2": (41, 19, 9), "T3": (41, 20, 11), "T4": (39, 18, 8)}

#: Images of the last run, (TF, model) -> (H, W, 4), written by :func:`plot`.
_IMAGES: dict = {}


def _shrunk(volume: Volume, factor: int) -> Volume:
    """Every ``factor``-th voxel, the affine scaled to match (no filtering: a benchmark input)."""
    if factor == 1:
        return volume
    scale = np.diag([factor, factor, factor, 1.0])
    return Volume(np.ascontiguousarray(volume.data[::factor, ::factor, ::factor]),
                  object_from_voxel=volume.object_from_voxel @ scale, name=f"{volume.name}/{factor}")


def _volumes(shrink: int):
    from ..datasets import volume_or_phantom

    return _shrunk(volume_or_phantom("mni_t1"), shrink), _shrunk(volume_or_phantom("mni_gm"), shrink)


def _tf(kind: str, color, name: str) -> TransferFunction:
    """Relative TFs over the normalized value w: opaque, half (alpha 0.5 peak) or translucent."""
    r, g, b = color
    peak = {"opaque": 1.0, "half": 0.5, "translucent": 0.08}[kind]
    return TransferFunction([[0.0, r, g, b, 0.0], [0.25, r, g, b, 0.0], [0.45, r, g, b, peak * 0.6],
                             [1.0, r, g, b, peak]], relative=True, name=name)


TF_PAIRS = {  # (T1 map, grey-matter map)
    "T1": ("opaque", "opaque"),
    "T2": ("opaque", "translucent"),
    "T3": ("half", "half"),
    "T4": ("translucent", "translucent"),
}


def scene_for(t1: Volume, gm: Volume, pair: str) -> Scene:
    kind_t1, kind_gm = TF_PAIRS[pair]
    center = 0.5 * (t1.object_from_voxel[:3, 3] + (t1.object_from_voxel @ [*(np.array(t1.shape) - 1.0), 1.0])[:3])
    leaves = [Leaf(volume=t1, transfer_function=_tf(kind_t1, (0.9, 0.85, 0.8), f"{pair}-t1"), shading=Phong(), name="T1 map"),
              Leaf(volume=gm, transfer_function=_tf(kind_gm, (1.0, 0.55, 0.3), f"{pair}-gm"), shading=Phong(), name="grey matter")]
    light = Light("point", position=tuple(center + np.array([120.0, -160.0, 140.0])), intensity=1.2)
    return Scene(leaves, lights=[light], name=f"mni {pair}")


def _cameras(scene: Scene, width: int, height: int, views: int) -> list:
    out = []
    for k in range(views):
        a = np.radians(-60.0 + 25.0 * k)
        out.append(scene.default_camera(width, height, direction=(np.sin(a), -np.cos(a), -0.35), fov_y=30.0))
    return out


def _median_frame_ms(renderer, cameras) -> tuple:
    renderer.render(cameras[0])  # compile + warm-up
    times, image = [], None
    for camera in cameras:
        t0 = time.perf_counter()
        result = renderer.render(camera)
        times.append((time.perf_counter() - t0) * 1e3)
        image = image if image is not None else result.image
    return float(np.median(times)), float(min(times)), float(max(times)), image


def _error(image, reference) -> dict:
    d = np.abs(np.asarray(image, float) - np.asarray(reference, float))
    return {"max_abs": float(d.max()), "rms": float(np.sqrt((d**2).mean()))}


def run(quick=False, full=False, backend=None):
    tier = TIERS["quick" if quick else "full" if full else "default"]
    width, height = tier["viewport"]
    glctx = shared_context(backend)
    glctx.make_current()
    t1, gm = _volumes(tier["shrink"])
    base = {"viewport": f"{width}x{height}", "volumes": f"2 x {'x'.join(map(str, t1.shape))}",
            "device": glctx.info["renderer"]}
    records = []
    _IMAGES.clear()
    for pair in TF_PAIRS:
        scene = scene_for(t1, gm, pair)
        cameras = _cameras(scene, width, height, tier["views"])
        row = {**base, "section": "table33", "tf": pair}
        for model in MODELS:
            renderer = FragmentListRenderer(scene, RenderOptions(lighting=model), glctx)
            try:
                median, lo, hi, image = _median_frame_ms(renderer, cameras)
            finally:
                renderer.release()
            row.update({f"{model}_ms": median, f"{model}_min_ms": lo, f"{model}_max_ms": hi, f"{model}_fps": 1e3 / median})
            _IMAGES[(pair, model)] = image
        row["l1_ratio"] = row["l1_ms"] / row["phong_ms"]
        row["l2_ratio"] = row["l2_ms"] / row["phong_ms"]
        fps = THESIS_FPS[pair]
        row["thesis_l1_ratio"], row["thesis_l2_ratio"] = fps[0] / fps[1], fps[0] / fps[2]
        records.append(row)

    scene = scene_for(t1, gm, "T3")
    cameras = _cameras(scene, width, height, 1) * 2
    for section, key, values, model in (("shadow_step", "shadow_step_factor", SHADOW_STEPS, "l1"),
                                        ("scatter_samples", "scatter_samples", SCATTER_SAMPLES, "l2")):
        results = []
        for value in values:
            renderer = FragmentListRenderer(scene, RenderOptions(lighting=model, **{key: value}), glctx)
            try:
                median, lo, hi, image = _median_frame_ms(renderer, cameras)
            finally:
                renderer.release()
            results.append((value, median, lo, hi, image))
        reference = results[0][4] if section == "shadow_step" else results[-1][4]
        for value, median, lo, hi, image in results:
            records.append({**base, "section": section, "tf": "T3", "value": value, "median_ms": median,
                            "min_ms": lo, "max_ms": hi, **_error(image, reference)})

    results = []
    for source in GRADIENT_SOURCES:
        renderer = FragmentListRenderer(scene, RenderOptions(lighting="phong", gradients=source), glctx)
        try:
            median, lo, hi, image = _median_frame_ms(renderer, cameras)
            memory = renderer.gpu.memory_bytes()
        finally:
            renderer.release()
        results.append((source, median, lo, hi, image, memory))
    central_ms, central_image = results[0][1], results[0][4]
    for source, median, lo, hi, image, memory in results:
        records.append({**base, "section": "gradients", "tf": "T3", "model": "phong", "value": source,
                        "median_ms": median, "min_ms": lo, "max_ms": hi, "ratio": median / central_ms,
                        "atlas_mib": memory["atlas"] / 2**20, "gradient_atlas_mib": memory["gradient_atlas"] / 2**20,
                        "gradient_atlas_bytes": memory["gradient_atlas"], **_error(image, central_image)})
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """Phong | L1 | L2 side by side per TF pair as PNG; returns the files written."""
    from pathlib import Path

    from ..imageio import over_background, write_png

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for pair in TF_PAIRS:
        images = [_IMAGES.get((pair, m)) for m in MODELS]
        if any(i is None for i in images):
            continue
        strip = np.hstack([np.clip(over_background(i), 0.0, 1.0) for i in images])
        path = out_dir / f"lighting_{pair}.png"
        write_png(path, strip)
        written.append(path)
    return written
