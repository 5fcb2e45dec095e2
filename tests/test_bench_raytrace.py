"""``glvol bench raytrace`` (glvol/bench/raytrace.py) on a tiny tier: its records carry the figures it exists for."""
import pytest

from glvol.bench import raytrace
from glvol.gl.context import shared_context

TINY = {"triangles": (20480,), "repeats": 1, "rays": 64, "viewport": 16}


@pytest.mark.slow
def test_the_bvh_rows_measure_build_time_memory_and_the_query_against_the_reference():
    (row,) = raytrace._bvh_rows(TINY, shared_context())
    assert row["triangles"] == 20480 and row["bytes"] == row["mib"] * 2**20 and row["build_s"] > 0
    assert row["hits"] == row["reference_hits"] and row["speedup"] > 0


@pytest.mark.slow
def test_the_shadow_rows_compare_boxes_and_meshes_in_one_run():
    rows = raytrace._shadow_rows(TINY, shared_context())
    by = {(r["model"], r["shadow_geometry"]): r for r in rows}
    assert by[("l1", "boxes")]["ratio"] == 1.0
    assert by[("l1", "meshes")]["max_abs"] < 0.01 < by[("l1", "boxes")]["max_abs"]
