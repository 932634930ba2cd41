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

The reference's own exact render is repeated under each of those choices, and a pixel whose value moves
by more than the gate's tolerance under any of them is ill-conditioned, with its cause:
- ``offset``: the ray-start rules of RAY_STARTS: Mitsuba's own rule with its epsilons x 0.01, 0.1 and 10,
  a fixed 1e-3 along the normal with shadow rays that end at the light, and a t_min of 1e-3, 1e-4 and
  1e-5 along the ray itself (SPEC.md, "Choices left to the tracer": the range a tracer may choose from);
- ``edge``: every sample point moved by +-1/1024 pixel in x and in y (about 100 x Mitsuba's float32
  raster error, which is 1e-5 pixel, and far below any real fault's displacement);
- ``cutoff``: the tree limited by max_depth alone, without the weight cutoff (integrator.MIN_WEIGHT):
  light below a pruned branch is non-negative, so any cutoff from 0 to MIN_WEIGHT gives a value between
  the two renders.

A pixel is also ill-conditioned when one of its components (the radiance split by the first specular
event, reference.integrator.COMPONENTS) moves, even if their sum does not: the gate compares each one. A
component is judged in the units of its pixel (atol + rtol x |pixel|, the image's own tolerance), as the
gate judges it.

Besides the mask, each pixel keeps how far below and above its value the renders went (``below`` and
``above``, per channel, for the image and for each component): the gate asks a tracer's value to lie in
that range, within the tolerance, everywhere. A well-conditioned pixel's range is narrower than the
tolerance, but a choice may take it close to the tolerance's edge (cornell_box (167, 162) without the
cutoff: 0.99 of it), and float32 against double arithmetic then goes past it; inside the mask, a tracer
that made one of these choices gives a value in the range, and a fault mostly does not. Moves below 2 % of
the tolerance are stored as 0 (a range that small changes nothing, and the file stays small).

The mask is stored beside the exact reference (``conditioning.exr``: channels ``offset``, ``edge`` and
``cutoff``, 0 or 1, ``spread``, the largest deviation seen, and the layers ``below.*`` and ``above.*``
(``below_direct.*`` ... for the components)) and the gate demands agreement everywhere else.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .integrator import COMPONENTS, MITSUBA_START, unit_scale

VERSION = 5  # bump when what conditioning.exr marks changes: stored references record it
RAY_STARTS = (("mitsuba", 0.01), ("mitsuba", 0.1), ("mitsuba", 10.0), ("normal", 1e-3),
              ("ray", 1e-3), ("ray", 1e-4), ("ray", 1e-5))
SHIFT = 1.0 / 1024  # pixels
SHIFTS = ((SHIFT, 0.0), (-SHIFT, 0.0), (0.0, SHIFT), (0.0, -SHIFT))
# The shifts are made at Mitsuba's own offsets and at the smallest ones: a ray whose offsets drift it across
# an edge over many bounces (mirror_corridor: 15 reflections with Mitsuba's offsets add up to 5e-3 along the
# mirror, 16 reflections instead of 15) is on the edge only in the small-offset regime tracers use.
SHIFT_STARTS = (MITSUBA_START, ("mitsuba", 0.01))
CAUSES = ("offset", "edge", "cutoff")
CHANNELS = CAUSES + ("spread",)
PLANES = ("image",) + COMPONENTS
KEEP = 0.02  # of the tolerance: smaller moves are stored as 0


def _layer(side: str, plane: str) -> str:
    return side if plane == "image" else f"{side}_{plane}"


@dataclass
class Conditioning:
    offset: np.ndarray  # H x W bool: the value moves when the ray-start rule changes
    edge: np.ndarray  # H x W bool: the value moves when the sample points move by SHIFT
    cutoff: np.ndarray  # H x W bool: the value moves without the weight cutoff
    spread: np.ndarray  # H x W float32: the largest deviation of any perturbation from the base image
    below: dict  # PLANES -> H x W x 3 float32 (<= 0): how far below the base value the renders went
    above: dict  # PLANES -> H x W x 3 float32 (>= 0): how far above

    @property
    def ill(self) -> np.ndarray:
        return self.offset | self.edge | self.cutoff

    def outside(self, plane: str, value: np.ndarray, base: np.ndarray, atol: float, rtol: float,
                scale: np.ndarray | None = None) -> np.ndarray:
        """Pixels where ``value`` (the image or a component, ``plane``) lies outside the range the renders
        took around ``base``, beyond the gate's tolerance (relative to ``scale``, the pixel, or ``base``)."""
        d = value.astype(np.float64) - base
        tol = atol + rtol * np.abs(base if scale is None else scale)
        if plane not in self.below:  # a component the reference had no range for: the plain tolerance
            return (np.abs(d) > tol).any(axis=-1)
        return ((d < self.below[plane] - tol) | (d > self.above[plane] + tol)).any(axis=-1)

    def channels(self) -> dict[str, np.ndarray]:
        from scenes.images import component_channels
        layers = {_layer(side, p): getattr(self, side)[p] for side in ("below", "above") for p in self.below}
        return {**{c: getattr(self, c).astype(np.float32) for c in CAUSES},
                "spread": self.spread.astype(np.float32), **component_channels(layers)}

    def write(self, path) -> None:
        """conditioning.exr: the mask as RGB (for viewers), the CHANNELS and the range layers."""
        from scenes.images import write_exr
        write_exr(path, np.repeat(self.ill[..., None].astype(np.float32), 3, -1), extra=self.channels())

    @classmethod
    def read(cls, path) -> "Conditioning":
        from scenes.images import exr_channel_names, read_exr
        names = exr_channel_names(path)
        planes = [p for p in PLANES if f"{_layer('below', p)}.R" in names]
        ch = {n: read_exr(path, n) for n in CHANNELS}
        rng = {side: {p: read_exr(path, _layer(side, p)) for p in planes} for side in ("below", "above")}
        return cls(offset=ch["offset"] > 0.5, edge=ch["edge"] > 0.5, cutoff=ch["cutoff"] > 0.5,
                   spread=ch["spread"], **rng)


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
    masks = {c: np.zeros((h, w), bool) for c in CAUSES}
    spread = np.zeros((h, w), np.float64)
    bases = {"image": base, **(components or {})}
    below = {p: np.zeros(b.shape, np.float64) for p, b in bases.items()}
    above = {p: np.zeros(b.shape, np.float64) for p, b in bases.items()}

    def probe(cause, r):
        nonlocal spread
        got = {"image": r.image, **r.components}
        for p, b in bases.items():
            masks[cause] |= moved(b, got[p], atol, rtol, scale=base)
            d = got[p].astype(np.float64) - b
            spread = np.maximum(spread, np.abs(d).max(-1))
            np.minimum(below[p], d, out=below[p])
            np.maximum(above[p], d, out=above[p])

    for start in RAY_STARTS:
        if start[0] != "mitsuba" and not unit_scale(scene):
            continue  # a fixed distance is a choice only at unit scale (SPEC.md); elsewhere it is a breakdown
        probe("offset", render(scene, spp=spp, pattern="centers", ray_start=start))
    for start in SHIFT_STARTS:
        for s in SHIFTS:
            probe("edge", render(scene, spp=spp, pattern="centers", shift=s, ray_start=start))
    probe("cutoff", render(scene, spp=spp, pattern="centers", min_weight=0.0))
    small = KEEP * (atol + rtol * np.abs(base))
    for side in (below, above):
        for p, d in side.items():
            side[p] = np.where(np.abs(d) > small, d, 0.0).astype(np.float32)
    return Conditioning(**masks, spread=spread.astype(np.float32), below=below, above=above)
