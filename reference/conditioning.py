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
  1e-3 along the normal, fixed and x max(1, |p|), with shadow rays that end at the light, and a t_min of
  1e-3, 1e-4 and 1e-5 along the ray itself, and of 1e-3 x max(1, |p|) (SPEC.md, "Choices left to the
  tracer": the range a tracer may choose from). A pixel that moves with the offset *in proportion to it*
  (every render of each of its samples on one line d(s) = g (s - 1) in Mitsuba's scale s, ``_line_error``) is not ill-conditioned
  but ``smooth``: a mirror or glass shows a point moved by the offset, over a gradient; any offset a tracer
  may choose gives a value on that line, inside the range the renders took, so the gate judges it there,
  like any pixel, with no allowance (at the canonical scenes' own 4 spp that was 1.9 % to 3.5 % of the
  mirror and glass scenes, most of their old mask). Only a sample that jumps (a shadow ray that grazes an
  occluder, an edge seen in a mirror or through glass, a rim) leaves its pixel ill-conditioned;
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
``cutoff``, 0 or 1, ``smooth`` (0 or 1, not part of the mask), ``spread``, the largest deviation seen, and the layers ``below.*`` and ``above.*``
(``below_direct.*`` ... for the components)) and the gate demands agreement everywhere else.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .integrator import COMPONENTS, MITSUBA_START, unit_scale

VERSION = 6  # bump when what conditioning.exr marks changes: stored references record it
RAY_STARTS = (("mitsuba", 0.01), ("mitsuba", 0.1), ("mitsuba", 10.0), ("normal", 1e-3), ("normal_rel", 1e-3),
              ("ray", 1e-3), ("ray", 1e-4), ("ray", 1e-5), ("ray_rel", 1e-3))
FIXED = ("normal", "ray")  # the rules of a fixed distance: a choice at unit scale only
SHIFT = 1.0 / 1024  # pixels
SHIFTS = ((SHIFT, 0.0), (-SHIFT, 0.0), (0.0, SHIFT), (0.0, -SHIFT))
# The shifts are made at Mitsuba's own offsets and at the smallest ones: a ray whose offsets drift it across
# an edge over many bounces (mirror_corridor: 15 reflections with Mitsuba's offsets add up to 5e-3 along the
# mirror, 16 reflections instead of 15) is on the edge only in the small-offset regime tracers use.
SHIFT_STARTS = (MITSUBA_START, ("mitsuba", 0.01))
CAUSES = ("offset", "edge", "cutoff")
CHANNELS = CAUSES + ("smooth", "spread")
PLANES = ("image",) + COMPONENTS
KEEP = 0.02  # of the tolerance: smaller moves are stored as 0


def _layer(side: str, plane: str) -> str:
    return side if plane == "image" else f"{side}_{plane}"


@dataclass
class Conditioning:
    offset: np.ndarray  # H x W bool: the value moves when the ray-start rule changes
    edge: np.ndarray  # H x W bool: the value moves when the sample points move by SHIFT
    cutoff: np.ndarray  # H x W bool: the value moves without the weight cutoff
    smooth: np.ndarray  # H x W bool: it moves with the offset, in proportion (not ill-conditioned: judged in its range)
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

    def beyond(self, plane: str, value: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``value`` moved to the nearest point of the range the renders took around ``base``, plus its
        excess beyond it: base + excess. A pixel that some probed choice moves smoothly (``smooth``) is
        judged by its excess alone, in the regions' relative MSE as in the mismatch count."""
        d = value.astype(np.float64) - base
        if plane not in self.below:
            return value
        excess = d - np.clip(d, self.below[plane], self.above[plane])
        return (base + excess).astype(np.float32)

    def channels(self) -> dict[str, np.ndarray]:
        from scenes.images import component_channels
        layers = {_layer(side, p): getattr(self, side)[p] for side in ("below", "above") for p in self.below}
        return {**{c: getattr(self, c).astype(np.float32) for c in CAUSES + ("smooth",)},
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
        return cls(offset=ch["offset"] > 0.5, edge=ch["edge"] > 0.5, cutoff=ch["cutoff"] > 0.5, smooth=ch["smooth"] > 0.5,
                   spread=ch["spread"], **rng)


def finer(scene, k: int):
    """``scene`` with a film k times wider and higher: its pixel centres are the k x k sub-pixel centres of
    the scene's own pixels (their means match a k x k-centres render to 1e-7), one sample each."""
    import dataclasses
    c = scene.camera
    return dataclasses.replace(scene, camera=dataclasses.replace(c, width=k * c.width, height=k * c.height))


def _s_range(rule: str, e: float) -> tuple[float, float]:
    """The scale s of Mitsuba's rule, (1 + max_i |p_i|) RAY_EPSILON s, that a rule along the normal amounts
    to at some hit point p: e / (RAY_EPSILON (1 + m)) for a fixed e (m = max_i |p_i| >= 0: s from 0 to
    e / RAY_EPSILON); e max(1, |p|) / (RAY_EPSILON (1 + m)) for a relative one (m <= |p| <= sqrt(3) m: from
    e / (2 RAY_EPSILON), at m = 1, to sqrt(3) e / RAY_EPSILON)."""
    from .integrator import RAY_EPSILON
    if rule == "normal":
        return 0.0, e / RAY_EPSILON
    return e / (2.0 * RAY_EPSILON), 3.0 ** 0.5 * e / RAY_EPSILON


def _line_error(rule, d: np.ndarray, g: np.ndarray) -> np.ndarray:
    """How far one sample's deviation ``d`` under ``rule`` lies from the line d(s) = g (s - 1) in Mitsuba's
    scale s (``g`` read from s = 10): s itself for Mitsuba's rule, 0 for a t_min (the ray starts on the
    surface), and anywhere over the s a rule along the normal amounts to (_s_range)."""
    if rule[0] == "mitsuba":
        return np.abs(d - g * np.float32(rule[1] - 1.0))
    if rule[0] in ("ray", "ray_rel"):
        return np.abs(d + g)
    s_lo, s_hi = (np.float32(x - 1.0) for x in _s_range(*rule))
    lo, hi = np.minimum(g * s_lo, g * s_hi), np.maximum(g * s_lo, g * s_hi)
    return np.maximum(lo - d, d - hi).clip(0.0)


def _pixel_sum(a: np.ndarray, k: int) -> np.ndarray:
    """Per-sample values (k H x k W x ...) summed over each pixel's k x k samples."""
    kh, kw = a.shape[:2]
    return a.reshape(kh // k, k, kw // k, k, *a.shape[2:]).sum((1, 3), dtype=np.float64)


def measure(scene, base: np.ndarray, *, spp: int, atol: float, rtol: float, render=None,
            components: dict | None = None) -> Conditioning:
    """The conditioning mask of ``base`` (the exact reference of ``scene`` at ``spp`` = k x k centres) and of
    its ``components`` when given.

    Sample by sample: every render is made at one centre per pixel of a film k times wider and higher,
    whose pixel centres are the k x k sub-pixel centres of ``base`` (the same points: their pixel means agree
    with ``base`` to 1e-7), so that each sample's own move is seen, not only its pixel's sum. Two samples that
    jump in opposite directions under one choice (whitted_1980 (84, 83) at Mitsuba's offsets x 10: +3.52e-3
    and -3.59e-3 in green, the pixel's sum 4e-5) cancel in the pixel and not here; and a tracer may make its
    choices differently for each sample (a relative offset is a different distance at every hit), so a
    pixel's range is the sum over its samples of each sample's own range: any mix of the probed choices
    lands in it. A pixel is moved by a cause when its samples' largest moves under it add up to more than
    the tolerance; it is smooth when every one of its samples moves on the offset's line (``_line_error``),
    to within the tolerance over the pixel."""
    import math
    if render is None:
        from .render import render_whitted as render
    h, w = base.shape[:2]
    k = math.isqrt(spp)
    if k * k != spp:
        raise ValueError(f"the conditioning needs a square spp (got {spp})")
    big = finer(scene, k)
    bases = {"image": base, **(components or {})}
    names = list(bases)  # the planes, stacked as one array of 3 x len(names) channels
    tol = atol + rtol * np.abs(base.astype(np.float64))  # a pixel's tolerance, in its units
    tol_all = np.concatenate([tol] * len(names), -1)

    def samples(**kw):
        r = render(big, spp=1, pattern="centers", aovs=False, **kw)
        if r.film is not None and names == ["image", *COMPONENTS] and r.film.shape[-1] == 3 * len(names):
            return r.film  # the film's channels are these planes in this order: no copy
        got = {"image": r.image, **r.components}
        return np.concatenate([np.asarray(got[p], np.float32) for p in names], -1)  # float32, as rendered

    b1 = samples()
    lo = np.zeros_like(b1)  # each sample's lowest and highest deviation, 0 included
    hi = np.zeros_like(b1)
    reach = {c: np.zeros_like(b1) for c in CAUSES}  # its largest |deviation| under each cause
    line = np.zeros_like(b1)  # its largest distance from the offset's line

    def probe(cause, got):
        d = np.subtract(got, b1, out=got if got.flags.writeable else None)
        np.minimum(lo, d, out=lo)
        np.maximum(hi, d, out=hi)
        np.maximum(reach[cause], np.abs(d), out=reach[cause])
        return d

    starts = [st for st in RAY_STARTS if not (st[0] in FIXED and not unit_scale(scene))]
    # (a fixed distance is a choice only at unit scale (SPEC.md); elsewhere it is a breakdown)
    lever = ("mitsuba", 10.0)
    g = probe("offset", samples(ray_start=lever)) / np.float32(9.0)
    for start in starts:
        if start != lever:
            np.maximum(line, _line_error(start, probe("offset", samples(ray_start=start)), g), out=line)
    for start in SHIFT_STARTS:
        for sh in SHIFTS:
            probe("edge", samples(shift=(sh[0] * k, sh[1] * k), ray_start=start))  # in the big film's pixels
    probe("cutoff", samples(min_weight=0.0))

    n = float(spp)
    masks = {c: (_pixel_sum(reach[c], k) / n > tol_all).any(-1) for c in CAUSES}
    smooth = (_pixel_sum(line, k) / n <= tol_all).all(-1)
    masks["smooth"] = masks["offset"] & smooth
    masks["offset"] &= ~masks["smooth"]
    # The samples' means against the base itself (the same points, computed through another film): far
    # below the tolerance (1e-7 measured); any more is an edge that the film's rounding moves.
    d0 = _pixel_sum(b1, k) / n - np.concatenate([np.asarray(bases[p], np.float64) for p in names], -1)
    masks["edge"] |= (np.abs(d0) > tol_all).any(-1)
    bl = np.minimum(_pixel_sum(lo, k) / n + np.minimum(d0, 0.0), 0.0)
    ab = np.maximum(_pixel_sum(hi, k) / n + np.maximum(d0, 0.0), 0.0)
    spread = np.maximum(-bl, ab).max(-1)
    small = KEEP * tol_all
    bl = np.where(np.abs(bl) > small, bl, 0.0).astype(np.float32)
    ab = np.where(np.abs(ab) > small, ab, 0.0).astype(np.float32)
    below = {p: bl[..., 3 * i:3 * i + 3].copy() for i, p in enumerate(names)}
    above = {p: ab[..., 3 * i:3 * i + 3].copy() for i, p in enumerate(names)}
    return Conditioning(**masks, spread=spread.astype(np.float32), below=below, above=above)
