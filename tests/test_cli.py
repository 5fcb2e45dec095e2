"""The ``glvol`` command line, run in-process through ``cli.main.main(argv)`` (which returns the exit code).

Exit codes: 0 on success; 2 for an error glvol raises on purpose (one line
``glvol: error: ...`` on stderr) and for bad arguments (argparse).

Rendering tests use the ``glctx`` fixture so they skip where no OpenGL 4.3
context can be made; ``datasets`` and the error paths that fail before any GL
work run everywhere.
"""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from cli.main import main
from glvol.imageio import read_exr, read_png

ROOT = pathlib.Path(__file__).resolve().parents[1]
CSG_CUT = str(ROOT / "examples" / "csg_cut.toml")
CSG_CUT_BACKGROUND = (0.05, 0.05, 0.08)


def error_line(stderr: str) -> str:
    """The single ``glvol: error:`` line of stderr (asserts there is exactly one and nothing else)."""
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert len(lines) == 1, f"expected one error line, got: {stderr!r}"
    assert lines[0].startswith("glvol: error: ")
    return lines[0]


# ---- info --------------------------------------------------------------------------


def test_info_prints_renderer_version_and_limits(glctx, capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    keys = {line.split()[0] for line in out.splitlines() if line.strip()}
    assert {"renderer", "version", "max_3d_texture_size"} <= keys
    assert glctx.info["renderer"] in out


def test_info_json_is_valid(glctx, capsys):
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["renderer"] and info["version"]
    assert isinstance(info["max_3d_texture_size"], int) and info["max_3d_texture_size"] >= 256


# ---- render ------------------------------------------------------------------------


def test_render_png(glctx, tmp_path, capsys):
    out = tmp_path / "out.png"
    assert main(["render", CSG_CUT, "-o", str(out), "--width", "48", "--height", "48"]) == 0
    img = read_png(out)
    assert img.shape == (48, 48, 3)
    # the file's background is (0.05, 0.05, 0.08): a good share of the pixels shows objects
    differs = np.any(np.abs(img - CSG_CUT_BACKGROUND) > 2 / 255, axis=-1)
    assert differs.mean() > 0.05, f"only {differs.mean():.1%} of the pixels differ from the background"
    captured = capsys.readouterr()
    assert captured.out == ""
    timing = [l for l in captured.err.splitlines() if l.startswith("glvol: 48x48 frame")]
    assert len(timing) == 1 and " ms " in timing[0] and str(out) in timing[0]


def test_render_exr_and_16_bit_png(glctx, tmp_path):
    exr = tmp_path / "out.exr"
    assert main(["render", CSG_CUT, "-o", str(exr), "--width", "32", "--height", "24"]) == 0
    rgba = read_exr(exr)
    assert rgba.shape == (24, 32, 4) and rgba.dtype == np.float32
    assert np.all(np.isfinite(rgba))
    assert rgba[..., 3].max() > 0.5 and rgba[..., 3].min() >= 0 and rgba[..., 3].max() <= 1 + 1e-6

    png = tmp_path / "out16.png"
    assert main(["render", CSG_CUT, "-o", str(png), "--width", "32", "--height", "24", "--bits", "16"]) == 0
    import cv2

    assert cv2.imread(str(png), cv2.IMREAD_UNCHANGED).dtype == np.uint16


def test_render_print_shader(glctx, tmp_path, capsys):
    out = tmp_path / "out.png"
    assert main(["render", CSG_CUT, "-o", str(out), "--width", "16", "--height", "16", "--print-shader"]) == 0
    glsl = capsys.readouterr().out
    assert glsl.startswith("#version 430")
    assert "void main" in glsl
    assert out.is_file()


def test_render_accepts_quality_options(glctx, tmp_path, capsys):
    out = tmp_path / "out.png"
    argv = ["render", CSG_CUT, "-o", str(out), "--width", "24", "--height", "16", "--step-factor", "2",
            "--max-layers", "8", "--early-termination", "1", "--repeat", "2"]
    assert main(argv) == 0
    assert read_png(out).shape == (16, 24, 3)
    assert "(median of 2;" in capsys.readouterr().err


def test_render_bad_option_value_is_a_one_line_error(glctx, tmp_path, capsys):
    # out of range for RenderOptions: caught before any rendering
    assert main(["render", CSG_CUT, "-o", str(tmp_path / "out.png"), "--max-layers", "0"]) == 2
    assert "max_fragments (K) must lie in 1..256" in error_line(capsys.readouterr().err)
    assert not (tmp_path / "out.png").exists()


def test_mip_without_volumes_fails_cleanly(glctx, tmp_path, capsys):
    out = tmp_path / "out.png"
    assert main(["render", CSG_CUT, "-o", str(out), "--width", "16", "--height", "16", "--mode", "mip"]) == 2
    assert "MIP mode needs at least one volume" in error_line(capsys.readouterr().err)
    assert not out.exists()


def test_mip_on_a_volume_scene(glctx, tmp_path, capsys):
    x = np.linspace(-1, 1, 16)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    np.save(tmp_path / "blob.npy", (np.exp(-4 * (X**2 + Y**2 + Z**2)) * 255).astype(np.uint8))
    (tmp_path / "blob.toml").write_text(
        'name = "blob"\n'
        "[camera]\neye = [7.5, -60.0, 7.5]\ntarget = [7.5, 7.5, 7.5]\nup = [0.0, 0.0, 1.0]\n"
        '[volumes.blob]\npath = "blob.npy"\n'
        '[transfer_functions.ramp]\npreset = "mip_ramp"\n'
        '[objects.blob]\nvolume = "blob"\ntransfer_function = "ramp"\n'
    )
    out = tmp_path / "mip.png"
    assert main(["render", str(tmp_path / "blob.toml"), "-o", str(out), "--width", "24", "--height", "24",
                 "--mode", "mip"]) == 0
    img = read_png(out)
    assert img[12, 12].max() > 0.5 > img[0, 0].max()  # bright centre, dark corner


# ---- adaptive sampling and the orbit (thesis Ch. 4) --------------------------------


def test_render_adaptive_writes_the_reconstruction_and_the_feature_buffer(glctx, tmp_path, capsys):
    full, part, features = tmp_path / "full.exr", tmp_path / "part.exr", tmp_path / "features.png"
    size = ["--width", "48", "--height", "48"]
    assert main(["render", CSG_CUT, "-o", str(full), *size]) == 0
    assert main(["render", CSG_CUT, "-o", str(part), *size, "--rays", "0.15", "--feature-buffer", str(features),
                 "--priorities", "ridges=0,valleys=0"]) == 0
    err = capsys.readouterr().err
    assert "adaptive (sorted 346): 346 rays = 15.0 %" in err        # of 2304 pixels; ~650 meet the scene
    a, b = read_exr(part), read_exr(full)
    assert 0 < np.abs(a - b).mean() < 0.02                         # close to the full render, not equal
    buffer = read_png(features)
    red = (buffer[..., 0] > 0.9) & (buffer[..., 1] < 0.1)
    assert 0.2 < red.mean() < 0.95 and (buffer[..., :3].max(axis=2) < 0.1).any()   # background and black contours
    # All rays: the full render exactly.
    assert main(["render", CSG_CUT, "-o", str(part), *size, "--rays", "1.0"]) == 0
    np.testing.assert_array_equal(read_exr(part), b)


def test_render_adaptive_option_errors(glctx, tmp_path, capsys):
    out = str(tmp_path / "out.png")
    assert main(["render", CSG_CUT, "-o", out, "--rays", "100", "--renderer", "depthpeel"]) == 2
    assert "--renderer fraglist" in error_line(capsys.readouterr().err)
    assert main(["render", CSG_CUT, "-o", out, "--rays", "100", "--priorities", "creases=1"]) == 2
    assert "unknown feature kind 'creases'" in error_line(capsys.readouterr().err)
    assert main(["render", CSG_CUT, "-o", out, "--rays", "100", "--priorities", "contours"]) == 2
    assert "KIND=P" in error_line(capsys.readouterr().err)
    assert main(["render", CSG_CUT, "-o", out, "--rays", "-1"]) == 2
    assert "argument --rays: expected a finite number > 0, got '-1'" in error_line(capsys.readouterr().err)
    assert main(["render", CSG_CUT, "-o", out, "--rays", "1.5"]) == 2  # neither a share <= 1 nor a count
    assert "a ray count above 1 must be a whole number" in error_line(capsys.readouterr().err)
    assert not pathlib.Path(out).exists()


def test_orbit_holds_a_loose_frame_time_and_writes_frames_and_a_report(glctx, tmp_path, capsys):
    report_path, frames = tmp_path / "orbit.json", tmp_path / "frames"
    assert main(["orbit", CSG_CUT, "--target-ms", "2000", "--frames", "4", "--step", "5", "--still", "1",
                 "--width", "40", "--height", "40", "--compare", "--json", str(report_path), "-o", str(frames),
                 "--every", "2"]) == 0
    err = capsys.readouterr().err
    assert "orbit 4 frames at 40x40, hard mode, target 2000 ms" in err and "0 over" in err
    data = json.loads(report_path.read_text())
    assert data["report"]["frames"] == 4 and data["report"]["over"] == 0 and len(data["frames"]) == 5
    assert all(f["ssim"] > 0.999 for f in data["frames"])            # 2 s: every ray of a 40 x 40 frame fits
    assert sorted(p.name for p in frames.iterdir()) == ["frame_0000.png", "frame_0002.png", "frame_0004.png"]
    assert main(["orbit", "--target-ms", "50"]) == 2
    assert "scene file or --demo" in error_line(capsys.readouterr().err)


def csg_cut_without_camera(tmp_path) -> pathlib.Path:
    """examples/csg_cut.toml without its [camera], with a [render] viewport of 24 x 16."""
    text = pathlib.Path(CSG_CUT).read_text()
    start, end = text.index("[camera]"), text.index("[render]")
    small = tmp_path / "small.toml"
    small.write_text(text[:start] + text[end:].replace("[render]\n", "[render]\nwidth = 24\nheight = 16\n", 1))
    return small


def test_orbit_takes_the_viewport_of_the_scene_file(glctx, tmp_path, capsys):
    # Without a [camera] the orbit turns the default camera, at the [render] viewport unless
    # --width/--height say otherwise (the default camera's own is 512 x 512).
    small = csg_cut_without_camera(tmp_path)
    assert main(["orbit", str(small), "--target-ms", "2000", "--frames", "1"]) == 0
    assert "orbit 1 frames at 24x16" in capsys.readouterr().err


def test_render_and_orbit_resolve_a_scene_file_alike(glctx, tmp_path, monkeypatch, capsys):
    # Both commands take scene, camera and options from SceneFile.render_setup (the orbit's
    # viewport bug came from two copies of this resolution in the CLI drifting apart).
    from glvol.scene.io import SceneFile

    setups, resolve = [], SceneFile.render_setup

    def recording_render_setup(self, *args, **kwargs):
        setups.append(resolve(self, *args, **kwargs))
        return setups[-1]

    monkeypatch.setattr(SceneFile, "render_setup", recording_render_setup)
    small = csg_cut_without_camera(tmp_path)
    assert main(["render", str(small), "-o", str(tmp_path / "out.png"), "--width", "20"]) == 0
    assert main(["orbit", str(small), "--target-ms", "2000", "--frames", "1", "--width", "20"]) == 0
    (_, render_camera, render_options), (_, orbit_camera, orbit_options) = setups
    assert (render_camera.width, render_camera.height) == (orbit_camera.width, orbit_camera.height) == (20, 16)
    assert np.allclose(render_camera.eye, orbit_camera.eye) and render_options == orbit_options
    err = capsys.readouterr().err
    assert "glvol: 20x16 frame" in err and "orbit 1 frames at 20x16" in err


def test_every_command_line_render_option_has_a_flag_that_reaches_the_options():
    from cli.main import _options_from, build_parser
    from glvol.render.options import OPTIONS

    argv, expected = ["demo", "-o", "x.png"], {}
    for name, spec in OPTIONS.items():
        if not spec.command_line:
            continue
        flag = "--" + name.replace("_", "-")
        if spec.kind is bool:
            argv.append(flag)
            expected[name] = not spec.default
        else:  # a valid value other than the default
            value = spec.choices[-1] if spec.choices else (spec.hi if spec.hi is not None and not spec.hi_open
                                                           else spec.lo + 2)
            argv += [flag, str(value)]
            expected[name] = value
    options = _options_from(build_parser().parse_args(argv), {})
    assert {name: getattr(options, name) for name in expected} == expected
    assert all(getattr(options, name) != OPTIONS[name].default for name in expected)


# ---- error paths -------------------------------------------------------------------


def test_missing_scene_file(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["render", str(missing), "-o", str(tmp_path / "out.png")]) == 2
    line = error_line(capsys.readouterr().err)
    assert "scene file not found" in line and str(missing) in line


def test_scene_with_unknown_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nbackground = [0, 0, 0]\ncolour = "red"\n')
    assert main(["render", str(bad), "-o", str(tmp_path / "out.png")]) == 2
    line = error_line(capsys.readouterr().err)
    assert "colour" in line and "unknown key" in line and "background" in line  # lists the allowed keys


def test_scene_with_toml_syntax_error(tmp_path, capsys):
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "broken"\n[camera\neye = [0, 0, 1]\n')
    assert main(["render", str(bad), "-o", str(tmp_path / "out.png")]) == 2
    assert str(bad) in error_line(capsys.readouterr().err)


def test_output_with_bad_suffix(glctx, tmp_path, capsys):
    out = tmp_path / "out.jpg"
    assert main(["render", CSG_CUT, "-o", str(out), "--width", "8", "--height", "8"]) == 2
    assert "unsupported image type 'out.jpg'" in error_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_bad_arguments_exit_2(capsys):
    assert main(["render", CSG_CUT, "-o", "out.png", "--mode", "xray"]) == 2
    assert "invalid choice" in error_line(capsys.readouterr().err)


def test_console_entry_as_subprocess(tmp_path):
    """``python -m cli.main`` is what the ``glvol`` console script runs: exit codes reach the shell."""
    ok = subprocess.run([sys.executable, "-m", "cli.main", "datasets"], cwd=ROOT, capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith("name")
    bad = subprocess.run([sys.executable, "-m", "cli.main", "render", str(tmp_path / "nope.toml"), "-o",
                          str(tmp_path / "out.png")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert "scene file not found" in error_line(bad.stderr)


# ---- demo, datasets, bench ---------------------------------------------------------


def test_demo(glctx, tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["demo", "-o", str(out), "--width", "64", "--height", "64"]) == 0
    img = read_png(out)
    assert img.shape == (64, 64, 3)
    assert np.mean(np.any(img > 2 / 255, axis=-1)) > 0.05  # black background; the scene fills part of it
    err = capsys.readouterr().err
    # one note per demo dataset: real data, or the phantom that stands in (with its install command)
    assert sum(l.startswith("glvol: demo: ") for l in err.splitlines()) >= 4
    assert "glvol: 64x64 frame" in err


def test_datasets_prints_a_table(capsys):
    from glvol import datasets

    assert main(["datasets"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["name", "kind", "status", "path", "/", "install"]
    for name in datasets.names():
        row = next((l for l in lines if l.split()[:1] == [name]), None)
        assert row is not None, f"{name} missing from the table"
        assert row.split()[2] == ("ok" if datasets.is_available(name) else "MISSING")
    assert "install everything" in lines[-1]


def test_bench_lists_benchmarks(capsys):
    import glvol.bench as bench

    assert main(["bench"]) == 0
    out = capsys.readouterr().out
    for name in bench.available():
        assert name in out


def test_bench_device_quick_writes_records_and_a_table(glctx, tmp_path, capsys):
    out = tmp_path / "device.json"
    assert main(["bench", "device", "--quick", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "raw trilinear fetch" in table and "ray kernel, unshaded" in table
    doc = json.loads(out.read_text())
    assert doc["benchmark"] == "device" and doc["machine"]["cpus"] >= 1
    by_case = {r["case"]: r for r in doc["records"]}
    raw, kernel = by_case["raw trilinear fetch"], by_case["ray kernel, unshaded"]
    for r in (raw, kernel, by_case["ray kernel, shaded"]):
        assert r["min_ms"] <= r["median_ms"] <= r["max_ms"] and r["msamples_per_s"] > 0
    # The kernel cannot sample faster than the bare fetch loop (with slack for timing noise).
    assert 0 < kernel["ratio_to_raw"] < 1.5
    assert any(case.startswith("VTK GPU ray cast") for case in by_case)  # measured, or "not installed"


def test_bench_unknown_name_and_conflicting_sizes(capsys):
    assert main(["bench", "nope"]) == 2
    assert "unknown benchmark 'nope'" in error_line(capsys.readouterr().err)
    assert main(["bench", "device", "--quick", "--full"]) == 2
    assert "exclude each other" in error_line(capsys.readouterr().err)


def test_render_with_precomputed_gradients_matches_central(glctx, tmp_path):
    a, b = tmp_path / "central.exr", tmp_path / "precomputed.exr"
    scene = str(ROOT / "examples" / "eight_volumes.toml")
    assert main(["render", scene, "-o", str(a), "--width", "32", "--height", "32"]) == 0
    assert main(["render", scene, "-o", str(b), "--width", "32", "--height", "32", "--gradients", "precomputed"]) == 0
    diff = np.abs(read_exr(a) - read_exr(b))
    assert diff.max() < 0.05 and diff.mean() < 1e-3  # float16 gradients: the same shading up to rounding


@pytest.mark.parametrize("argv, message", [
    (["render", CSG_CUT, "-o", "x.png", "--width", "0"], "argument --width: expected an integer >= 1, got '0'"),
    (["render", CSG_CUT, "-o", "x.png", "--repeat", "0"], "argument --repeat: expected an integer >= 1, got '0'"),
    (["render", CSG_CUT, "-o", "x.png", "--rays", "inf"], "argument --rays: expected a finite number > 0, got 'inf'"),
    (["render", CSG_CUT, "-o", "x.png", "--step-factor", "nan"], "argument --step-factor: expected a finite number"),
    (["orbit", CSG_CUT, "--target-ms", "-5"], "argument --target-ms: expected a finite number > 0"),
    (["render"], "the following arguments are required: scene, -o/--output"),
    (["no-such-command"], "invalid choice: 'no-such-command'"),
])
def test_bad_command_line_values_are_one_error_line_before_any_work(argv, message, capsys):
    assert main(argv) == 2
    assert message in error_line(capsys.readouterr().err)


def test_an_output_that_is_a_folder_is_refused_before_rendering(tmp_path, capsys):
    assert main(["render", CSG_CUT, "-o", str(tmp_path), "--width", "8", "--height", "8"]) == 2
    assert "is a folder; give a file name" in error_line(capsys.readouterr().err)


def test_adaptive_image_and_feature_buffer_are_written_both_or_neither(glctx, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = tmp_path / "out.png"
    argv = ["render", CSG_CUT, "-o", str(out), "--width", "16", "--height", "16", "--rays", "0.5",
            "--feature-buffer", str(tmp_path / "file" / "features.png")]
    assert main(argv) == 2
    assert "is a file, not a folder" in error_line(capsys.readouterr().err)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["file"]
