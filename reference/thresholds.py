"""gate.toml read: each scene's thresholds per mode (the defaults with the scene's overrides) and the
documented reasons a scene is expected to differ. Below the gate and the store, which both need them."""
from __future__ import annotations

import functools
import tomllib
from pathlib import Path

GATE_FILE = Path(__file__).resolve().parent / "gate.toml"


@functools.lru_cache(maxsize=8)
def _gate_data(path: str, mtime_ns: int) -> dict:
    return tomllib.loads(Path(path).read_text())


def _gate(path: Path) -> dict:
    """gate.toml, parsed once per version of the file."""
    return _gate_data(str(path), Path(path).stat().st_mtime_ns)


def thresholds(scene_name: str, mode: str, path: Path = GATE_FILE) -> dict:
    """The scene's thresholds for a mode: the defaults with its overrides applied."""
    data = _gate(path)
    t = dict(data["default"][mode])
    t.update(data.get("scene", {}).get(scene_name, {}).get(mode, {}))
    return t


def expected_difference(scene_name: str, path: Path = GATE_FILE) -> str | None:
    """The documented reason a scene is expected to fail its gate (a known limit of one renderer), if any."""
    data = _gate(path)
    return data.get("scene", {}).get(scene_name, {}).get("expected_difference")
