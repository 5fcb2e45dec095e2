"""Benchmarks behind ``glvol bench NAME``.

Conventions (every benchmark): ``--quick`` finishes in under a minute here with the same
records at smaller sizes, ``--full`` uses the thesis's sizes, ``--json PATH`` writes the
records (scene, sizes, renderer, median/min/max ms and the figures the benchmark exists
for), and a readable table is printed. Times are medians of several runs; ratios are
against a baseline measured in the same run.
"""
from __future__ import annotations

import importlib
import inspect

#: name -> (module, one-line description)
BENCHMARKS = {
    "device": ("glvol.bench.device", "raw trilinear fetch rate vs the ray kernel's samples/s (and VTK on one volume)"),
    "drr": ("glvol.bench.drr", "differentiable DRR: forward time, adjoint (AD) vs numeric (NA) gradient time, "
            "AD/f and NA/AD (thesis Tables 5.2-5.3)"),
    "adaptive": ("glvol.bench.adaptive", "feature-guided adaptive sampling vs regular subsampling: error and time "
                 "per ray fraction (thesis 4.5, 4.7); guaranteed frame time, hard and reactive, vs blending and "
                 "warping (4.4, 4.8)"),
    "lighting": ("glvol.bench.lighting", "thesis Table 3.3: Phong vs L1 (shadows) vs L2 (single scattering) on the MNI "
                 "T1 + grey-matter maps, TFs T1-T4; shadow step and scatter samples vs accuracy"),
    "registration": ("glvol.bench.registration", "2D/3D registration: mTRE, success, capture range, AD vs NA "
                     "gradient and registration times (thesis Tables 5.1-5.3, Figs. 5.3-5.4) on X-rays of an "
                     "independent projector (RTK or numpy Siddon) with Poisson noise, beside the inverse crime "
                     "(glvol's own DRR); resumable"),
    "io": ("glvol.bench.volume_io", "volume files: read/write time, size and exactness per format (NIfTI, NRRD, "
           "MetaImage, npz) against nibabel alone; the affine error NIfTI-1's float32 header would cause"),
    "carm": ("glvol.bench.carm", "C-arm pose from one simulated X-ray of the bead target (thesis 7.1-7.3): decode "
             "success, pose error against the truth, time per stage, TV-L1 iterations against accuracy; decode "
             "under occlusion beside a ChArUco board in the same X-rays; the registration that follows (mTRE)"),
    "gallery": ("glvol.bench.gallery", "TF galleries (thesis 8.2): build time split into analysis and rendering; "
                "thumbnail accuracy vs time (size, step factor); best thumbnail / combination vs presets vs random "
                "TFs against hand-built reference renders"),
    "access": ("glvol.bench.access", "path safety (thesis 6.3): brute-force kernel vs fast method vs numpy reference "
               "against target size and output grid; accuracy against time for step, spacing, margin and the fast "
               "method's knobs; the chest-CT liver case's path-safety stage"),
    "scale": ("glvol.bench.scale", "batch work on Dask: DRRs per second and registrations per minute on 1 process, "
              "1 and 2 local workers, the scheduler's overhead per task (docs/scale.md)"),
    "raytrace": ("glvol.bench.raytrace", "secondary rays (thesis 2.1): BVH build time and memory against triangle "
                 "count (20k-1M), GPU hit queries against the numpy reference; L1 shadows through boxes vs "
                 "boundary meshes + CSG, frame time and error against the float64 reference"),
    "multivolume": ("glvol.bench.multivolume", "thesis scenes C1-C8, S1-S3: fragment lists vs depth peeling, single and dual; "
                    "scaling with volumes and depth; accuracy vs time"),
}


def available() -> dict:
    return {name: doc for name, (_, doc) in BENCHMARKS.items()}


def run(name: str, quick: bool = False, full: bool = False, json_path=None, backend=None, cluster=None,
        quiet: bool = False) -> list:
    """Run benchmark ``name``; returns its records (and writes/prints them). ``cluster`` (a
    :class:`glvol.batch.cluster.ClusterSpec`) and ``quiet`` go to the benchmarks that run batches."""
    from ..errors import GlvolError
    from .report import print_table, write_json

    if name not in BENCHMARKS:
        raise GlvolError(f"unknown benchmark {name!r}; available: {', '.join(BENCHMARKS)}")
    if quick and full:
        raise GlvolError("--quick and --full exclude each other")
    module = importlib.import_module(BENCHMARKS[name][0])
    parameters = inspect.signature(module.run).parameters
    extra = {"json_path": json_path} if "json_path" in parameters else {}
    if cluster is not None and "cluster" not in parameters:
        raise GlvolError(f"glvol bench {name} runs in this process only; --workers, --scheduler and --scheduler-file "
                         "apply to: registration (glvol bench scale starts its own clusters)")
    extra.update({k: v for k, v in (("cluster", cluster), ("quiet", quiet)) if k in parameters and v})
    records, columns = module.run(quick=quick, full=full, backend=backend, **extra)
    title = f"glvol bench {name}" + (" --quick" if quick else " --full" if full else "")
    if isinstance(columns, dict):  # one table per section
        for section, cols in columns.items():
            rows = [r for r in records if r.get("section") == section]
            if rows:
                print_table(rows, cols, title=f"{title}: {section}")
    else:
        print_table(records, columns, title=title)
    if json_path:
        print(f"json: {write_json(json_path, name, records)}")
    if hasattr(module, "plot"):
        from pathlib import Path

        for path in module.plot(records, Path(json_path).parent if json_path else Path("results")):
            print(f"plot: {path}")
    return records
