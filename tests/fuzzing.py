"""What the fuzz tests share: the claim they check, the profiles they run under, TOML texts.

The claim (issue 19, "Fuzzing"): every generated input either works or raises a glvol error
(a :class:`~glvol.errors.GlvolError`) whose message is one line; no other exception, no
multi-line message, no hang (hypothesis deadlines). Where the generator knows an input is
invalid, it must be refused, not silently accepted.

Profiles (registered in ``tests/conftest.py``): ``glvol-fuzz-short`` runs in the default test
run, ``glvol-fuzz-long`` under ``-m slow``. Each fuzz test is parametrized over :data:`PROFILES`
and says how many examples it wants under each (:func:`fuzz_settings`); ``GLVOL_FUZZ_SCALE``
multiplies the example counts of both (e.g. ``GLVOL_FUZZ_SCALE=10`` for a night run).
:data:`CASES` counts the cases each test ran and how they ended; the terminal summary prints it
(docs/reliability.md quotes it).
"""
from __future__ import annotations

import collections
import datetime
import math
import os

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from glvol.errors import GlvolError

SHORT, LONG = "glvol-fuzz-short", "glvol-fuzz-long"
#: The two profiles as test parameters: the long one only under ``-m slow``.
PROFILES = [pytest.param(SHORT, id="short"), pytest.param(LONG, id="long", marks=pytest.mark.slow)]
#: A hang is a case that runs this long (ms); a valid case takes a few ms to a few hundred
#: (a mesh primitive, a small render), and the machine is shared, so the margin is wide.
DEADLINE_MS = 20_000


def register_profiles(database_dir) -> None:
    """Register the two profiles (``tests/conftest.py`` calls this once)."""
    from hypothesis.database import DirectoryBasedExampleDatabase

    common = dict(
        deadline=DEADLINE_MS,
        # Generation is not what is timed: some cases write files or build meshes.
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
                               HealthCheck.function_scoped_fixture],
        database=DirectoryBasedExampleDatabase(str(database_dir)),  # under .pytest_cache (git-ignored)
        print_blob=True,  # a failure prints the blob that replays it (@reproduce_failure)
    )
    settings.register_profile(SHORT, max_examples=50, **common)
    settings.register_profile(LONG, max_examples=2000, **common)


def fuzz_settings(profile: str, short: int, long: int, fixed_short: bool = False) -> settings:
    """Settings of ``profile`` with ``short`` / ``long`` examples (times ``GLVOL_FUZZ_SCALE``).

    ``fixed_short``: the short profile draws the same examples every run (hypothesis
    ``derandomize``), for tests whose first run of an example is slow and whose later runs are
    cached (the GPU tests: Mesa keeps each compiled kernel specialization on disk); the long
    profile still draws new examples every run.
    """
    scale = float(os.environ.get("GLVOL_FUZZ_SCALE", "1"))
    examples = max(1, int((short if profile == SHORT else long) * scale))
    return settings(settings.get_profile(profile), max_examples=examples, derandomize=fixed_short and profile == SHORT)


#: test name -> Counter of outcomes ("works", "refused", ...), printed by the terminal summary.
CASES = collections.defaultdict(collections.Counter)


def count(test: str, outcome: str, n: int = 1) -> None:
    CASES[test][outcome] += n


def assert_one_line(exc: BaseException) -> str:
    """The message of a glvol error, checked: one non-empty line, no traceback in it."""
    msg = str(exc)
    assert msg.strip(), f"{type(exc).__name__} with an empty message"
    # splitlines: a vertical tab, form feed, NEL or U+2028 breaks a line as well as a newline does.
    assert len(msg.splitlines()) == 1, f"{type(exc).__name__} message spans lines: {msg!r}"
    assert "Traceback" not in msg, f"a traceback inside the message: {msg!r}"
    return msg


def works_or_refuses(fn, *args, **kwargs):
    """``(result, None)`` when ``fn`` works, ``(None, error)`` for a one-line glvol error; anything
    else (another exception, a multi-line message) fails the test."""
    try:
        return fn(*args, **kwargs), None
    except GlvolError as exc:
        assert_one_line(exc)
        return None, exc


# ---- TOML texts ---------------------------------------------------------------------------
# tomllib reads TOML but does not write it; these write the subset the generators produce
# (tables, arrays of tables, inline tables, arrays, strings, numbers, booleans, dates).

_BARE = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def toml_key(k: str) -> str:
    return k if k and set(k) <= _BARE else toml_string(k)


def toml_string(s: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters (DEL too) escaped."""
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        text = repr(v)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def toml_text(doc: dict) -> str:
    """``doc`` as a TOML document: scalars and arrays first, then [tables] and [[arrays of tables]]."""
    lines = []

    def emit(table: dict, path: list):
        scalars = [(k, v) for k, v in table.items() if not isinstance(v, dict) and not _is_table_array(v)]
        for k, v in scalars:
            lines.append(f"{toml_key(k)} = {toml_value(v)}")
        for k, v in table.items():
            sub = path + [toml_key(k)]
            if isinstance(v, dict):
                lines.append(f"[{'.'.join(sub)}]")
                emit(v, sub)
            elif _is_table_array(v):
                for entry in v:
                    lines.append(f"[[{'.'.join(sub)}]]")
                    emit(entry, sub)

    emit(doc, [])
    return "\n".join(lines) + "\n"


#: TOML values of every type, with the edges a loader must refuse (NaN, Inf, huge integers,
#: empty strings and arrays, mixed arrays, tables where scalars belong, dates).
#: The edges get a branch of their own: drawn among everything else, 10**400 came up in 1 % of the
#: values and the fuzzer missed the loader's OverflowError on it for 11,000 files.
EDGES = [10**400, -(10**400), 2**64, 2**63, -(2**63) - 1, float("nan"), float("inf"), -float("inf"), 1e308, -1e308,
         5e-324, -0.0]
_scalars = st.one_of(
    st.sampled_from(EDGES),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 2, 3, 7, 8, 15, 16, 255, 256, 1024, 16384, 16385, 2**31, 2**63 - 1, -(2**63), 10**400]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 0.5, 1.0, 1.5, 1e-300, 1e308, -1e308, 179.9, 180.0, float("nan"), float("inf")]),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=12),
    st.sampled_from(["", " ", "nope", "union", "sphere", "box", "ct_bone", "mip", "l2", "directional", "ball.stl",
                     "v0.npy", "../v0.npy", "/", ".", "o0", "c0", "m0", "t0", "g0", "v0"]),
    st.datetimes(min_value=datetime.datetime(1, 1, 1, 0, 0), max_value=datetime.datetime(9999, 1, 1)),
    st.dates(),
)
toml_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(st.sampled_from(["a", "radius", "kind", "x"]),
                                                                          inner, max_size=3)),
    max_leaves=8,
)
