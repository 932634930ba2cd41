"""Options of the test suite and shared fixtures.

--tracer-cmd "prog {scene} {out}"  gate another tracer: it must write a linear EXR to {out}; {spp} and
                                   {seed} are filled in too. Its images are checked in statistical mode.
--tracer-spp N                     samples per pixel asked of that tracer (default: gate.toml's spp)
--update-references                regenerate missing or stale references before the gate runs
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "gate"


def pytest_addoption(parser):
    g = parser.getgroup("whitted gate")
    g.addoption("--tracer-cmd", default=None, help='external tracer, e.g. "prog {scene} {out}" writing an EXR')
    g.addoption("--tracer-spp", type=int, default=None, help="spp asked of the external tracer")
    g.addoption("--update-references", action="store_true", help="regenerate missing or stale references first")


def pytest_configure(config):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    # Fuzzing explores new inputs on every local run; in CI (CI=true) it replays a fixed sequence, so that
    # a submission's fate never rests on the draw. Failures found locally are kept in .hypothesis/.
    from hypothesis import settings
    settings.register_profile("ci", derandomize=True, print_blob=True)
    if os.environ.get("CI"):
        settings.load_profile("ci")


@pytest.fixture(scope="session")
def update_references(request):
    return request.config.getoption("--update-references")


class ExternalTracer:
    """Runs a command that renders a scene to an EXR; the gate's pluggable tracer."""

    def __init__(self, template: str, spp: int | None):
        self.template = template
        self.spp = spp

    def render(self, scene, out: Path, spp: int, seed: int = 0):
        from scenes.images import read_exr
        cmd = self.template.format(scene=shlex.quote(str(scene.path)), out=shlex.quote(str(out)), spp=spp, seed=seed)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.exists():
            out.unlink()
        proc = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            pytest.fail(f"{scene.name}: tracer command failed ({proc.returncode}): {cmd}\n{proc.stderr[-2000:]}")
        return read_exr(out)


@pytest.fixture(scope="session")
def external_tracer(request):
    cmd = request.config.getoption("--tracer-cmd")
    return ExternalTracer(cmd, request.config.getoption("--tracer-spp")) if cmd else None


@pytest.fixture(scope="session")
def mi_variant():
    from reference.variant import choose
    return choose()
