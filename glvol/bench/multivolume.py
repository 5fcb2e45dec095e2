"""``glvol bench multivolume``: where single-pass fragment lists win over depth peeling, and
what accuracy costs in time (thesis 3.3, Tables 3.1–3.2, Figures 3.7–3.9).

Sections (each a table; records carry ``section``):

``scenes``
    C1–C8 and S1–S3 (:mod:`glvol.bench.scenes`) over a rotating camera, per viewport: median,
    min and max frame time of the fragment-list, the depth-peeling and the dual depth-peeling
    renderer measured in the same run, the peelings' ratios to fragment lists, the maximum depth complexity, fragments per frame and peak GPU
    memory (atlas, fragment pool).
``volumes``
    frame time and volume samples per second against the number of overlapping volumes
    (1 … 50) at constant screen coverage, both renderers.
``depth``
    frame time against depth complexity (S2 with 1 … 40 boxes: depth 2 … 80), both renderers,
    and the crossover depth.
``accuracy``
    image error against the float64 reference and frame time, for the step factor, K and the
    early-termination threshold.

Sizes: ``--quick`` divides volume edges by 4 and renders 128²; the default divides them by 2
at 256² and 384²; ``--full`` uses the thesis's sizes at 512² and 768².
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from ..gl.context import shared_context
from ..reference import render_reference
from ..render.depthpeel import DepthPeelingRenderer
from ..render.dualpeel import DualDepthPeelingRenderer
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from . import scenes as bench_scenes
from .report import pyplot, save_figure

#: renderer variants: name -> (class, option changes)
RENDERERS = {"fraglist": (FragmentListRenderer, {}), "depthpeel": (DepthPeelingRenderer, {}),
             "dualpeel": (DualDepthPeelingRenderer, {})}
WITH_SKIPPING = {**RENDERERS, "fraglist_ess": (FragmentListRenderer, {"empty_space_skipping": True})}

TIERS = {
    "quick": {"scale": 4, "viewports": (128,), "views": 3, "volume_counts": (1, 2, 4, 8, 16, 50), "volume_edge": 32,
              "box_counts": (1, 5, 10, 20, 40), "accuracy_size": 48},
    "default": {"scale": 2, "viewports": (256, 384), "views": 6, "volume_counts": (1, 2, 4, 8, 16, 32, 50),
                "volume_edge": 64, "box_counts": (1, 2, 5, 10, 20, 30, 40), "accuracy_size": 96},
    "full": {"scale": 1, "viewports": (512, 768), "views": 8, "volume_counts": (1, 2, 4, 8, 16, 32, 50),
             "volume_edge": 128, "box_counts": (1, 2, 5, 10, 15, 20, 30, 40), "accuracy_size": 128},
}

COLUMNS = {
    "scenes": [("scene", "scene"), ("content", "content"), ("viewport", "viewport"), ("triangles", "triangles"),
               ("fraglist_median_ms", "fraglist ms (median)"), ("fraglist_range_ms", "min–max"),
               ("depthpeel_median_ms", "depth peeling ms"), ("depthpeel_range_ms", "min–max"),
               ("speedup", "peeling / fraglist"), ("dualpeel_median_ms", "dual peeling ms"),
               ("dual_speedup", "dual / fraglist"), ("fraglist_ess_median_ms", "fraglist + skipping ms"),
               ("skipping_speedup", "fraglist / + skipping"), ("max_depth", "max depth"), ("fragments", "fragments"),
               ("atlas_mib", "atlas MiB"), ("pool_mib", "pool MiB")],
    "volumes": [("volumes", "volumes"), ("viewport", "viewport"), ("fraglist_median_ms", "fraglist ms"),
                ("fraglist_msamples_per_s", "fraglist volume Msamples/s"), ("relative_rate", "rate / rate at 1"),
                ("depthpeel_median_ms", "depth peeling ms"), ("speedup", "peeling / fraglist"),
                ("dualpeel_median_ms", "dual peeling ms"), ("dual_speedup", "dual / fraglist")],
    "depth": [("boxes", "boxes"), ("max_depth", "max depth"), ("viewport", "viewport"),
              ("fraglist_median_ms", "fraglist ms"), ("depthpeel_median_ms", "depth peeling ms"),
              ("speedup", "peeling / fraglist"), ("dualpeel_median_ms", "dual peeling ms"),
              ("dual_speedup", "dual / fraglist"), ("layers", "peel layers"), ("dual_passes", "dual passes"),
              ("note", "note")],
    "peer": [("scene", "scene"), ("viewport", "viewport"), ("fraglist_median_ms", "glvol ms"),
             ("vtk_median_ms", "VTK ms"), ("vtk_ratio", "VTK / glvol"), ("note", "note")],
    "skipping": [("scene", "scene"), ("tf", "TF"), ("viewport", "viewport"), ("fraglist_median_ms", "no skipping ms"),
                 ("fraglist_ess_median_ms", "skipping ms"), ("skipping_speedup", "speed-up"),
                 ("samples_ratio", "samples kept"), ("full_bricks", "full bricks"), ("bricks", "bricks"),
                 ("rebuild_ms", "TF change ms")],
    "accuracy": [("parameter", "parameter"), ("value", "value"), ("scene", "scene"), ("median_ms", "frame ms"),
                 ("max_abs", "max abs error"), ("rms", "RMS error"), ("overflow_pixels", "pixels over K")],
}


def _frames(renderer, cameras) -> tuple:
    """Render ``cameras`` once each after a warm-up frame; per-frame ms and the last stats."""
    renderer.render(cameras[0])
    times, stats = [], []
    for camera in cameras:
        t0 = time.perf_counter()
        result = renderer.render(camera)
        times.append((time.perf_counter() - t0) * 1e3)
        stats.append(result.stats)
    return times, stats


def complete_options(scene, cameras, options: RenderOptions, glctx) -> RenderOptions:
    """Options under which both renderers draw every fragment: K raised to the scene's measured
    depth complexity (in steps of 32, at most 256) and a depth-peeling layer cap above it."""
    renderer = FragmentListRenderer(scene, options, glctx)
    try:
        depth = max(renderer.render(c).stats["max_depth"] for c in cameras[:2])
    finally:
        renderer.release()
    k = max(options.max_fragments, min(256, -(-depth // 32) * 32))
    return options.with_(max_fragments=k, max_layers=max(options.max_layers, 4 * depth + 8))


def measure(scene, cameras, options: RenderOptions, glctx, renderers=RENDERERS) -> dict:
    """The renderers on one scene and camera path: ``{name: (times_ms, stats per frame)}``.

    Frames are interleaved (each camera by every renderer in turn, after a warm-up frame each),
    so a change of the machine's load during the run moves all renderers alike and their
    ratios stay comparable."""
    options = complete_options(scene, cameras, options, glctx)
    live = {}
    try:
        for name, (cls, changes) in renderers.items():
            live[name] = cls(scene, options.with_(**changes), glctx)
            live[name].render(cameras[0])
        out = {name: ([], []) for name in live}
        for camera in cameras:
            for name, renderer in live.items():
                t0 = time.perf_counter()
                result = renderer.render(camera)
                out[name][0].append((time.perf_counter() - t0) * 1e3)
                out[name][1].append(result.stats)
    finally:
        for renderer in live.values():
            renderer.release()
    return out


def _summary(prefix: str, times: list) -> dict:
    return {f"{prefix}_median_ms": statistics.median(times), f"{prefix}_min_ms": min(times),
            f"{prefix}_max_ms": max(times), f"{prefix}_range_ms": f"{min(times):.0f}–{max(times):.0f}"}


def _pair_record(measured: dict) -> dict:
    rec = {}
    for name, (times, _) in measured.items():
        rec.update(_summary(name, times))
    if "depthpeel" in measured:
        rec["speedup"] = rec["depthpeel_median_ms"] / rec["fraglist_median_ms"]
    if "dualpeel" in measured:
        rec["dual_speedup"] = rec["dualpeel_median_ms"] / rec["fraglist_median_ms"]
        rec["dual_passes"] = max(s.get("peel_passes", 0) for s in measured["dualpeel"][1])
    if "fraglist_ess" in measured:
        rec["skipping_speedup"] = rec["fraglist_median_ms"] / rec["fraglist_ess_median_ms"]
        rec["ess_rebuild_ms"] = measured["fraglist_ess"][1][0].get("ess_ms")
    return rec


def scene_records(tier: dict, glctx, options: RenderOptions, names=None) -> list:
    records = []
    for name in names or bench_scenes.CONTENT:
        bench = bench_scenes.build(name, tier["scale"])
        triangles = sum(l.boundary.triangle_count for l in bench.scene.leaves() if not l.is_volume)
        for size in tier["viewports"]:
            cameras = bench_scenes.orbit_cameras(bench.scene, size, tier["views"])
            has_volumes = any(l.is_volume for l in bench.scene.leaves())
            measured = measure(bench.scene, cameras, options, glctx, WITH_SKIPPING if has_volumes else RENDERERS)
            frag_stats = measured["fraglist"][1]
            records.append({
                "section": "scenes", "scene": name, "content": bench.content, "sources": bench.sources,
                "viewport": f"{size}x{size}", "views": len(cameras), "triangles": triangles,
                "volumes": sum(l.is_volume for l in bench.scene.leaves()),
                **_pair_record(measured),
                "max_depth": max(s["max_depth"] for s in frag_stats),
                "fragments": int(statistics.median(s["fragments"] for s in frag_stats)),
                "atlas_mib": frag_stats[0].get("atlas_bytes", 0) / 2**20,
                "pool_mib": max(s["fragment_pool_bytes"] for s in frag_stats) / 2**20,
                "peel_layers": max(s.get("layers", 0) for s in measured["depthpeel"][1]),
            })
            print(f"  {name} {size}^2: fraglist {records[-1]['fraglist_median_ms']:.0f} ms, "
                  f"depth peeling {records[-1]['depthpeel_median_ms']:.0f} ms, "
                  f"dual peeling {records[-1]['dualpeel_median_ms']:.0f} ms", flush=True)
    return records


def volume_scaling_records(tier: dict, glctx, options: RenderOptions) -> list:
    """Overlapping volumes at constant coverage; volume samples = steps x overlapping volumes."""
    records = []
    size = tier["viewports"][0]
    options = options.with_(early_termination=1.0)  # every ray crosses every volume
    rate_at_one = None
    for count in tier["volume_counts"]:
        scene = bench_scenes.overlapping_volumes(count, tier["volume_edge"])
        cameras = bench_scenes.orbit_cameras(scene, size, 2)
        measured = measure(scene, cameras, options, glctx)
        times, stats = measured["fraglist"]
        samples = statistics.median(s["samples"] for s in stats) * count
        rate = samples / (statistics.median(times) * 1e3)
        rate_at_one = rate_at_one or rate
        records.append({"section": "volumes", "volumes": count, "viewport": f"{size}x{size}",
                        "volume_edge": tier["volume_edge"], **_pair_record(measured),
                        "fraglist_msamples_per_s": rate, "relative_rate": rate / rate_at_one})
        print(f"  {count} volumes: {records[-1]['fraglist_median_ms']:.0f} ms, {rate:.1f} M volume samples/s", flush=True)
    return records


def depth_records(tier: dict, glctx, options: RenderOptions) -> list:
    records = []
    size = tier["viewports"][0]
    for boxes in tier["box_counts"]:
        from ..scene import Light, Scene

        scene = Scene(bench_scenes.translucent_boxes(boxes), lights=[Light("headlight")])
        # Looking along the row of boxes: every ray through the row crosses all of them.
        cameras = [scene.default_camera(size, size, direction=(1.0, dy, dz)) for dy, dz in ((0.05, 0.03), (-0.04, 0.05))]
        measured = measure(scene, cameras, options, glctx)
        records.append({"section": "depth", "boxes": boxes, "viewport": f"{size}x{size}", **_pair_record(measured),
                        "max_depth": max(s["max_depth"] for s in measured["fraglist"][1]),
                        "layers": max(s.get("layers", 0) for s in measured["depthpeel"][1])})
    return records


def crossover_depth(depth: list, ratio: str = "speedup"):
    """Smallest measured depth from which on fragment lists stay faster than depth peeling
    (``ratio`` "speedup"; "dual_speedup": than dual depth peeling)."""
    faster = [r for r in sorted(depth, key=lambda r: r["max_depth"])]
    for i, r in enumerate(faster):
        if all(x[ratio] > 1.0 for x in faster[i:]):
            return r["max_depth"]
    return None


def accuracy_records(tier: dict, glctx, options: RenderOptions) -> list:
    """Error against the float64 reference and frame time per quality setting."""
    size = tier["accuracy_size"]
    records = []
    volume_scene = bench_scenes.build("C2", max(tier["scale"], 2)).scene
    camera = volume_scene.default_camera(size, size, direction=(0.4, -1.0, 0.3))
    fine = render_reference(volume_scene, camera, step_factor=0.25, early_termination=1.0)

    def row(parameter, value, scene_name, scene, camera, truth, **changes):
        """One quality setting: frame time (median of 3) and the error of its image against ``truth``."""
        o = options.with_(**changes)
        renderer = FragmentListRenderer(scene, o, glctx)
        try:
            times, stats = _frames(renderer, [camera] * 3)
            image = renderer.render(camera).image
        finally:
            renderer.release()
        diff = np.abs(image.astype(np.float64) - truth)
        records.append({"section": "accuracy", "parameter": parameter, "value": value, "scene": scene_name,
                        "median_ms": statistics.median(times), "max_abs": float(diff.max()),
                        "rms": float(np.sqrt((diff**2).mean())), "overflow_pixels": stats[-1]["overflow_pixels"]})

    for f in (4.0, 2.0, 1.0, 0.5, 0.25):
        row("step_factor", f, "C2", volume_scene, camera, fine, step_factor=f, early_termination=1.0)
    # Early termination matters where rays become opaque: the CT with its bone TF.
    ct_scene = bench_scenes.build("C1", max(tier["scale"], 2)).scene
    ct_camera = ct_scene.default_camera(size, size, direction=(0.4, -1.0, 0.3))
    # A fine-step truth: skipping moves the sample positions, so a truth at the GPU's own step
    # would favour the renderer without skipping.
    ct_truth = render_reference(ct_scene, ct_camera, step_factor=0.25, early_termination=1.0)
    for et in (0.9, 0.95, 0.99, 0.999, 1.0):
        row("early_termination", et, "C1", ct_scene, ct_camera, ct_truth, early_termination=et)
    for skip in (False, True):
        row("empty_space_skipping", skip, "C1", ct_scene, ct_camera, ct_truth, empty_space_skipping=skip)
    from ..scene import Light, Scene

    deep = Scene(bench_scenes.translucent_boxes(20), lights=[Light("headlight")])  # depth 40
    deep_camera = deep.default_camera(size, size, direction=(1.0, 0.05, 0.03))
    exact = render_reference(deep, deep_camera, early_termination=1.0)
    for k in (8, 16, 32, 64):
        row("max_fragments (K)", k, "S2", deep, deep_camera, exact, max_fragments=k, early_termination=1.0)
    row("max_fragments (K)", "exact", "S2", deep, deep_camera, exact, exact_fragments=True, early_termination=1.0)
    return records


def skipping_records(tier: dict, glctx, options: RenderOptions) -> list:
    """C1 with its soft-tissue TF and with a sparse (bone-only) TF: frame time with and without
    empty-space skipping, and the cost of a TF change (brick classification + boundary)."""
    from ..render.empty_space import EmptySpacePass, volume_brick_ranges
    from ..render.records import tf_coordinate_map
    from ..scene import Leaf, Light, Scene, TransferFunction
    from ..scene.transfer import TABLE_SIZE

    records = []
    ct = bench_scenes.build("C1", tier["scale"]).scene.leaves()[0].volume
    for label, tf in (("soft tissue", bench_scenes.ct_tf()), ("bone only (sparse)", TransferFunction.preset("ct_bone"))):
        scene = Scene([Leaf(volume=ct, transfer_function=tf, name="chest")], lights=[Light("headlight")])
        for size in tier["viewports"]:
            cameras = bench_scenes.orbit_cameras(scene, size, tier["views"])
            measured = measure(scene, cameras, options, glctx,
                               {k: v for k, v in WITH_SKIPPING.items() if k != "depthpeel"})
            frames = measured["fraglist_ess"][1]
            records.append({"section": "skipping", "scene": "C1", "tf": label, "viewport": f"{size}x{size}",
                            **_pair_record(measured), "full_bricks": frames[0]["ess_full_bricks"],
                            "bricks": frames[0]["ess_bricks"],
                            "samples_ratio": statistics.median(s["samples"] for s in frames)
                            / statistics.median(s["samples"] for s in measured["fraglist"][1])})
        # The cost of a TF change: classification and boundary generation (ranges are per volume, once).
        skip_pass = EmptySpacePass(glctx, options.brick_size)
        ranges = volume_brick_ranges(ct, options.brick_size)
        runs = []
        for _ in range(4):
            b = skip_pass.run(ct, ranges, tf_coordinate_map(tf, ct), tf.table(TABLE_SIZE))
            runs.append(b.milliseconds)
            b.vbo.release()
            b.ibo.release()
        for r in records:
            if r["tf"] == label:
                r["rebuild_ms"] = statistics.median(runs[1:])
    return records


def peer_records(tier: dict, glctx, options: RenderOptions) -> list:
    """VTK's GPU ray cast mapper (multi-volume input, dual depth peeling for translucent meshes)
    on the same scenes, cameras and sample distance, on the same driver; "n.p." where VTK
    cannot render the scene. VTK stops rays at opacity 1 - 1/255; glvol runs at its default."""
    from . import vtk_peer

    if not vtk_peer.vtk_available():
        return [{"section": "peer", "scene": "all", "note": "n.p.: VTK not installed (pip install 'glvol[bench]')"}]
    size = tier["viewports"][0]
    cases = [(n, bench_scenes.build(n, tier["scale"]).scene) for n in ("C1", "C2", "C3", "C4", "C5", "S2", "S3")]
    cases += [(f"{k} overlapping {tier['volume_edge'] * 2}^3", bench_scenes.overlapping_volumes(k, tier["volume_edge"] * 2))
              for k in (2, 4, 8)]
    records = []
    for name, scene in cases:
        cameras = bench_scenes.orbit_cameras(scene, size, max(2, tier["views"] // 2))
        volumes = [l for l in scene.leaves() if l.is_volume]
        step = min(l.world_step() for l in volumes) * options.step_factor if volumes else 1.0
        times, _ = measure(scene, cameras, options, glctx, {"fraglist": RENDERERS["fraglist"]})["fraglist"]
        rec = {"section": "peer", "scene": name, "viewport": f"{size}x{size}", **_summary("fraglist", times)}
        try:
            result = vtk_peer.render_vtk_scene(scene, cameras, step)
        except vtk_peer.PeerUnsupported as exc:
            rec["note"] = f"n.p.: {exc}"
        else:
            rec.update(_summary("vtk", result.times_ms))
            rec["vtk_ratio"] = rec["vtk_median_ms"] / rec["fraglist_median_ms"]
            ignored = result.info.get("ignored", [])
            rec["note"] = f"VTK ignores {len(ignored)} item(s): {ignored[0]}{', ...' if len(ignored) > 1 else ''}" if ignored else ""
        records.append(rec)
        print(f"  peer {name}: glvol {rec['fraglist_median_ms']:.0f} ms, VTK {rec.get('vtk_median_ms', float('nan')):.0f} ms",
              flush=True)
    return records


SECTIONS = {"scenes": scene_records, "skipping": skipping_records, "volumes": volume_scaling_records, "depth": depth_records,
            "accuracy": accuracy_records, "peer": peer_records}


def run(quick=False, full=False, backend=None, sections=None):
    tier = TIERS["quick" if quick else "full" if full else "default"]
    glctx = shared_context(backend)
    glctx.make_current()
    options = RenderOptions()
    records = []
    for name in sections or SECTIONS:
        print(f"[multivolume] {name}", flush=True)
        records += SECTIONS[name](tier, glctx, options)
    depth = [r for r in records if r["section"] == "depth"]
    for ratio, baseline in (("speedup", "depth peeling"), ("dual_speedup", "dual depth peeling")):
        if not depth or ratio not in depth[0]:
            continue
        crossover = crossover_depth(depth, ratio)
        records.append({"section": "depth", "boxes": "crossover" if ratio == "speedup" else "crossover (dual)",
                        "max_depth": crossover,
                        "note": f"fragment lists faster than {baseline} at every measured depth"
                        if crossover == min(r["max_depth"] for r in depth)
                        else f"fragment lists faster than {baseline} from this depth on" if crossover
                        else f"{baseline} faster at the deepest"})
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """PNG plots of the scaling sections (matplotlib, if installed); returns the files written."""
    plt = pyplot("multivolume")
    if plt is None:
        return []
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    volumes = [r for r in records if r.get("section") == "volumes"]
    if volumes:
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
        n = [r["volumes"] for r in volumes]
        a.plot(n, [r["fraglist_median_ms"] for r in volumes], "o-", label="fragment lists")
        a.plot(n, [r["depthpeel_median_ms"] for r in volumes], "s--", label="depth peeling")
        if all("dualpeel_median_ms" in r for r in volumes):
            a.plot(n, [r["dualpeel_median_ms"] for r in volumes], "^:", label="dual depth peeling")
        a.set(xscale="log", xlabel="overlapping volumes", ylabel="frame time (ms)", title="frame time")
        a.legend()
        b.plot(n, [r["fraglist_msamples_per_s"] for r in volumes], "o-")
        b.set(xscale="log", xlabel="overlapping volumes", ylabel="volume Msamples/s", title="fragment lists: samples/s")
        fig.tight_layout()
        written.append(out_dir / "multivolume_volumes.png")
        save_figure(fig, written[-1])
    depth = [r for r in records if r.get("section") == "depth" and isinstance(r.get("boxes"), int)]
    if depth:
        fig, a = plt.subplots(figsize=(5, 4))
        d = [r["max_depth"] for r in depth]
        a.plot(d, [r["fraglist_median_ms"] for r in depth], "o-", label="fragment lists")
        a.plot(d, [r["depthpeel_median_ms"] for r in depth], "s--", label="depth peeling")
        if all("dualpeel_median_ms" in r for r in depth):
            a.plot(d, [r["dualpeel_median_ms"] for r in depth], "^:", label="dual depth peeling")
        a.set(xlabel="max depth complexity", ylabel="frame time (ms)", title="S2: translucent boxes")
        a.legend()
        fig.tight_layout()
        written.append(out_dir / "multivolume_depth.png")
        save_figure(fig, written[-1])
    return written
