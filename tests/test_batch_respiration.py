"""Respiration phases as batch tasks (glvol.batch.respiration_tasks) equal one process, bit for bit.

The case is test_access_respiration's "clear at rest, blocked at mid-cycle" (a ball target rising 8 mm under a
vessel, 3 phases, a tiny output grid), by the GPU brute force: in one process
(glvol.access.respiration.path_safety_breathing) and with each phase a task, in this process and on a 2-worker
LocalCluster (a few seconds to start).
"""
from __future__ import annotations

import numpy as np
import pytest

from glvol import access
from glvol.access import respiration
from glvol.batch import respiration_tasks
from glvol.batch.respiration_tasks import path_safety_breathing_tasks
from glvol.errors import AccessError

from access_cases import ball_blocker, ball_target
from test_access_cli import common, label_files  # noqa: F401 (a fixture)

KINDS = ["svv", "bvv"]


@pytest.fixture(scope="module")
def inputs():
    target = ball_target((0.0, 0.0, 0.0), 2.0)
    blocker = ball_blocker((0.0, 20.0, 4.5), 2.5, shape=(48, 48, 48), name="vessel")
    breathing = respiration.Breathing((0.0, 0.0, 0.0), phases=3, amplitude_mm=8.0, falloff_mm=6.0,
                                      direction=(0, 0, 1))
    options = dict(margin_mm=0.0, grid=access.output_grid((0.0, 40.0, 0.0), 1.0, 0.5), step_mm=0.5)
    return target, [blocker], breathing, options


@pytest.fixture(scope="module")
def one_process(inputs, glctx):
    target, blockers, breathing, options = inputs
    return respiration.path_safety_breathing(target, blockers, breathing, KINDS, **options)


def _assert_same(got, want) -> None:
    (combined, phases), (want_combined, want_phases) = got, want
    assert len(phases) == len(want_phases) == 3
    for g, w in [(combined, want_combined)] + list(zip(phases, want_phases)):
        assert sorted(g) == sorted(w)
        for kind in w:
            np.testing.assert_array_equal(g[kind].values, w[kind].values)  # NaN outside the ROI on both
            np.testing.assert_array_equal(g[kind].grid.world_from_voxel, w[kind].grid.world_from_voxel)


def test_the_phases_differ_so_the_comparison_means_something(one_process):
    _, phases = one_process
    assert not np.array_equal(phases[0]["svv"].values, phases[1]["svv"].values, equal_nan=True)


def test_phases_as_tasks_in_this_process_give_the_one_process_volumes_bit_for_bit(inputs, one_process):
    target, blockers, breathing, options = inputs
    _assert_same(path_safety_breathing_tasks(target, blockers, breathing, KINDS, progress="quiet", **options),
                 one_process)


def test_two_workers_give_the_one_process_volumes_bit_for_bit(inputs, one_process):
    pytest.importorskip("distributed", reason="pip install 'dask[distributed]' (a glvol dependency)")
    from glvol.batch.cluster import ClusterSpec, open_cluster

    target, blockers, breathing, options = inputs
    with open_cluster(ClusterSpec(workers=2)) as cluster:
        got = path_safety_breathing_tasks(target, blockers, breathing, KINDS, cluster=cluster, progress="quiet",
                                          **options)
    _assert_same(got, one_process)


def test_a_failing_phase_is_reported_with_its_phase_and_gives_no_volume(inputs, monkeypatch):
    real = respiration_tasks._path_safety

    def second_fails(case, task):
        if task.phase == 1:
            raise RuntimeError("device lost")
        return real(case, task)

    monkeypatch.setattr(respiration_tasks, "_path_safety", second_fails)
    target, blockers, breathing, options = inputs
    with pytest.raises(AccessError, match=r"1 of 3 phases failed.*'phase': 1.*RuntimeError: device lost"):
        path_safety_breathing_tasks(target, blockers, breathing, KINDS, progress="quiet", **options)


def test_the_cli_runs_the_phases_on_one_cluster_and_writes_the_one_process_volumes(glctx, label_files, tmp_path,
                                                                                  capsys):
    from cli.main import main
    from glvol import io

    argv = ["--target-label", "4", "--kinds", "svv", "--phases", "3", "--amplitude", "3"]
    assert main(common(label_files, tmp_path / "one") + argv) == 0
    capsys.readouterr()
    assert main(common(label_files, tmp_path / "two") + argv + ["--workers", "2"]) == 0
    err = capsys.readouterr().err
    assert err.count("local Dask cluster: 2 worker processes") == 1 and "3 phases as tasks" in err
    np.testing.assert_array_equal(io.load_volume(tmp_path / "two" / "svv.nii.gz").data,
                                  io.load_volume(tmp_path / "one" / "svv.nii.gz").data)
