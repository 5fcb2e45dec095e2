"""Shared fixtures: one GL context for the session, golden-image options, the fuzzing profiles."""
import pathlib

import pytest

from fuzzing import CASES, register_profiles

# The hypothesis profiles of the fuzz tests (tests/fuzzing.py): short in the default run, long
# under -m slow. Their example database lives under .pytest_cache, which git ignores.
register_profiles(pathlib.Path(__file__).resolve().parents[1] / ".pytest_cache" / "hypothesis")


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true",
                     help="write golden images (only after the render matched the numpy reference in the same test)")


@pytest.fixture(scope="session")
def glctx():
    """The shared EGL (or OSMesa) context; skip the GPU tests when none gives GL 4.3."""
    from glvol.errors import UnsupportedContextError
    from glvol.gl.context import shared_context

    try:
        ctx = shared_context()
    except UnsupportedContextError as exc:
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    ctx.make_current()
    return ctx


@pytest.fixture
def update_golden(request):
    return request.config.getoption("--update-golden")


def pytest_terminal_summary(terminalreporter):
    """How many cases each fuzz test ran and how they ended (docs/reliability.md quotes these)."""
    if not CASES:
        return
    terminalreporter.section("fuzz cases")
    for test, outcomes in sorted(CASES.items()):
        detail = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
        terminalreporter.write_line(f"{test}: {sum(outcomes.values())} cases ({detail})")
