"""Options of the test suite and shared fixtures.

--tracer-cmd "prog {scene_json} {out} --spp {spp}"  gate another tracer (reference/external.py lists the
                                   placeholders): it must write a linear EXR to {out}
--tracer-pattern centers|jittered  its sample pattern: centers is gated in exact mode (against a reference at
                                   its own k x k centres), jittered statistically; undeclared: centers
--tracer-spp N                     samples per pixel asked of it (default: the scene's, or gate.toml's)
--tracer-timeout S                 seconds per scene before it is killed (default 600)
--tracer-label NAME                its name in messages and under out/gate/<scene>/
--update-references                regenerate missing or stale references before the gate runs
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "gate"


def pytest_addoption(parser):
    g = parser.getgroup("whitted gate")
    g.addoption("--tracer-cmd", default=None, help='external tracer, e.g. "prog {scene_json} {out}" writing an EXR')
    g.addoption("--tracer-pattern", default=None, choices=("centers", "jittered"),
                help="its sample pattern (centers: exact mode; jittered: statistical)")
    g.addoption("--tracer-spp", type=int, default=None, help="spp asked of the external tracer")
    g.addoption("--tracer-timeout", type=float, default=600.0, help="seconds per scene before it is killed")
    g.addoption("--tracer-label", default="external", help="its name in messages and artifact folders")
    g.addoption("--update-references", action="store_true", help="regenerate missing or stale references first")


def pytest_configure(config):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    # A bad --tracer-cmd declaration is one usage error before any test runs (exit 4), not an error per test.
    config._whitted_tracer = None
    cmd = config.getoption("--tracer-cmd")
    if cmd:
        from reference.external import LABEL, Tracer, UsageError
        o = config.getoption
        if not LABEL.fullmatch(o("--tracer-label")):  # it names folders under out/gate: never a path
            raise pytest.UsageError(f"--tracer-label: letters, digits, '-' and '_' only, at most 64 "
                                    f"(got {o('--tracer-label')!r})")
        try:
            config._whitted_tracer = Tracer(cmd, pattern=o("--tracer-pattern"), label=o("--tracer-label"),
                                            spp=o("--tracer-spp"), timeout=o("--tracer-timeout"))
        except UsageError as exc:
            raise pytest.UsageError(str(exc)) from None
    # Fuzzing explores new inputs on every local run; in CI (CI=true) it replays a fixed sequence, so that
    # a submission's fate never rests on the draw. Failures found locally are kept in .hypothesis/.
    from hypothesis import settings
    settings.register_profile("ci", derandomize=True, print_blob=True)
    if os.environ.get("CI"):
        settings.load_profile("ci")


@pytest.fixture(scope="session")
def update_references(request):
    return request.config.getoption("--update-references")


@pytest.fixture(scope="session")
def external_tracer(request):
    """The tracer given with --tracer-cmd, as a reference.external.Tracer (None: the built-in one)."""
    return request.config._whitted_tracer


@pytest.fixture(scope="session")
def mi_variant():
    from reference.variant import choose
    return choose()
