"""``glvol bench device``: the physical limit of this work on this device, and how close we get.

1. Raw trilinear fetch rate: ``glsl/bench/fetch_rate.comp`` marches straight lines through the
   same 16-bit atlas texture the renderer uses, summing samples, with nothing else in the loop.
2. The ray kernel's achieved rate on a one-volume scene (the same volume, early termination
   off so every ray samples its whole chord): volume samples counted by the kernel divided by
   the ray-cast pass time, unshaded and with gradient shading (7 fetches per shaded sample).
3. The ratio of the two (target: >= 70 %), and, when VTK is installed, VTK's GPU ray cast
   mapper on the same volume, TF, camera and sample distance, on the same driver.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..gl import layout
from ..gl.context import shared_context
from ..gl.uniforms import set_uniforms
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from ..scene import Leaf, Light, Phong, Scene, TransferFunction, Volume
from .report import time_ms

COLUMNS = [("case", "case"), ("volume", "volume"), ("viewport", "viewport"), ("median_ms", "median ms"),
           ("min_ms", "min ms"), ("max_ms", "max ms"), ("msamples_per_s", "Msamples/s"),
           ("ratio_to_raw", "ratio to raw fetch"), ("volume_fetches_per_sample", "3D fetches / sample"),
           ("fetch_ratio", "3D fetch rate / raw"), ("ratio_to_glvol", "time / glvol")]


def blob_volume(n: int) -> Volume:
    """A smooth float32 blob filling the cube (values 0..1000): every ray samples its whole chord."""
    x = np.linspace(-1.0, 1.0, n, dtype=np.float32)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    data = 1000.0 * np.exp(-2.0 * (X**2 + 1.3 * Y**2 + 0.8 * Z**2))
    return Volume(data.astype(np.float32), spacing=1.0, name=f"blob{n}")


def blob_tf() -> TransferFunction:
    return TransferFunction([[0, 1, 1, 1, 0.0], [200, 1, 0.8, 0.6, 0.004], [1000, 1, 1, 1, 0.02]], name="bench")


def raw_fetch_rate(glctx, atlas, n: int, rays_per_row: int, repeats: int) -> dict:
    """Trilinear fetches per second marching n samples per ray through the atlas."""
    ctx = glctx.ctx
    program, _ = glctx.programs.compute("bench/fetch_rate.comp")
    count = rays_per_row * rays_per_row
    out = ctx.buffer(reserve=count * 4)
    out.bind_to_storage_buffer(layout.BINDINGS["BINDING_PIXELS"])
    atlas.texture.use(layout.UNITS["UNIT_VOLUME_ATLAS"])
    direction = np.array([0.31, 0.17, 0.93])
    direction /= np.linalg.norm(direction)
    step = direction / np.asarray(atlas.size, float)  # one voxel per sample, as the renderer at factor 1
    set_uniforms(program, {"rayCount": count, "raysPerRow": rays_per_row, "fetchesPerRay": n,
                           "lineStep": tuple(float(s) for s in step)})
    groups = -(-count // layout.WORK_GROUPS["RAY_GROUP_SIZE"])

    def once():
        program.run(group_x=groups)
        ctx.finish()

    t = time_ms(once, repeats)
    out.release()
    fetches = count * n
    return {**t, "fetches": fetches, "msamples_per_s": fetches / (t["median_ms"] * 1e3)}


def kernel_rate(renderer, camera, repeats: int) -> dict:
    samples = {}

    def once():
        result = renderer.render(camera)
        samples["n"] = result.stats["samples"]
        samples["raycast_ms"] = samples.get("raycast_ms", []) + [result.timings_ms["raycast"]]

    t = time_ms(once, repeats)
    raycast = sorted(samples["raycast_ms"][-repeats:])
    median_raycast = raycast[len(raycast) // 2]
    return {**t, "samples": samples["n"], "raycast_median_ms": median_raycast,
            "msamples_per_s": samples["n"] / (median_raycast * 1e3)}


def run(quick=False, full=False, backend=None):
    n = 128 if quick else 256
    size = 256 if quick else 512
    repeats = 3 if quick else 5
    glctx = shared_context(backend)
    glctx.make_current()
    volume = blob_volume(n)
    tf = blob_tf()
    options = RenderOptions(early_termination=1.0)
    records = []
    base = {"volume": f"{n}^3 float32", "viewport": f"{size}x{size}", "device": glctx.info["renderer"]}

    plain = Scene([Leaf(volume=volume, transfer_function=tf, name="blob")], lights=[Light("headlight")])
    camera = plain.default_camera(size, size, direction=(0.3, -1.0, 0.25))
    renderer = FragmentListRenderer(plain, options, glctx)
    raw = raw_fetch_rate(glctx, renderer.gpu.atlas, n, size, repeats)
    records.append({**base, "case": "raw trilinear fetch", **raw, "ratio_to_raw": 1.0})
    unshaded = kernel_rate(renderer, camera, repeats)
    coverage = float((renderer.render(camera).image[..., 3] > 0).mean())
    renderer.release()
    records.append({**base, "case": "ray kernel, unshaded", **unshaded, "coverage": coverage,
                    "ratio_to_raw": unshaded["msamples_per_s"] / raw["msamples_per_s"],
                    "volume_fetches_per_sample": 1, "fetch_ratio": unshaded["msamples_per_s"] / raw["msamples_per_s"]})

    shaded_scene = Scene([Leaf(volume=volume, transfer_function=tf, shading=Phong(), name="blob")], lights=[Light("headlight")])
    renderer = FragmentListRenderer(shaded_scene, options, glctx)
    shaded = kernel_rate(renderer, camera, repeats)
    renderer.release()
    # A shaded sample makes 7 volume fetches (the value and a central-difference gradient).
    records.append({**base, "case": "ray kernel, shaded", **shaded,
                    "ratio_to_raw": shaded["msamples_per_s"] / raw["msamples_per_s"],
                    "volume_fetches_per_sample": 7, "fetch_ratio": 7 * shaded["msamples_per_s"] / raw["msamples_per_s"]})
    records += vtk_records(volume, tf, camera, base, repeats, {"unshaded": unshaded, "shaded": shaded})
    return records, COLUMNS


def vtk_records(volume, tf, camera, base, repeats, glvol_times) -> list:
    """VTK's GPU ray cast mapper on the same volume, TF, camera and sample distance (if installed)."""
    from . import vtk_peer

    if not vtk_peer.vtk_available():
        return [{**base, "case": "VTK GPU ray cast", "note": "not installed (pip install vtk)"}]
    out = []
    for shaded in (False, True):
        label = "shaded" if shaded else "unshaded"
        try:
            r = vtk_peer.render_vtk([volume], [tf], camera, volume.min_spacing, shaded=shaded, repeats=repeats)
        except Exception as exc:  # a peer failure is a result to report, not a crash of the benchmark
            out.append({**base, "case": f"VTK GPU ray cast, {label}", "note": f"n.p.: {exc}"})
            continue
        times = sorted(r.times_ms)
        median = times[len(times) // 2]
        out.append({**base, "case": f"VTK GPU ray cast, {label}", "median_ms": median, "min_ms": times[0],
                    "max_ms": times[-1], "ratio_to_glvol": median / glvol_times[label]["median_ms"],
                    "vtk": r.info})
    return out


def plot(records: list, out_dir) -> list:
    """``device.png``: sample rate of each case against the raw trilinear fetch (bars, Msamples/s)."""
    from .report import pyplot, save_figure

    rows = [r for r in records if r.get("msamples_per_s")]
    plt = pyplot("device") if rows else None
    if plt is None:
        return []
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    ax.barh([r["case"] for r in rows][::-1], [r["msamples_per_s"] for r in rows][::-1], color="tab:blue")
    for i, r in enumerate(rows[::-1]):
        ax.annotate(f"{r['ratio_to_raw']:.2f} of raw" if r.get("ratio_to_raw") is not None else "",
                    (r["msamples_per_s"], i), xytext=(3, 0), textcoords="offset points", va="center", fontsize=8)
    ax.set(xlabel="Msamples/s", title=f"glvol bench device: {rows[0]['volume']}, {rows[0]['viewport']}")
    fig.tight_layout()
    return [save_figure(fig, Path(out_dir) / "device.png")]
