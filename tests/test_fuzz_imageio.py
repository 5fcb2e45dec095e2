"""Fuzzing the image writers: ``glvol.write_image`` writes the file or fails in one line.

Generated arrays (every dtype and shape, NaN, Inf, huge and negative values, things that are
not arrays), backgrounds, bit depths and paths under a temporary folder (odd and non-ASCII
names, unknown and upper-case suffixes, missing parents, a folder or a file in the way, names
too long for the file system). The claim: the image is written and reads back with its size,
or a one-line :class:`~glvol.errors.GlvolError` is raised; a suffix other than .png / .exr, a
shape other than (H, W, 4) and a PNG depth other than 8 or 16 are refused.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzing import PROFILES, count, fuzz_settings, works_or_refuses
from glvol.imageio import read_exr, read_png, write_image

#: Inputs that made glvol.imageio raise a non-glvol exception (found by this fuzzer, fixed), kept as
#: regression cases (the generators do not draw names with control characters).
FOUND_WRITER_FAILURES = {
    "name-too-long": ("n" * 300 + ".png", np.zeros((2, 2, 4)), (0, 0, 0), 8),        # OSError ENAMETOOLONG
    "nul-in-name": ("a\x00b.png", np.zeros((2, 2, 4)), (0, 0, 0), 8),                # ValueError: embedded null byte
    "not-an-array": ("a.png", "image", (0, 0, 0), 8),                                # ValueError from np.asarray
    "ragged-list": ("a.png", [[1, 2], [3]], (0, 0, 0), 8),                           # ValueError: inhomogeneous shape
    "background-word": ("a.png", np.zeros((2, 2, 4)), "black", 8),                   # ValueError from np.asarray
    "background-two": ("a.png", np.zeros((2, 2, 4)), (0.1, 0.2), 8),                 # ValueError: broadcast
    "empty-png": ("a.png", np.zeros((0, 4, 4)), (0, 0, 0), 8),                       # cv2.error, two lines
    "empty-exr": ("a.exr", np.zeros((4, 0, 4)), (0, 0, 0), 8),                       # RuntimeError naming the temp file
    "newline-in-name": ("a-file/x\n.png", np.zeros((2, 2, 4)), (0, 0, 0), 8),         # the path quoted raw: two lines
}

#: Mostly writable inputs (so the writing paths run), and every kind of wrong one.
valid_images = st.builds(lambda h, w, dtype, scale: (np.random.default_rng(h * 31 + w).random((h, w, 4)) * scale).astype(dtype),
                         st.integers(1, 6), st.integers(1, 6), st.sampled_from([np.float32, np.float64, np.uint8]),
                         st.sampled_from([1.0, 2.0, -1.0, 1e30]))
images = st.one_of(
    valid_images, valid_images,
    st.builds(lambda shape, dtype, fill, noise: (np.full(shape, fill) + noise * np.arange(int(np.prod(shape))).reshape(shape)
                                                 ).astype(dtype),
              st.sampled_from([(3, 5, 4), (1, 1, 4), (2, 3, 4), (3, 5, 3), (3, 5), (3, 5, 4, 1), (4,), ()]),
              st.sampled_from([np.float32, np.float64, np.uint8, np.uint16, np.int64, np.bool_, np.complex64, object]),
              st.sampled_from([0.0, 0.5, 1.0, -1.0, 2.0, 255.0, np.nan, np.inf, -np.inf, 1e30]),
              st.sampled_from([0.0, 0.01, 1.0])),
    st.sampled_from([None, [[[0.1, 0.2, 0.3, 1.0]]], 3.5]),
)
backgrounds = st.one_of(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3),
                        st.sampled_from([(0.0, 0.0, 0.0), (1, 1, 1), 0.5, np.zeros(3)]))
bits = st.one_of(st.sampled_from([8, 16]), st.sampled_from([8, 16]), st.sampled_from([0, 1, 12, 32, 8.0, "8", None, True, -16]))
names = st.one_of(st.sampled_from(["a", "image", "x y", "é", "ü\u202e", "-", ".hidden", "a.b", "n" * 200]),
                  st.text(st.characters(exclude_categories=("Cs", "Cc", "Zl", "Zp"), exclude_characters="/\x85"),
                          min_size=1, max_size=12))
suffixes = st.one_of(st.sampled_from([".png", ".exr"]),
                     st.sampled_from([".png", ".exr", ".PNG", ".Exr", ".jpg", ".tiff", "", ".png.exr", ".exr.png"]))


@st.composite
def image_paths(draw, folder):
    """(path, where it points): a new file, one under missing folders, a folder, under a file."""
    where = draw(st.sampled_from(["new", "new", "nested", "folder", "under-file"]))
    name = draw(names) + draw(suffixes)
    if where == "new":
        return folder / name, where
    if where == "nested":
        return folder / "missing" / draw(names) / name, where
    if where == "folder":
        return folder / "a-folder.png", where
    return folder / "a-file.png" / name, where


@pytest.mark.parametrize("profile", PROFILES)
def test_every_generated_image_write_works_or_fails_with_one_line(profile, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz_images")
    (folder / "a-folder.png").mkdir()
    (folder / "a-file.png").write_bytes(b"not an image")

    @fuzz_settings(profile, short=60, long=2000)
    @given(image_paths(folder), images, backgrounds, bits)
    def check(target, image, background, depth):
        path, where = target
        _, error = works_or_refuses(write_image, path, image, background, depth)
        suffix = path.suffix.lower()
        shape = np.shape(image)
        shape_ok = len(shape) == 3 and shape[2] == 4
        if suffix not in (".png", ".exr") or not shape_ok or where in ("folder", "under-file"):
            assert error is not None, f"silently accepted: {path.name!r} ({where}), image {np.shape(image)}"
        if suffix == ".png" and not (depth in (8, 16) and not isinstance(depth, (bool, str))):
            assert error is not None, f"silently accepted: PNG bits={depth!r}"
        if error is None:
            back = read_png(path) if suffix == ".png" else read_exr(path)
            assert back.shape[:2] == shape[:2]
        count("image writes", "written" if error is None else "refused")

    check()


@pytest.mark.parametrize("case", sorted(FOUND_WRITER_FAILURES))
def test_image_writer_inputs_the_fuzzer_found_are_one_line_glvol_errors(case, tmp_path):
    name, image, background, depth = FOUND_WRITER_FAILURES[case]
    (tmp_path / "a-file").write_text("a file where a folder is wanted")
    works_or_refuses(write_image, tmp_path / name, image, background, depth)
