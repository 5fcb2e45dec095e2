"""A 2-worker Dask LocalCluster (processes, one thread each) gives what one process gives, bit for bit.

One cluster for the module (starting one costs a few seconds); 8 DRRs of a 24³ pelvis at 32² in
shards of 2 (4 tasks). The single-process reference is written once, by the same code in this process.
The registration study (4 registrations of the tiny configuration) takes 15 s on an idle machine,
most of it in compiling the adjoint kernels once per worker (2 minutes at load 14).
"""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest

pytest.importorskip("distributed", reason="pip install 'dask[distributed]' (a glvol dependency)")

from distributed import WorkerPlugin  # noqa: E402

from glvol.batch import read_dataset, write_dataset  # noqa: E402
from glvol.batch.cluster import ClusterSpec, open_cluster  # noqa: E402
from glvol.drr import AttenuationVolume  # noqa: E402
from glvol.phantoms import pelvis_ct  # noqa: E402

COUNT, SIZE, SHARD = 8, 32, 2
OPTIONS = dict(size_px=SIZE, shard_size=SHARD, photons=1e4, seed=11, progress="quiet")


@pytest.fixture(scope="module")
def volume():
    return AttenuationVolume.from_hu(pelvis_ct((24, 24, 24), 8.0))


@pytest.fixture(scope="module")
def cluster():
    with open_cluster(ClusterSpec(workers=2)) as c:
        yield c


@pytest.fixture(scope="module")
def reference(volume, tmp_path_factory):
    folder = tmp_path_factory.mktemp("one-process")
    write_dataset(volume, folder, COUNT, **OPTIONS)
    return _samples(folder)


def _samples(folder) -> list:
    return list(read_dataset(folder))


def _equal(a: list, b: list) -> bool:
    return len(a) == len(b) and all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in x)


def test_the_cluster_has_two_worker_processes_with_one_llvmpipe_thread_each(cluster):
    info = cluster.worker_info()
    assert len({i["pid"] for i in info}) == 2 and {i["LP_NUM_THREADS"] for i in info} == {"1"}


def test_two_workers_reproduce_one_process_bit_for_bit(cluster, volume, reference, tmp_path):
    report = write_dataset(volume, tmp_path / "d", COUNT, cluster=cluster, **OPTIONS)
    assert report.rendered == COUNT and not report.failures
    assert _equal(_samples(tmp_path / "d"), reference)


def test_a_rerun_on_the_cluster_skips_the_done_shards(cluster, volume, tmp_path):
    write_dataset(volume, tmp_path / "d", COUNT, cluster=cluster, **OPTIONS)
    again = write_dataset(volume, tmp_path / "d", COUNT, cluster=cluster, **OPTIONS)
    assert (again.rendered, again.skipped) == (0, COUNT)


def test_a_bad_task_is_reported_with_its_worker_and_the_others_finish(cluster, volume, reference, tmp_path):
    x = np.array([s["pose_x"] for s in reference])
    x[5, 1] = 4000.0  # DRR 5 (shard 2) 4 m away: no ray meets the CT
    report = write_dataset(volume, tmp_path / "d", COUNT, cluster=cluster, poses=x, **OPTIONS)
    assert [f.task["shard"] for f in report.failures] == [2]
    assert "DRR 5" in report.failures[0].error and report.failures[0].worker.startswith("tcp://")
    assert report.rendered == COUNT - SHARD


class _KillFirstTask(WorkerPlugin):
    """Kills the worker process (os._exit) when the first DRR task starts on it, once per marker file."""

    name = "kill-first-task"

    def __init__(self, marker: str):
        self.marker = marker

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and "render_shard" in str(key) and not os.path.exists(self.marker):
            with open(self.marker, "w") as f:
                f.write(str(os.getpid()))
            os._exit(1)


def test_a_killed_workers_task_is_retried_and_the_result_is_unchanged(cluster, volume, reference, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    marker = tmp_path / "killed"
    cluster.client.register_plugin(_KillFirstTask(str(marker)))
    try:
        report = write_dataset(volume, tmp_path / "d", COUNT, cluster=cluster, **OPTIONS)
    finally:
        cluster.client.unregister_worker_plugin(_KillFirstTask.name)
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists()  # a worker did die mid-batch
    assert not report.failures and _equal(_samples(tmp_path / "d"), reference)


def test_a_registration_study_on_two_workers_equals_the_one_process_study(cluster, glctx, tmp_path):
    from glvol.bench import registration as bench

    config = dict(bench.tiny_config(), methods=["AD trilinear"])
    here = bench.experiment(config, glctx, tmp_path / "here.runs.jsonl", progress=False)
    there = bench.experiment(config, glctx, tmp_path / "there.runs.jsonl", progress=False, cluster=cluster)

    def runs(records):
        return [(r["key"], r["final_mtre_mm"], r["evaluations"], r["e_per_level"]) for r in records
                if r["section"] == "run"]

    assert len(runs(here)) == 4 and runs(there) == runs(here)
