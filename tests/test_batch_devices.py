"""EGL device selection (issue 18: one worker per GPU on a multi-GPU node).

This machine has one EGL device (Mesa's llvmpipe, ``EGL_MESA_device_software``): what runs here is
device 0, the refusal of an index beyond the devices, the slot → device rule on made-up device lists,
and a 2-worker ``LocalCluster`` with ``gpus_per_node`` (a few seconds to start each).
"""
from __future__ import annotations

import pytest

from glvol.batch.worker import assign_device
from glvol.errors import UnsupportedContextError
from glvol.gl.context import DEVICE_ENV, create_context, egl_devices

GPU, SOFTWARE = {"software": False}, {"software": True}


def _devices(*kinds) -> list:
    return [dict(kind, index=i) for i, kind in enumerate(kinds)]


@pytest.fixture
def no_device_env(monkeypatch):
    monkeypatch.delenv(DEVICE_ENV, raising=False)


def test_egl_lists_at_least_one_device():
    devices = egl_devices()
    assert len(devices) >= 1 and [d["index"] for d in devices] == list(range(len(devices)))


def test_a_context_on_device_0_reports_device_0(no_device_env):
    glctx = create_context("egl", device=0)
    try:
        assert glctx.device == 0 and glctx.info["device"] == 0 and glctx.info["renderer"]
    finally:
        glctx.release()


def test_a_device_index_beyond_the_devices_is_refused_in_one_line(no_device_env):
    missing = len(egl_devices())
    with pytest.raises(UnsupportedContextError, match=f"EGL device {missing} does not exist") as caught:
        create_context("auto", device=missing)
    assert "\n" not in str(caught.value) and "apt-get" not in str(caught.value)


def test_a_device_that_contradicts_glcontexts_variable_is_refused(monkeypatch):
    monkeypatch.setenv(DEVICE_ENV, "0")
    with pytest.raises(UnsupportedContextError, match=f"{DEVICE_ENV}=0 selects device 0"):
        create_context("egl", device=1)


def test_gpus_per_node_puts_worker_i_on_device_i_mod_g():
    assert [assign_device(slot, 2, []) for slot in range(5)] == [0, 1, 0, 1, 0]


def test_the_automatic_rule_cycles_over_the_hardware_devices_only():
    devices = _devices(GPU, GPU, GPU, SOFTWARE)  # e.g. 3 NVIDIA GPUs and Mesa's surfaceless device
    assert [assign_device(slot, None, devices) for slot in range(4)] == [0, 1, 2, 0]


def test_the_automatic_rule_keeps_the_default_device_with_fewer_than_two_gpus():
    assert {assign_device(0, None, _devices(SOFTWARE)), assign_device(3, None, _devices(GPU, SOFTWARE)),
            assign_device(None, 2, [])} == {None}


def test_glvol_info_lists_the_egl_devices_and_takes_device(capsys, no_device_env):
    from cli.main import main

    assert main(["info", "--device", "0"]) == 0
    out = capsys.readouterr().out
    assert f"egl_devices                         {len(egl_devices())}" in out and "egl_device_0 " in out


def test_glvol_info_refuses_a_missing_device_in_one_line_with_exit_2(capsys, no_device_env):
    from cli.main import main

    assert main(["info", "--device", str(len(egl_devices()))]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("glvol: error: EGL device") and "does not exist" in err and "\n" not in err


@pytest.fixture(scope="module")
def cluster_module():
    pytest.importorskip("distributed", reason="pip install 'dask[distributed]' (a glvol dependency)")
    from glvol.batch.cluster import ClusterSpec, open_cluster

    return ClusterSpec, open_cluster


def test_two_local_workers_with_one_gpu_per_node_share_device_0(cluster_module, no_device_env):
    ClusterSpec, open_cluster = cluster_module
    with open_cluster(ClusterSpec(workers=2, gpus_per_node=1)) as cluster:
        info = cluster.worker_info()
    assert sorted(i["slot"] for i in info) == [0, 1] and {i["device"] for i in info} == {0}


def test_more_gpus_per_node_than_egl_devices_is_refused_before_the_batch(cluster_module, no_device_env):
    ClusterSpec, open_cluster = cluster_module
    gpus = len(egl_devices()) + 1
    with open_cluster(ClusterSpec(workers=2, gpus_per_node=gpus)) as cluster:
        with pytest.raises(UnsupportedContextError, match=f"--gpus-per-node {gpus}, but worker . on .* sees"):
            cluster.worker_info()
