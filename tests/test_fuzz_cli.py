"""Fuzzing the ``glvol`` argument layer: any argument list exits 0, or 2 with one error line.

``cli.main.main(argv)`` is run in-process on generated argument lists: each subcommand with
its flags and values drawn from valid values, invalid ones (0, -1, 1.5, nan, inf, words, empty
strings) and files made for the test (small volumes in every format, corrupt and empty files,
folders, missing paths, small scene files). The claim: ``main`` returns 0, or 2 with exactly
one ``glvol: error:`` line on stderr, every stderr line is glvol's (no traceback), and nothing
escapes it (no exception, no ``SystemExit``). An argument list with a value the generator
knows to be invalid must exit 2.

Only fast paths run: every work a command would start beyond its checks is stubbed by
:func:`fast_paths` -- benchmarks, registrations, orbits' frame loops, regenerating the
committed adjoints, the built-in demo scene (a tiny one instead) and any render larger than
16 x 16 pixels or repeated more than 3 times (these count as "not run").
"""
from __future__ import annotations

import contextlib
import io
import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzing import PROFILES, count, fuzz_settings, toml_text

#: Renders larger than this many pixels, or repeated more often, are not run (NotRun).
MAX_PIXELS, MAX_REPEAT = 16 * 16, 3

TINY_SCENE = {
    "render": {"width": 4, "height": 4},
    "camera": {"eye": [0.5, -4.0, 0.5], "target": [0.5, 0.5, 0.5], "up": [0.0, 0.0, 1.0]},
    "meshes": {"m": {"primitive": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]}},
    "materials": {"g": {"color": [1.0, 0.5, 0.2], "extinction": 0.5}},
    "objects": {"o": {"material": "g", "boundary": "m"}},
}


class NotRun(Exception):
    """A stubbed command reached the work it would do (a benchmark, a large render, ...)."""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Paths the generated arguments choose from, by role."""
    from glvol import io as volume_io
    from glvol.scene import Volume

    folder = tmp_path_factory.mktemp("fuzz_cli")
    rng = np.random.default_rng(1)
    volume = Volume(rng.integers(0, 100, size=(4, 3, 2)).astype(np.int16), spacing=(1.0, 1.5, 2.0), name="v")
    volumes = [str(folder / f"v{suffix}") for suffix in volume_io.write_suffixes()]
    for path in volumes:
        volume_io.save_volume(volume, path)
    np.save(folder / "v.npy", volume.data)
    np.save(folder / "flat.npy", np.zeros((4, 4), np.float32))
    volumes += [str(folder / "v.npy"), str(folder / "flat.npy")]
    (folder / "scene.toml").write_text(toml_text(TINY_SCENE))
    (folder / "broken.toml").write_text("[objects\n")
    (folder / "empty.toml").write_text("")
    (folder / "binary.toml").write_bytes(b"\x00\xff\xfe garbage")
    (folder / "sub").mkdir()
    (folder / "afile").write_text("x")
    missing = [str(folder / "missing.npy"), str(folder / "missing.toml"), str(folder / "nope" / "x.nii"), ""]
    outputs = [str(folder / "out" / name) for name in ("a.png", "b.exr", "c.jpg", "d", "e.PNG", "f.nii", "g.nrrd",
                                                       "h.mha", "i.npz", "j.nii.gz", "k.json")]
    outputs += [str(folder / "sub"), str(folder / "afile" / "x.png"), str(folder)]
    return {
        "folder": folder,
        "volumes": volumes,
        "scenes": [str(folder / n) for n in ("scene.toml", "broken.toml", "empty.toml", "binary.toml")],
        "missing": missing,
        "dirs": [str(folder / "sub"), str(folder / "afile")],
        "outputs": outputs,
    }


@pytest.fixture(scope="module")
def fast_paths():
    """Stub what would take long, so that every generated command runs in well under a second."""
    import cli.main as cli
    import glvol
    import glvol.ad.generated
    import glvol.bench
    from glvol.demo import DemoScene
    from glvol.scene.io import load_scene_text

    tiny = load_scene_text(toml_text(TINY_SCENE))
    render_and_write = cli._render_and_write

    def small_render_and_write(scene, camera, options, args):
        if camera.width * camera.height > MAX_PIXELS or args.repeat > MAX_REPEAT:
            raise NotRun("large render")
        return render_and_write(scene, camera, options, args)

    def not_run(*args, **kwargs):
        raise NotRun("stubbed work")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cli, "_render_and_write", small_render_and_write)
        mp.setattr(glvol, "demo_scene", lambda: DemoScene(tiny.scene, tiny.camera, render_options={}))
        mp.setattr(glvol, "register", not_run)
        mp.setattr(glvol, "frame_scheduler", not_run)
        mp.setattr(glvol.bench, "run", not_run)
        mp.setattr(glvol.ad.generated, "write", not_run)
        mp.setattr(glvol.ad.generated, "stale", not_run)
        yield


# ---- argument lists -------------------------------------------------------------------------

#: Values that no numeric flag takes (each flag's own table adds its range's edges).
BAD_NUMBERS = ["", "abc", "nan", "inf", "-inf", "1e400", "0x10", "1,5", " ", "--"]


def flag_values(draw, valid, invalid):
    """(value, is_invalid)."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.sampled_from(invalid + BAD_NUMBERS)), True
    return draw(st.sampled_from(valid)), False


#: flag -> (valid values, invalid values) of the render / demo command lines.
RENDER_FLAGS = {
    "--width": (["1", "2", "4", "8"], ["0", "-3", "1.5"]), "--height": (["1", "3", "4"], ["0", "-1", "2.5"]),
    "--renderer": (["fraglist", "depthpeel"], ["gpu"]), "--repeat": (["1", "2"], ["0", "-2", "1.5"]),
    "--bits": (["8", "16"], ["12", "0"]), "--max-layers": (["1", "8", "64"], ["0", "-1", "100000"]),
    "--step-factor": (["0.5", "1", "2"], ["0", "-1"]), "--early-termination": (["0.5", "1"], ["0", "1.5", "-1"]),
    "--mode": (["composite", "mip"], ["max"]), "--brick-size": (["1", "8"], ["0", "257"]),
    "--lighting": (["phong", "l1", "l2"], ["l3"]), "--shadow-step-factor": (["1", "2"], ["0", "-1"]),
    "--shadow-length": (["0", "50"], ["-1"]), "--scatter-g": (["0", "-1", "1"], ["1.5", "-2"]),
    "--shadow-geometry": (["boxes", "meshes"], ["rays"]),
    "--gradients": (["central", "precomputed"], ["sobel"]), "--truncation": (["warn", "error"], ["ignore"]),
    "--rays": (["0.5", "1", "8"], ["0", "-1", "1.5"]), "--threshold": (["0", "0.5", "-1"], []),
    "--falloff-radius": (["1", "6"], ["0", "-1"]), "--iso-level": (["0", "50"], []),
    "--simplify-faces": (["100", "20000"], ["0", "-5", "1.5"]),
    "--priorities": (["ridges=0", "contours=1,valleys=0.5"], ["zz", "ridges", "ridges=x", "=1"]),
    "--backend": (["auto", "osmesa"], ["vulkan"]),
}
RENDER_SWITCHES = ["--print-shader", "--exact-fragments", "--no-exact-fragments", "--empty-space-skipping",
                   "--no-empty-space-skipping"]
ORBIT_FLAGS = {
    "--target-ms": (["1", "50"], ["0", "-5"]), "--schedule": (["hard", "reactive"], ["soft"]),
    "--frames": (["1", "2"], ["0", "-1", "1.5"]), "--step": (["1.8", "-3", "0"], []),
    "--still": (["0", "1"], ["-1", "0.5"]), "--every": (["0", "1", "2"], ["-1"]),
    "--width": (["4"], ["0"]), "--height": (["4"], ["-4"]), "--backend": (["auto"], ["dx12"]),
}
REGISTER_FLAGS = {
    "--levels": (["1", "3"], ["0", "-1", "2.5"]), "--ct-sigma": (["0", "1.5"], ["-1"]),
    "--gradient": (["trilinear", "numeric"], ["sobel"]), "--target-kind": (["log", "raw"], ["lin"]),
}


def tagged_flags(draw, table, n_max=3):
    """Some flags of ``table`` with values; whether one of them is surely invalid."""
    argv, bad = [], False
    for flag in draw(st.lists(st.sampled_from(sorted(table)), max_size=n_max, unique=True)):
        valid, invalid = table[flag]
        value, wrong = flag_values(draw, valid, invalid)
        argv += [flag, value]
        bad |= wrong
    return argv, bad


@st.composite
def command_lines(draw, files):
    """(argv, must_fail): an argument list and whether the generator knows it is invalid."""
    paths = st.sampled_from(files["volumes"] + files["scenes"] + files["missing"] + files["dirs"])
    command = draw(st.sampled_from(["render", "demo", "orbit", "info", "convert", "register", "bench", "ad",
                                    "datasets", "soup"]))
    bad = False
    if command in ("render", "demo"):
        argv = [command]
        if command == "render":
            argv.append(draw(st.sampled_from(files["scenes"] + files["missing"] + files["volumes"][:1])))
        if draw(st.integers(0, 9)):
            argv += ["-o", draw(st.sampled_from(files["outputs"]))]
        else:
            bad = True  # -o is required
        flags, bad_flag = tagged_flags(draw, RENDER_FLAGS, n_max=4)
        argv += flags + draw(st.lists(st.sampled_from(RENDER_SWITCHES), max_size=2, unique=True))
        bad |= bad_flag
    elif command == "orbit":
        argv = ["orbit"] + draw(st.sampled_from([[files["scenes"][0]], ["--demo"], [], [files["scenes"][1]]]))
        flags, bad = tagged_flags(draw, ORBIT_FLAGS, n_max=4)
        argv += flags
        if "--target-ms" not in argv:
            bad = True  # required
        if draw(st.booleans()):
            argv += ["-o", draw(st.sampled_from(files["outputs"]))]
    elif command == "info":
        argv = ["info"] + ([draw(paths)] if draw(st.integers(0, 5)) else [])
        argv += draw(st.lists(st.sampled_from([["--json"], ["--series", "1.2.3"], ["--backend", "auto"]]), max_size=2)
                     .map(lambda groups: list(itertools.chain.from_iterable(groups))))
    elif command == "convert":
        argv = ["convert", draw(paths), draw(st.sampled_from(files["outputs"]))]
        if draw(st.booleans()):
            spacing = draw(st.lists(st.sampled_from(["1", "0.5", "0", "-1", "nan", "x"]), min_size=1, max_size=4))
            argv += ["--spacing"] + spacing
            bad = len(spacing) != 3 or any(s in ("0", "-1", "nan", "x") for s in spacing)
        if draw(st.booleans()):
            argv.append("--json")
    elif command == "register":
        argv = ["register", "--ct", draw(paths), "-o", draw(st.sampled_from(files["outputs"]))]
        for flag in ("--xray", "--carm", "--init"):
            for _ in range(draw(st.integers(0 if flag != "--init" else 1, 2))):
                argv += [flag, draw(paths)]
        flags, bad = tagged_flags(draw, REGISTER_FLAGS)
        argv += flags
        if argv.count("--xray") == 0 or argv.count("--carm") == 0:
            bad = True  # both required
    elif command == "bench":
        argv = ["bench"] + draw(st.sampled_from([[], ["drr"], ["nope"], ["--quick"], ["io", "--json", files["outputs"][-1]]]))
    elif command == "ad":
        # Paths that fail before the ad parser; garbled and binary kernels are FOUND_ELSEWHERE cases below.
        argv = ["ad"] + draw(st.sampled_from([["emit"], ["emit", files["missing"][0]], ["emit", files["dirs"][0]],
                                              ["generate", "--check"], ["generate"], ["frobnicate"], []]))
        bad = argv[1:] in ([], ["emit"], ["frobnicate"], ["emit", files["missing"][0]], ["emit", files["dirs"][0]])
    elif command == "datasets":
        argv = ["datasets"] + draw(st.sampled_from([[], ["--json"], ["x"]]))
        bad = len(argv) > 1
    else:  # a soup of tokens: any subcommand, flag and value in any order
        vocabulary = (["render", "demo", "orbit", "info", "convert", "register", "bench", "ad", "datasets", "-o",
                       "--help", "-h", "--json", "--demo", "--unknown", "-x", "--"] + sorted(RENDER_FLAGS) + sorted(ORBIT_FLAGS)
                      + ["1", "0", "-1", "4", "1.5", "nan", "composite", "l2", "\x00", "é", "a b"]
                      + files["scenes"] + files["outputs"] + files["missing"])
        argv = draw(st.lists(st.sampled_from(vocabulary), max_size=8))
    return argv, bad


def run_main(argv):
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def check_command_line(argv, must_fail):
    """The claim for one argument list; returns its outcome for the case counts."""
    try:
        rc, out, err = run_main(argv)
    except NotRun:
        assert not must_fail, f"main({argv!r}) accepted an invalid value and went on to the work"
        return "not run (stubbed work)"
    assert isinstance(rc, int), f"main({argv!r}) returned {rc!r}"
    lines = err.splitlines()
    assert all(line.startswith("glvol: ") for line in lines), f"main({argv!r}) wrote to stderr: {err!r}"
    errors = [line for line in lines if line.startswith("glvol: error: ")]
    if rc == 0:
        assert not errors, f"main({argv!r}) exited 0 after {errors}"
        assert not must_fail, f"main({argv!r}) accepted an invalid value (exit 0)"
        return "exit 0"
    assert rc == 2, f"main({argv!r}) exited {rc}: {err!r}"
    assert len(errors) == 1 and lines[-1] == errors[0], f"main({argv!r}): not one error line: {err!r}"
    return "exit 2"


@pytest.mark.parametrize("profile", PROFILES)
def test_every_generated_command_line_exits_0_or_2_with_one_error_line(profile, files, fast_paths):
    @fuzz_settings(profile, short=150, long=3000)
    @given(st.data())
    def check(data):
        argv, must_fail = data.draw(command_lines(files))
        count("CLI invocations", check_command_line(argv, must_fail))

    check()


def test_ad_emit_without_a_kernel_is_a_one_line_error(fast_paths):
    # Found by the fuzzer: a SystemExit escaped main() (exit 1, not through glvol's error path).
    assert check_command_line(["ad", "emit"], must_fail=True) == "exit 2"


@pytest.mark.parametrize("table", ["zz", "ridges", "ridges=x", "creases=1", "ridges=2", "ridges=nan"])
def test_an_invalid_priorities_table_is_refused_without_adaptive_sampling(table, files, fast_paths):
    # Found by the fuzzer: --priorities was parsed only in adaptive mode, so a plain render took any text.
    argv = ["render", files["scenes"][0], "-o", files["outputs"][0], "--priorities", table]
    assert check_command_line(argv, must_fail=True) == "exit 2"


# ---- volume files given to glvol info -------------------------------------------------------


@st.composite
def volume_file_bytes(draw, files, suffix):
    """Bytes for a file ending in ``suffix``: a valid file cut short or garbled, random bytes, nothing."""
    kind = draw(st.sampled_from(["valid-cut", "valid-garbled", "random", "empty"]))
    same = [p for p in files["volumes"] if p.endswith(suffix)]
    if kind.startswith("valid") and same:
        data = open(same[0], "rb").read()
        if kind == "valid-cut":
            data = data[: draw(st.integers(0, len(data)))]
        else:
            i = draw(st.integers(0, max(len(data) - 1, 0)))
            data = data[:i] + draw(st.binary(min_size=1, max_size=8)) + data[i + 1:]
    elif kind == "empty":
        data = b""
    else:
        data = draw(st.binary(max_size=300))
    return data


def _suffix_params():
    from glvol.io import read_suffixes

    return list(read_suffixes())


@pytest.mark.parametrize("suffix", _suffix_params())
@pytest.mark.parametrize("profile", PROFILES)
def test_glvol_info_on_every_generated_volume_file_exits_0_or_2_with_one_error_line(profile, suffix, files, tmp_path_factory):
    folder = tmp_path_factory.mktemp(f"info{suffix.replace('.', '_')}")

    @fuzz_settings(profile, short=8, long=150)
    @given(volume_file_bytes(files, suffix))
    def check(data):
        path = folder / f"x{suffix}"
        path.write_bytes(data)
        count("glvol info on generated volume files", check_command_line(["info", str(path)], must_fail=False))

    check()


#: One input of each class the fuzzers found outside the argument layer (glvol.io readers, the
#: glvol.ad parser), kept as regression cases: (argv builder, file name, file bytes).
FOUND_ELSEWHERE = {
    "nrrd-empty": ("info", "x.nrrd", b""),                                   # StopIteration
    "nhdr-empty": ("info", "x.nhdr", b""),                                   # StopIteration
    "mha-text": ("info", "x.mha", b"hello\n"),                               # AttributeError: 'NoneType'.copy
    "mhd-text": ("info", "x.mhd", b"hello\n"),                               # AttributeError
    "npy-zip": ("info", "x.npy", b"PK\x03\x04garbage"),                      # zipfile.BadZipFile
    "npz-zip": ("info", "x.npz", b"PK\x03\x04garbage"),                      # zipfile.BadZipFile
    "inr-gz-garbage": ("info", "x.inr.gz", b"\x00\x01garbage"),              # gzip.BadGzipFile
    "inv3-garbage": ("info", "x.inv3", b"\x00\x01garbage"),                  # tarfile.ReadError, several lines
    "nii-cut": ("info", "x.nii", None),                                      # message spans two lines
    "ad-emit-garbled": ("ad emit", "k.comp", b"[[[\n"),                      # the parser's message spans two lines
    "ad-emit-binary": ("ad emit", "k.comp", b"\x93\xff\x00"),                # UnicodeDecodeError
}


@pytest.mark.parametrize("case", sorted(FOUND_ELSEWHERE))
def test_corrupt_files_the_fuzzer_found_exit_2_with_one_error_line(case, files, tmp_path, fast_paths):
    command, name, data = FOUND_ELSEWHERE[case]
    if data is None:  # the fixture's valid file of that type, cut after its header
        data = open(next(p for p in files["volumes"] if p.endswith(name[1:])), "rb").read()[:352]
    (tmp_path / name).write_bytes(data)
    assert check_command_line(command.split() + [str(tmp_path / name)], must_fail=True) == "exit 2"
