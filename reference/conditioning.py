"""Which pixels of an exact reference are ill-conditioned: their value depends on choices that two correct
renderers may make differently.

Exact mode compares two renderers on the same sub-pixel points, so away from such pixels they must agree to
floating-point precision. Two choices are free:
- where a secondary ray starts (every renderer moves it off the surface by some offset; Mitsuba by
  (1 + max|p|) x 2^-24 x 1500, a shadow ray also stopping a relative 10x that short of its light). A ray
  that grazes an occluder or a rim by less than such an offset goes one way in one renderer and the other
  way in the next;
- how a sample that lies on an edge is rounded (a silhouette, the seam of two rectangles, a tie between
  two surfaces at the same distance): a float32 ray and a double ray may land on different sides.

The reference's own exact render is repeated under small perturbations of exactly those choices, and a
pixel whose value moves by more than the gate's tolerance under any of them is ill-conditioned, with its
cause:
- ``offset``: offsets x 0.1 and x 10 (a range that holds typical hand-written epsilons, 1e-4 to 1e-3 at
  unit scale, and this project's tracer's 1e-11 x |p| only in the limit);
- ``edge``: every sample point moved by +-1/1024 pixel in x and in y (about 100 x Mitsuba's float32
  raster error, which is 1e-5 pixel, and far below any real fault's displacement).

A pixel is also ill-conditioned when one of its components (the radiance split by the first specular
event, reference.integrator.COMPONENTS) moves, even if their sum does not: the gate compares each one. A
component is judged in the units of its pixel (atol + rtol x |pixel|, the image's own tolerance), as the
gate judges it.

The mask is stored beside the exact reference (``conditioning.exr``: channels ``offset`` and ``edge``, 0 or
1, and ``spread``, the largest deviation seen) and the gate demands agreement everywhere else.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OFFSET_SCALES = (0.01, 0.1, 10.0)
SHIFT = 1.0 / 1024  # pixels
SHIFTS = ((SHIFT, 0.0), (-SHIFT, 0.0), (0.0, SHIFT), (0.0, -SHIFT))
# The shifts are made at Mitsuba's own offsets and at the smallest ones: a ray whose offsets drift it across
# an edge over many bounces (mirror_corridor: 15 reflections with Mitsuba's offsets add up to 5e-3 along the
# mirror, 16 reflections instead of 15) is on the edge only in the small-offset regime tracers use.
SHIFT_OFFSET_SCALES = (1.0, 0.01)
CAUSES = ("offset", "edge")
CHANNELS = CAUSES + ("spread",)


@dataclass
class Conditioning:
    offset: np.ndarray  # H x W bool: the value moves when the ray-start offsets change
    edge: np.ndarray  # H x W bool: the value moves when the sample points move by SHIFT
    spread: np.ndarray  # H x W float32: the largest deviation of any perturbation from the base image

    @property
    def ill(self) -> np.ndarray:
        return self.offset | self.edge

    def channels(self) -> dict[str, np.ndarray]:
        return {"offset": self.offset.astype(np.float32), "edge": self.edge.astype(np.float32),
                "spread": self.spread.astype(np.float32)}

    @classmethod
    def from_channels(cls, ch: dict[str, np.ndarray]) -> "Conditioning":
        return cls(offset=ch["offset"] > 0.5, edge=ch["edge"] > 0.5, spread=ch["spread"])

    def write(self, path) -> None:
        """conditioning.exr: the mask as RGB (for viewers) and the CHANNELS."""
        from scenes.images import write_exr
        write_exr(path, np.repeat(self.ill[..., None].astype(np.float32), 3, -1), extra=self.channels())

    @classmethod
    def read(cls, path) -> "Conditioning":
        from scenes.images import read_exr
        return cls.from_channels({n: read_exr(path, n) for n in CHANNELS})


def moved(base: np.ndarray, other: np.ndarray, atol: float, rtol: float, scale: np.ndarray | None = None) -> np.ndarray:
    """Pixels where ``other`` differs from ``base`` beyond the exact gate's tolerance (any channel), relative
    to ``scale`` (the pixel's value, for a component) or to ``base`` itself."""
    ref = base if scale is None else scale
    return (np.abs(other.astype(np.float64) - base) > atol + rtol * np.abs(ref)).any(axis=-1)


def measure(scene, base: np.ndarray, *, spp: int, atol: float, rtol: float, render=None,
            components: dict | None = None) -> Conditioning:
    """The conditioning mask of ``base`` (the exact reference of ``scene`` at ``spp`` centres) and of its
    ``components`` when given."""
    if render is None:
        from .render import render_whitted as render
    h, w = base.shape[:2]
    offset, edge = np.zeros((h, w), bool), np.zeros((h, w), bool)
    spread = np.zeros((h, w), np.float64)

    def deviation(r):
        m = moved(base, r.image, atol, rtol)
        dev = np.abs(r.image.astype(np.float64) - base).max(-1)
        for c, b in (components or {}).items():
            m |= moved(b, r.components[c], atol, rtol, scale=base)
            dev = np.maximum(dev, np.abs(r.components[c].astype(np.float64) - b).max(-1))
        return m, dev

    for k in OFFSET_SCALES:
        m, dev = deviation(render(scene, spp=spp, pattern="centers", offset_scale=k))
        offset |= m
        spread = np.maximum(spread, dev)
    for k in SHIFT_OFFSET_SCALES:
        for s in SHIFTS:
            m, dev = deviation(render(scene, spp=spp, pattern="centers", shift=s, offset_scale=k))
            edge |= m
            spread = np.maximum(spread, dev)
    return Conditioning(offset=offset, edge=edge, spread=spread.astype(np.float32))
