"""Shared fixtures of this repository's own tests. The options that gate a tracer (``--whitted-*``) and the
``whitted`` fixture come from the package's pytest plugin (reports/plugin.py), as they do for a user."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "gate"


def pytest_configure(config):
    sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def update_references(request):
    return request.config.getoption("--whitted-update-references")


@pytest.fixture(scope="session")
def mi_variant():
    from reference.variant import choose
    return choose()
