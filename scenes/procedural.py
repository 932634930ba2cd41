"""Procedural meshes used by the scene tools and the benchmark (deterministic, nothing downloaded)."""
from __future__ import annotations

import numpy as np


def torus_knot(p: int = 2, q: int = 3, segments: int = 300, sides: int = 48, radius: float = 1.0,
               tube: float = 0.28) -> tuple[np.ndarray, np.ndarray]:
    """A (p, q) torus knot swept by a circle: segments x sides quads, two triangles each."""
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)

    def curve(tt):
        rr = radius * (2 + np.cos(q * tt)) / 3
        return np.stack([rr * np.cos(p * tt), rr * np.sin(p * tt), -radius * np.sin(q * tt) / 3], axis=1)

    c = curve(t)
    tangent = curve(t + 1e-4) - curve(t - 1e-4)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(tangent, np.array([0.0, 0.0, 1.0]))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    binormal = np.cross(tangent, normal)
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(a)[None, :, None] * normal[:, None] + np.sin(a)[None, :, None] * binormal[:, None]
    verts = (c[:, None] + tube * ring).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    v00 = i * sides + j
    v10 = ((i + 1) % segments) * sides + j
    v01 = i * sides + (j + 1) % sides
    v11 = ((i + 1) % segments) * sides + (j + 1) % sides
    faces = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3),
                            np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    # Orient outward: the face normal must point away from the tube's centre line.
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = c[np.repeat(np.arange(segments), sides)][faces[:, 0]]
    flip = np.einsum("ij,ij->i", n, tri.mean(1) - centre) < 0
    faces[flip] = faces[flip][:, ::-1]
    return verts, faces.astype(np.int32)
