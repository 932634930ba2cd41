"""The scene format: ``load`` a TOML scene file into a validated, immutable ``Scene``.

See ``scenes/SPEC.md`` for the format and its conventions.
"""
from pathlib import Path

from .errors import Problem, SceneError
from .fields import FORMAT_VERSION
from .loader import check, load, loads, with_overrides
from .model import (Camera, Checker, Diffuse, DirectionalLight, Glass, Mesh, Mirror, PointLight,
                    Rectangle, RenderSettings, Scene, Sphere)

ROOT = Path(__file__).resolve().parent
CANONICAL_DIR = ROOT / "canonical"
STRESS_DIR = ROOT / "stress"


def canonical() -> list[Path]:
    """The canonical scene files, sorted by name."""
    return sorted(CANONICAL_DIR.glob("*.toml"))


def stress() -> list[Path]:
    """The stress scene files, sorted by name."""
    return sorted(STRESS_DIR.glob("*.toml"))


__all__ = ["load", "loads", "check", "with_overrides", "canonical", "stress", "Scene", "SceneError", "Problem",
           "FORMAT_VERSION", "Camera", "RenderSettings", "PointLight", "DirectionalLight", "Diffuse",
           "Checker", "Mirror", "Glass", "Sphere", "Rectangle", "Mesh"]
