"""Tumor accessibility (thesis Chapter 6): the target as a light source, blockers as its shadows.

The host-side half: inputs and preprocessing (6.2.1, 6.3.1) and a float64 numpy reference of the
four path-safety value kinds (6.2.2). See docs/access.md.

>>> from glvol import access, datasets
>>> labels = datasets.volume("chest_labels")                                   # doctest: +SKIP
>>> lesion = access.synthetic_lesion(access.label_region(labels, 5), 20.0, seed=0)   # doctest: +SKIP
>>> blocker = access.blocker_from_labels(labels, access.chest_rfa_table())     # doctest: +SKIP
>>> case = access.prepare(lesion.target, [blocker], roi_radius_mm=40, spacing_mm=4)  # doctest: +SKIP
>>> svv = access.reference.path_safety(case, "svv")["svv"]                     # doctest: +SKIP

Modules, one concept each: ``levels`` (vulnerability levels → weights), ``level_table`` (label →
level, TOML), ``label_names``, ``presets``, ``grid_input`` (one input grid), ``blocker``
(blocking inputs), ``margin`` (the Gaussian safety margin), ``blocking`` (the combined b(x)),
``target`` (mask, surface elements, centroid), ``lesions`` (synthetic and dataset lesions),
``grid`` (output grid, ROI), ``case`` (everything a kernel reads), ``kinds`` (SVV, ISBV, IVBV,
BVV), ``result`` (a path-safety volume), ``reference`` (the float64 numpy reference), ``gpu`` (the
brute-force kernel of Algorithm 4, ``glsl/access/``), ``chunks`` (its dispatches), ``fast`` (the
fast method: clustered target elements, empty-space skipping from ``empty``, an exact pass near
the class thresholds), ``refine`` (its optional coarse-to-fine output), ``classes`` (safe /
medium / unsafe).

>>> values = access.gpu.path_safety(case)                                       # doctest: +SKIP
>>> fast = access.fast.path_safety_fast(case, "svv")                             # doctest: +SKIP

Built on path safety (6.2.3, 6.2.4, 6.5.1, Table 6.2): ``area`` (the area-safety geometry: PCA
ellipsoid, extrusion, safe clusters, PLY), ``trajectory`` (a needle's scores), ``mpr`` (2D slices
with thick area-safety lines), ``view`` (the 3D view as a scene file), ``palette`` (their colours),
``respiration`` (breathing phases), ``files`` (reading path-safety folders back).

>>> geometry = access.area_safety(lesion.target, access.path_safety_criterion(values["svv"]))  # doctest: +SKIP
>>> access.trajectory_score(entry, target, values, geometry).area_safety_percent         # doctest: +SKIP
"""
from . import area, classes, fast, files, gpu, mpr, palette, reference, refine, respiration, trajectory, view
from .area import AreaSafety, area_safety, blocking_criterion, load_area_safety, path_safety_criterion
from .files import load_path_safety
from .respiration import Breathing, path_safety_breathing
from .trajectory import TrajectoryScore, trajectory_score
from .blocker import Blocker, blocker_from_labels, blocker_from_map, blocker_from_mask
from .blocking import BlockingField, blocking_field
from .case import SVV_EPSILON, AccessCase, prepare
from .grid import OutputGrid, output_grid
from .kinds import KINDS, ValueKind, kind_of
from .label_names import aal_names, cgal_liver_names, totalsegmentator_names
from .lesions import Lesion, cgal_lesion_target, label_region, mni_brain_tumor, synthetic_lesion, threshold_region
from .level_table import LevelTable, level_table_from_toml
from .levels import IMPASSABLE_WEIGHT, LevelScale
from .margin import MARGIN_MM, apply_margin, margin_sigma_mm
from .presets import PRESETS, aal_brain_table, cgal_liver_table, chest_rfa_table, engine_block
from .result import PathSafety
from .target import SurfaceElements, Target, target_from_labels, target_from_mask

__all__ = [
    "classes", "fast", "gpu", "reference", "refine", "area", "files", "mpr", "palette", "respiration", "trajectory", "view",
    "AreaSafety", "area_safety", "blocking_criterion", "load_area_safety", "path_safety_criterion", "load_path_safety",
    "Breathing", "path_safety_breathing", "TrajectoryScore", "trajectory_score",
    "Blocker", "blocker_from_labels", "blocker_from_map", "blocker_from_mask",
    "BlockingField", "blocking_field", "SVV_EPSILON", "AccessCase", "prepare", "OutputGrid", "output_grid",
    "KINDS", "ValueKind", "kind_of", "aal_names", "cgal_liver_names", "totalsegmentator_names",
    "Lesion", "cgal_lesion_target", "label_region", "mni_brain_tumor", "synthetic_lesion", "threshold_region",
    "LevelTable", "level_table_from_toml", "IMPASSABLE_WEIGHT", "LevelScale",
    "MARGIN_MM", "apply_margin", "margin_sigma_mm",
    "PRESETS", "aal_brain_table", "cgal_liver_table", "chest_rfa_table", "engine_block",
    "PathSafety", "SurfaceElements", "Target", "target_from_labels", "target_from_mask",
]
