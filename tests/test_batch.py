"""glvol.batch in one process: task keys, progress, failures, Ctrl-C, DRR datasets and their reader.

The same tasks on a 2-worker Dask cluster: tests/test_batch_cluster.py.
"""
from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

from glvol.batch import PoseDistribution, Progress, read_dataset, read_shards, run_tasks, task_key, write_dataset
from glvol.batch.drr_dataset import DatasetError, load_manifest
from glvol.drr import AttenuationVolume, CArm, Pose, carm_orientation
from glvol.phantoms import pelvis_ct

#: The small dataset of these tests: 6 DRRs of a 24³ pelvis at 32², shards of 2.
COUNT, SIZE, SHARD = 6, 32, 2


@pytest.fixture(scope="module")
def volume():
    return AttenuationVolume.from_hu(pelvis_ct((24, 24, 24), 8.0))


def _write(volume, folder, **kw):
    options = dict(size_px=SIZE, shard_size=SHARD, photons=1e4, seed=5, progress="quiet")
    options.update(kw)
    return write_dataset(volume, folder, kw.pop("count", COUNT), **{k: v for k, v in options.items() if k != "count"})


def _images(folder) -> np.ndarray:
    return np.stack([s["image"] for s in read_dataset(folder, fields=["image"])])


# ---- task keys ---------------------------------------------------------------------------------


def test_task_key_is_the_same_for_equal_inputs():
    a = task_key("k", {"x": np.arange(3.0), "n": 2, "s": "a"})
    assert a == task_key("k", {"s": "a", "n": 2, "x": np.arange(3.0)})


def test_task_key_changes_with_an_array_value_a_float_or_the_kind():
    base = task_key("k", {"x": np.arange(3.0), "f": 0.1})
    assert base != task_key("k", {"x": np.arange(3.0) + 1e-12, "f": 0.1})
    assert base != task_key("k", {"x": np.arange(3.0), "f": 0.1 + 1e-16 * 2})
    assert base != task_key("j", {"x": np.arange(3.0), "f": 0.1})


# ---- progress ----------------------------------------------------------------------------------


def test_progress_prints_plain_lines_when_not_a_terminal():
    out = io.StringIO()
    with Progress(2, "job", "auto", stream=out, interval_s=0.0, unit="shards") as p:
        p.update()
        p.update(failed=True)
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith("job: 2/2 shards (100 %), 1 failed")


def test_progress_prints_nothing_when_quiet():
    out = io.StringIO()
    with Progress(2, "job", "quiet", stream=out) as p:
        p.update()
        p.failure("task 1 failed")
    assert out.getvalue() == ""


# ---- the engine in one process -----------------------------------------------------------------


def _square_unless_three(x):
    if x == 3:
        raise ValueError(f"bad input {x}")
    return x * x


def _interrupt_at_three(x):
    if x == 3:
        raise KeyboardInterrupt
    return x


def test_a_failed_task_is_reported_with_its_input_and_the_batch_goes_on():
    report = run_tasks(_square_unless_three, [1, 2, 3, 4], describe=lambda t: {"x": t})
    assert report.results == [1, 4, 16]
    assert [(f.task, f.error) for f in report.failures] == [({"x": 3}, "ValueError: bad input 3")]


def test_ctrl_c_stops_the_batch_and_keeps_what_is_done():
    kept = []
    report = run_tasks(_interrupt_at_three, [1, 2, 3, 4], on_result=lambda t, r: kept.append(r))
    assert report.interrupted and kept == [1, 2] and report.results == [1, 2]


# ---- DRR datasets ------------------------------------------------------------------------------


def test_a_drr_does_not_depend_on_the_shard_size(volume, tmp_path):
    _write(volume, tmp_path / "a")
    _write(volume, tmp_path / "b", shard_size=4)
    assert np.array_equal(_images(tmp_path / "a"), _images(tmp_path / "b"))


def _carm_of(manifest: dict, sample: dict) -> CArm:
    d = manifest["detector"]
    return CArm(tuple(d["size_px"]), tuple(d["pixel_mm"]), d["source_to_detector_mm"], d["source_to_isocentre_mm"],
                world_from_carm=carm_orientation(*sample["carm_angles_deg"]))


def test_the_images_are_the_gpu_drrs_at_the_stored_poses(volume, tmp_path):
    # noise-free: the stored image is the DRR of the stored pose and C-arm, rendered again here
    from glvol.drr.gpu import DrrRenderer

    report = _write(volume, tmp_path / "d", photons=None, distribution=PoseDistribution("carm", 10.0, 5.0))
    sample = list(read_dataset(tmp_path / "d"))[3]
    carm = _carm_of(report.manifest, sample)
    renderer = DrrRenderer(volume)
    try:
        again = renderer.render(carm, Pose.centred(volume, sample["pose_x"])).line_integral
    finally:
        renderer.release()
    assert np.array_equal(sample["image"], again.astype(np.float32))


def test_projection_volume_sends_a_ct_point_where_the_pose_and_carm_put_it(volume, tmp_path):
    report = _write(volume, tmp_path / "d", count=2, distribution=PoseDistribution("carm", 30.0, 10.0))
    sample = list(read_dataset(tmp_path / "d"))[1]
    p_volume = np.array([10.0, -20.0, 30.0])  # mm in the CT frame
    uvw = sample["projection_volume"] @ np.append(p_volume, 1.0)
    expected = _carm_of(report.manifest, sample).project(Pose.centred(volume, sample["pose_x"]).map_points(p_volume))
    assert np.allclose(uvw[:2] / uvw[2], np.ravel(expected)[:2], atol=1e-9)


def test_a_rerun_skips_the_done_shards_and_renders_a_missing_one(volume, tmp_path):
    _write(volume, tmp_path / "d")
    assert _write(volume, tmp_path / "d").rendered == 0
    (tmp_path / "d" / "shard-00001.npz").unlink()
    again = _write(volume, tmp_path / "d")
    assert (again.rendered, again.skipped) == (SHARD, COUNT - SHARD)


def test_a_bad_pose_fails_its_shard_and_the_others_are_written(volume, tmp_path):
    x = np.zeros((COUNT, 6))
    x[3, 0] = 5000.0  # 5 m to the side: no ray meets the CT
    report = _write(volume, tmp_path / "d", poses=x)
    assert [f.task["shard"] for f in report.failures] == [1]
    assert "DRR 3: no ray meets the CT" in report.failures[0].error
    manifest = load_manifest(tmp_path / "d")
    assert [s["shard"] for s in manifest["shards"]] == [0, 2] and not manifest["complete"]
    assert manifest["failures"][0]["shard"] == 1


def test_a_folder_of_another_configuration_is_refused(volume, tmp_path):
    _write(volume, tmp_path / "d", count=2)
    with pytest.raises(DatasetError, match="another configuration"):
        _write(volume, tmp_path / "d", count=2, seed=6)


def test_the_manifest_lists_every_shard_with_its_drr_range(volume, tmp_path):
    _write(volume, tmp_path / "d", count=5)
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    assert [(s["first"], s["count"]) for s in manifest["shards"]] == [(0, 2), (2, 2), (4, 1)]
    assert [len(s["index"]) for s in read_shards(tmp_path / "d")] == [2, 2, 1]


def test_reading_a_dataset_imports_neither_opengl_nor_dask(volume, tmp_path):
    _write(volume, tmp_path / "d", count=2)
    code = ("import sys; from glvol.batch import read_dataset; n = sum(1 for _ in read_dataset(sys.argv[1])); "
            "print(n, 'moderngl' in sys.modules, 'distributed' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "d")], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["2", "False", "False"]


def test_the_cli_writes_a_dataset_in_this_process(volume, tmp_path):
    from cli.main import main
    from glvol.io import save_volume

    ct = tmp_path / "ct.nii.gz"
    save_volume(pelvis_ct((24, 24, 24), 8.0), ct)
    rc = main(["drr", "dataset", str(ct), "-o", str(tmp_path / "d"), "--count", "3", "--size", "16", "--workers", "0",
               "--quiet", "--distribution", "carm", "--primary=-20,20"])
    assert rc == 0 and load_manifest(tmp_path / "d")["drrs_written"] == 3


def test_sigterm_stops_the_cli_cleanly_and_keeps_the_finished_shards(tmp_path):
    import os
    import signal
    import time

    from glvol.io import save_volume

    ct = tmp_path / "ct.nii.gz"
    save_volume(pelvis_ct((24, 24, 24), 8.0), ct)
    out = tmp_path / "d"
    command = [sys.executable, "-m", "cli.main", "drr", "dataset", str(ct), "-o", str(out), "--count", "4000",
               "--size", "32", "--shard-size", "2", "--workers", "0", "--quiet"]
    proc = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out.exists() and any(p.name.startswith("shard-") for p in out.iterdir())):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    manifest = load_manifest(out)
    assert proc.returncode == 130 and "interrupted" in err
    assert not manifest["complete"] and 1 <= len(manifest["shards"]) < 2000
    assert sorted(p.name for p in out.iterdir()) == sorted([s["file"] for s in manifest["shards"]] + ["manifest.json"])
