"""Generates the mesh files the scenes use (run from the repository root):

    python scenes/tools/make_meshes.py

The files are checked in; this script is how they were made and how to make them again. The meshes are
procedural (nothing downloaded) and deterministic.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from scenes.meshio import write_ply  # noqa: E402
from scenes.procedural import torus_knot  # noqa: E402


def main() -> None:
    root = Path(__file__).resolve().parents[1]
    v, f = torus_knot()
    # Stand the knot up: its axis along y, resting above the floor at y = 0.
    v = v[:, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])
    v[:, 1] += 1.0 - v[:, 1].min() - 0.7
    write_ply(root / "canonical" / "knot.ply", v, f)
    print(f"canonical/knot.ply: {len(v)} vertices, {len(f)} triangles")


if __name__ == "__main__":
    main()
