"""``glvol bench raytrace``: secondary rays through the scene BVH (thesis 2.1, Algorithm 1).

Sections (each a table; records carry ``section``):

``bvh_build``
    The binned-SAH build of :mod:`glvol.render.bvh` against the triangle count (20k to 1M: copies
    of a 20480-triangle icosphere at random places, overlapping): median build time over
    several builds, the GPU memory of the two storage buffers (bytes per triangle), nodes, depth,
    capped leaves, and the GPU's query time for random rays through the scene
    (``glvol.render.bvh.trace_hits``: every hit of each ray, sorted), with the float64
    reference's intersection of the same rays (no BVH) as the baseline where it finishes in
    reasonable time (up to 100k triangles).
``shadows``
    L1 on a cut-open volume (the blob minus an octant, a point light): frame time of Phong, of
    ``shadow_geometry = "boxes"`` and ``"meshes"`` in the same run, the ratio to boxes, and each
    image's error against the float64 reference of the mesh rule
    (:func:`glvol.reference.lighting.render_l1_traced_reference`).

A log-log plot of build time and memory against triangles is written by :func:`plot`
(``results/`` or the folder of ``--json``).
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from ..gl.context import shared_context
from ..reference import ray_fragments
from ..render.bvh import GpuBvh, SceneBvh, trace_hits
from ..render.fraglist import FragmentListRenderer
from ..render.options import RenderOptions
from ..scene import Camera, Difference, Leaf, Light, Material, Mesh, Scene, TransferFunction, Volume, transform
from .report import pyplot, save_figure

TIERS = {
    "quick": {"triangles": (20480, 102400), "repeats": 2, "rays": 1024, "viewport": 48},
    "default": {"triangles": (20480, 102400, 307200, 1003520), "repeats": 3, "rays": 4096, "viewport": 96},
    "full": {"triangles": (20480, 102400, 307200, 1003520), "repeats": 5, "rays": 16384, "viewport": 256},
}
#: Triangles of one copy: the icosphere of 5 subdivisions (20 x 4^5 = 20480).
SPHERE_SUBDIVISIONS = 5
#: Largest scene whose reference intersection (numpy, no BVH) is timed as the baseline.
REFERENCE_TRIANGLES = 102400

COLUMNS = {
    "bvh_build": [("triangles", "triangles"), ("build_s", "build s (median)"), ("build_min_s", "min s"),
                  ("mib", "GPU MiB"), ("bytes_per_triangle", "B / triangle"), ("nodes", "nodes"), ("depth", "depth"),
                  ("capped_leaves", "capped leaves"), ("query_ms", "GPU query ms"), ("rays", "rays"),
                  ("hits", "hits"), ("reference_ms", "reference ms (no BVH)"), ("speedup", "reference / GPU")],
    "shadows": [("model", "lighting"), ("shadow_geometry", "shadow geometry"), ("viewport", "viewport"),
                ("median_ms", "frame ms"), ("ratio", "time / boxes"), ("max_abs", "max abs vs reference"),
                ("rms", "RMS vs reference")],
}


def sphere_copies(triangles: int, seed: int = 0) -> Scene:
    """``triangles / 20480`` icosphere copies of radius 20 mm at random places in a 200 mm cube."""
    rng = np.random.default_rng(seed)
    mesh = Mesh.sphere(20.0, subdivisions=SPHERE_SUBDIVISIONS, name="icosphere")
    copies = max(1, triangles // mesh.triangle_count)
    items = [Leaf(material=Material(extinction=0.01), boundary=mesh, name=f"sphere{i}",
                  world_from_object=transform.translation(rng.uniform(-100, 100, 3))) for i in range(copies)]
    return Scene(items=items)


def _rays(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-200, 200, (n, 3))
    directions = rng.uniform(-100, 100, (n, 3)) - origins
    return origins, directions / np.linalg.norm(directions, axis=1)[:, None]


def _bvh_rows(tier, glctx) -> list:
    rows = []
    origins, directions = _rays(tier["rays"])
    for target in tier["triangles"]:
        scene = sphere_copies(target)
        times, bvh = [], None
        for _ in range(tier["repeats"]):
            t0 = time.perf_counter()
            bvh = SceneBvh.build(scene)
            times.append(time.perf_counter() - t0)
        gpu = GpuBvh.upload(glctx.ctx, bvh)
        try:
            trace_hits(glctx, gpu, origins[:64], directions[:64])  # compile and warm up
            query = []
            for _ in range(tier["repeats"]):
                t0 = time.perf_counter()
                hits = trace_hits(glctx, gpu, origins, directions)
                query.append((time.perf_counter() - t0) * 1e3)
        finally:
            gpu.release()
        row = {"section": "bvh_build", "triangles": len(bvh.triangles), "leaves_in_scene": len(scene.items),
               "build_s": statistics.median(times), "build_min_s": min(times), "build_max_s": max(times),
               "bytes": bvh.nbytes, "mib": bvh.nbytes / 2**20, "bytes_per_triangle": bvh.nbytes / len(bvh.triangles),
               "nodes": len(bvh.nodes), "depth": bvh.depth, "capped_leaves": bvh.capped_leaves,
               "largest_leaf": bvh.largest_leaf, "rays": len(origins), "query_ms": statistics.median(query),
               "hits": int(hits.total.sum()), "hit_overflow_rays": hits.hit_overflow_rays}
        if len(bvh.triangles) <= REFERENCE_TRIANGLES:
            t0 = time.perf_counter()
            frags = ray_fragments(scene, origins, directions)
            row["reference_ms"] = (time.perf_counter() - t0) * 1e3
            row["reference_hits"] = int(len(frags.t))
            row["speedup"] = row["reference_ms"] / row["query_ms"]
        rows.append(row)
    return rows


def cut_open_blob(n: int = 32) -> Scene:
    """A Gaussian blob with the octant towards a point light cut away (a pure-region cutter)."""
    x = np.linspace(-1, 1, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    data = (np.exp(-3 * ((X - 0.2) ** 2 + Y**2 + 1.5 * Z**2)) * 200).astype(np.uint8)
    volume = Volume(data, spacing=1.5, name="blob")
    tf = TransferFunction([[0, 0, 0.3, 1, 0], [60, 0, 0.3, 1, 0], [200, 0.6, 0.9, 1, 0.6]], name="cool")
    c = 0.75 * (n - 1)
    cutter = Leaf(material=Material(), boundary=Mesh.box((c, -10.0, c), (3 * c, 3 * c, 3 * c)), name="cutter")
    blob = Leaf(volume=volume, transfer_function=tf, name="blob")
    return Scene([Difference(blob, cutter)], lights=[Light("point", position=(3.5 * c, 1.2 * c, 4 * c), intensity=1.5)])


def _shadow_rows(tier, glctx) -> list:
    from ..reference.lighting import render_l1_traced_reference

    scene = cut_open_blob()
    centre = np.full(3, 0.75 * 31)
    size = tier["viewport"]
    camera = Camera(eye=centre + np.array([30.0, -100.0, 50.0]), target=centre, up=(0, 0, 1), fov_y=35.0,
                    width=size, height=size)
    reference = render_l1_traced_reference(scene, camera)
    rows = []
    for model, geometry in (("phong", "boxes"), ("l1", "boxes"), ("l1", "meshes")):
        renderer = FragmentListRenderer(scene, RenderOptions(lighting=model, shadow_geometry=geometry), glctx)
        try:
            image = renderer.render(camera).image  # compile and warm up
            times = [renderer.render(camera).timings_ms["total"] for _ in range(tier["repeats"])]
        finally:
            renderer.release()
        diff = np.abs(image - reference)
        rows.append({"section": "shadows", "model": model, "shadow_geometry": geometry if model != "phong" else "-",
                     "viewport": f"{size}x{size}", "median_ms": statistics.median(times), "min_ms": min(times),
                     "max_ms": max(times), "max_abs": float(diff.max()) if model != "phong" else None,
                     "rms": float(np.sqrt((diff**2).mean())) if model != "phong" else None})
    boxes = next(r["median_ms"] for r in rows if r["shadow_geometry"] == "boxes")
    for r in rows:
        r["ratio"] = r["median_ms"] / boxes
    return rows


def run(quick=False, full=False, backend=None):
    tier = TIERS["quick" if quick else "full" if full else "default"]
    glctx = shared_context(backend)
    glctx.make_current()
    device = glctx.info["renderer"]
    records = [{**r, "device": device} for r in _bvh_rows(tier, glctx) + _shadow_rows(tier, glctx)]
    return records, COLUMNS


def plot(records: list, out_dir) -> list:
    """``raytrace_bvh.png``: build time and GPU memory against triangles, log-log."""
    from pathlib import Path

    plt = pyplot("raytrace")
    if plt is None:
        return []
    rows = sorted((r for r in records if r.get("section") == "bvh_build"), key=lambda r: r["triangles"])
    if not rows:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    tris = [r["triangles"] for r in rows]
    a.loglog(tris, [r["build_s"] for r in rows], "o-")
    a.set_xlabel("triangles")
    a.set_ylabel("build time (s, median)")
    a.set_title("binned-SAH BVH build (numpy)")
    b.loglog(tris, [r["mib"] for r in rows], "o-")
    b.set_xlabel("triangles")
    b.set_ylabel("GPU memory (MiB)")
    b.set_title("BVH nodes + triangles")
    fig.tight_layout()
    path = out_dir / "raytrace_bvh.png"
    save_figure(fig, path)
    return [str(path)]
