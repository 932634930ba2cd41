"""Effect regions, taken from the reference's AOVs (never from the tracer under test).

- ``reflection`` / ``refraction``: a reflected / refracted ray with non-zero weight was traced for some
  sample of the pixel.
- ``shadow``: the camera ray's first hit is diffuse and at least one light faces it but is blocked for
  some sample; ``shadow_K`` for light K alone.
- ``lit_diffuse``: every sample's first hit is diffuse, no light is blocked, no specular ray was traced.
- ``edges``: silhouette pixels whose samples hit different shapes (the shape AOV has a non-zero variance),
  grown by one pixel; that is where sub-pixel sample placement matters most.
- ``background``: every sample missed, in the pixel and in its four neighbours. The exact reference's
  samples are the pixel's k x k centres; a jittered sample may fall anywhere in the pixel, so a pixel next to
  a silhouette takes some of the surface's light in statistical mode (cornell_box with the shadow rays not
  limited to the light: all of the background's bias, -0.041, sat in the 384 of its 8064 pixels that touch
  the walls; the 7680 others were exact).
- ``image``: every pixel.
Regions overlap (glass pixels are in both reflection and refraction).
"""
from __future__ import annotations

import numpy as np

ORDER = ("image", "reflection", "refraction", "shadow", "lit_diffuse", "edges", "background")


def _grow(mask: np.ndarray) -> np.ndarray:
    g = mask.copy()
    g[1:] |= mask[:-1]
    g[:-1] |= mask[1:]
    g[:, 1:] |= mask[:, :-1]
    g[:, :-1] |= mask[:, 1:]
    return g


def regions(aovs: dict[str, np.ndarray], n_lights: int | None = None) -> dict[str, np.ndarray]:
    """Named H x W boolean masks from the reference AOVs (refl, refr, diffuse, shape, shape2, occ_K)."""
    shape, shape2 = aovs["shape"], aovs["shape2"]
    h, w = shape.shape
    occ_names = sorted((k for k in aovs if k.startswith("occ_")), key=lambda k: int(k[4:]))
    if n_lights is not None:
        occ_names = occ_names[:n_lights]
    mixed = (shape2 - shape * shape) > 1e-4
    edges = _grow(mixed)
    diffuse_any = aovs["diffuse"] > 0
    occ_any = np.zeros((h, w), bool)
    out: dict[str, np.ndarray] = {"image": np.ones((h, w), bool)}
    out["reflection"] = aovs["refl"] > 0
    out["refraction"] = aovs["refr"] > 0
    per_light = {}
    for k in occ_names:
        m = diffuse_any & (aovs[k] > 0)
        per_light[f"shadow_{k[4:]}"] = m
        occ_any |= m
    out["shadow"] = occ_any
    out["lit_diffuse"] = (aovs["diffuse"] >= 1 - 1e-6) & ~occ_any & ~out["reflection"] & ~out["refraction"] & ~edges
    out["edges"] = edges
    missed = (shape == 0) & (shape2 == 0)
    out["background"] = missed & ~_grow(~missed)
    if len(per_light) > 1:
        out.update(per_light)
    return out


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two masks (1.0 when both are empty)."""
    union = (a | b).sum()
    return 1.0 if union == 0 else float((a & b).sum() / union)
