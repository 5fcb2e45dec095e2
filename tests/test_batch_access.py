"""Path safety split by output chunks as batch tasks (glvol.batch.access_tasks) equals one process, bit for bit.

The case is test_access_gpu's "two blockers" (Fig. 6.4: two vulnerable balls; a 9³ output grid),
computed once by glvol.access.gpu.path_safety in this process; the chunks run in this process and on
a 2-worker LocalCluster (processes, one thread, LP_NUM_THREADS=1; a few seconds to start).
"""
from __future__ import annotations

import numpy as np
import pytest

from glvol.access import gpu
from glvol.batch import access_tasks
from glvol.batch.access_tasks import output_chunks, path_safety_tasks
from glvol.errors import AccessError

from access_cases import two_blockers
from test_access_cli import common, label_files  # noqa: F401 (a fixture)


@pytest.fixture(scope="module")
def case():
    return two_blockers()


@pytest.fixture(scope="module")
def one_process(case):
    return gpu.path_safety(case)


def _assert_same_volumes(got: dict, want: dict) -> None:
    assert sorted(got) == sorted(want)
    for kind in want:
        np.testing.assert_array_equal(got[kind].values, want[kind].values)  # NaN outside the ROI on both


def test_the_chunks_cover_every_roi_voxel_once(case):
    pieces = output_chunks(case, 5)
    together = np.concatenate(pieces)
    assert len(pieces) == 5 and np.array_equal(np.sort(together), np.flatnonzero(gpu._gpu_roi(case.grid)))


def test_chunks_in_this_process_give_the_one_process_volume_bit_for_bit(case, one_process):
    _assert_same_volumes(path_safety_tasks(case, chunks=5, progress="quiet"), one_process)


def test_a_failing_chunk_is_reported_with_its_input_and_gives_no_volume(case, monkeypatch):
    real = access_tasks._chunk_sums

    def second_fails(c, task):
        if task.number == 1:
            raise RuntimeError("device lost")
        return real(c, task)

    monkeypatch.setattr(access_tasks, "_chunk_sums", second_fails)
    with pytest.raises(AccessError, match=r"1 of 3 output chunks failed.*'chunk': 1.*RuntimeError: device lost"):
        path_safety_tasks(case, chunks=3, progress="quiet")


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("distributed", reason="pip install 'dask[distributed]' (a glvol dependency)")
    from glvol.batch.cluster import ClusterSpec, open_cluster

    with open_cluster(ClusterSpec(workers=2)) as c:
        yield c


def test_two_workers_give_the_one_process_volume_bit_for_bit(case, one_process, cluster):
    _assert_same_volumes(path_safety_tasks(case, cluster=cluster, chunks=6, progress="quiet"), one_process)


def _kernel_id(key):
    """On a worker: id() of the PathSafetyKernel it keeps for case ``key`` (None: none)."""
    from glvol.batch.worker import cached_scenes, scene_resource

    scene = ("access", key, None)
    return id(scene_resource(scene, lambda: None)) if scene in cached_scenes() else None


def test_a_worker_keeps_its_kernel_of_the_case_for_later_chunks_and_runs(case, cluster):
    import sys

    import cloudpickle

    key = access_tasks.case_digest(case)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    try:
        path_safety_tasks(case, ["isbv"], cluster=cluster, chunks=8, progress="quiet")
        first = cluster.client.run(_kernel_id, key)
        path_safety_tasks(case, ["bvv"], cluster=cluster, chunks=8, progress="quiet")
        second = cluster.client.run(_kernel_id, key)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    held = {w: i for w, i in first.items() if i is not None}
    assert held and all(second[w] == i for w, i in held.items())


def test_the_cli_with_two_workers_writes_the_volumes_of_one_process_bit_for_bit(glctx, label_files, tmp_path, capsys):
    from cli.main import main
    from glvol import io

    argv = common(label_files, tmp_path / "one") + ["--target-label", "4", "--kinds", "svv,isbv"]
    assert main(argv) == 0
    assert main(common(label_files, tmp_path / "two") + ["--target-label", "4", "--kinds", "svv,isbv",
                                                          "--workers", "2"]) == 0
    assert "local Dask cluster: 2 worker processes" in capsys.readouterr().err
    for kind in ("svv", "isbv"):
        np.testing.assert_array_equal(io.load_volume(tmp_path / "two" / f"{kind}.nii.gz").data,
                                      io.load_volume(tmp_path / "one" / f"{kind}.nii.gz").data)


def test_the_cli_refuses_workers_with_the_fast_method_in_one_line(label_files, tmp_path, capsys):
    from cli.main import main

    argv = common(label_files, tmp_path / "o") + ["--target-label", "4", "--method", "fast", "--workers", "2"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("glvol: error: --workers splits the brute force") and "\n" not in err
