"""Every ``glvol bench`` writes plots (issue 18: "the plots exist for every bench"); the device and
volume-I/O plots from records of their shape."""
import importlib

import pytest

from glvol.bench import BENCHMARKS

pytest.importorskip("matplotlib")


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_every_benchmark_has_a_plot(name):
    # glvol.bench.run prints "plot: PATH" for each file a module's plot() writes.
    assert callable(getattr(importlib.import_module(BENCHMARKS[name][0]), "plot", None))


def test_the_device_plot_shows_each_case_against_the_raw_fetch(tmp_path):
    from glvol.bench import device

    base = {"volume": "128^3 float32", "viewport": "256x256"}
    records = [{**base, "case": "raw trilinear fetch", "msamples_per_s": 900.0, "ratio_to_raw": 1.0},
               {**base, "case": "ray kernel, unshaded", "msamples_per_s": 400.0, "ratio_to_raw": 0.44},
               {**base, "case": "VTK GPU ray cast (peer), unshaded"}]  # no rate: not drawn
    written = device.plot(records, tmp_path)
    assert [p.name for p in written] == ["device.png"] and written[0].read_bytes()[:4] == b"\x89PNG"


def test_the_volume_io_plot_shows_read_and_write_per_format(tmp_path):
    from glvol.bench import volume_io

    records = [{"volume": "ct 64x64x32 int16", "format": fmt, "case": case, "mb_per_s": mbs, "file_mb": 0.26}
               for fmt, case, mbs in (("NIfTI", "read", 900.0), ("NIfTI", "write", 400.0), ("NRRD gzip", "read", 80.0),
                                      ("NRRD gzip", "write", 20.0))]
    records.append({"volume": "ct", "format": "NIfTI-1, rotated affine (float32 srow)", "case": "accuracy"})
    written = volume_io.plot(records, tmp_path)
    assert [p.name for p in written] == ["volume_io.png"] and written[0].read_bytes()[:4] == b"\x89PNG"


def test_a_plot_without_rows_writes_nothing(tmp_path):
    from glvol.bench import device, volume_io

    assert device.plot([], tmp_path) == [] and volume_io.plot([], tmp_path) == []
    assert not list(tmp_path.iterdir())


def test_the_adaptive_plot_draws_ssim_against_rays_per_method(tmp_path):
    from glvol.bench import adaptive

    records = [{"section": "quality", "scene": "mean of 2", "fraction": f, "method": m, "ssim": s}
               for m, pairs in (("guided", ((0.06, 0.9), (0.25, 0.97))), ("regular", ((0.06, 0.8), (0.25, 0.93))))
               for f, s in pairs]
    records.append({"section": "frame time", "scene": "bunny", "median_ms": 12.0})
    written = adaptive.plot(records, tmp_path)
    assert [p.name for p in written] == ["adaptive_quality.png"] and written[0].read_bytes()[:4] == b"\x89PNG"
