"""Image error metrics: plain functions ``metric(reference, test, *, mask=None, ...)``.

Images are H x W x 3 linear RGB (or H x W); ``mask`` is an H x W boolean region. Inputs are checked first
and refused with a message that says what is wrong. Per-pixel errors for the max/percentile/fraction
metrics are the largest absolute channel difference, as idiff does.
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from scenes.images import srgb_encode

REL_EPS = 1e-2  # relative MSE denominator floor, as in pbrt's and Mitsuba's relMSE


class MetricInputError(ValueError):
    pass


def check_inputs(reference, test, mask=None, *, names=("reference", "test")):
    """Validates and converts the inputs; returns (reference, test, mask) as float64 arrays and a bool mask."""
    out = []
    for name, a in zip(names, (reference, test)):
        if not isinstance(a, np.ndarray):
            raise MetricInputError(f"{name} must be a numpy array, not {type(a).__name__}")
        if a.dtype.kind not in "fiu":
            raise MetricInputError(f"{name} must hold numbers, not dtype {a.dtype}")
        if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
            raise MetricInputError(f"{name} must be H x W or H x W x 3, not shape {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            r, c = np.argwhere(bad)[0][:2]
            raise MetricInputError(f"{name} has {int(bad.any(axis=-1).sum() if a.ndim == 3 else bad.sum())} "
                                   f"non-finite pixels (NaN or Inf), the first at row {r}, column {c}")
        out.append(a.astype(np.float64, copy=False))
    if out[0].shape != out[1].shape:
        raise MetricInputError(f"{names[0]} and {names[1]} differ in shape: {out[0].shape} vs {out[1].shape}")
    h, w = out[0].shape[:2]
    if mask is None:
        mask = np.ones((h, w), dtype=bool)
    else:
        mask = np.asarray(mask)
        if mask.shape != (h, w):
            raise MetricInputError(f"mask must be {h} x {w}, not {mask.shape}")
        mask = mask.astype(bool)
    return out[0], out[1], mask


def _empty(mask):
    return not mask.any()


def mae(reference, test, *, mask=None) -> float:
    """Mean absolute error over the masked pixels and all channels."""
    return Comparison(reference, test).metric("mae", mask)


def rmse(reference, test, *, mask=None) -> float:
    return Comparison(reference, test).metric("rmse", mask)


def relative_mse(reference, test, *, mask=None, eps: float = REL_EPS) -> float:
    """mean((test - ref)^2 / (ref^2 + eps)); scale-aware, and well-defined on black pixels."""
    return Comparison(reference, test).metric("relative_mse", mask, eps=eps)


def psnr(reference, test, *, mask=None, peak: float = 1.0) -> float:
    """PSNR in dB against a fixed peak (1.0: display white); inf for identical images."""
    return Comparison(reference, test).metric("psnr", mask, peak=peak)


def ssim_map(reference, test) -> np.ndarray:
    """The H x W SSIM map on the sRGB-encoded images in [0, 1] (what people see)."""
    r, t, _ = check_inputs(reference, test)
    return _ssim_map8(srgb_encode(r), srgb_encode(t))


def _box_means(a: np.ndarray, b: np.ndarray, win: int) -> np.ndarray:
    """The means of a, b, a a, b b and a b over each pixel's win x win neighbourhood (5 x the image's
    shape), the images mirrored at their borders (d c b a | a b c d: scipy.ndimage's 'reflect'), by running
    sums along both axes; a zero first row and column make each window's sum a difference of two."""
    p = win // 2
    rest = ((0, 0),) * (a.ndim - 2)
    pa, pb = (np.pad(np.pad(x, ((p, p), (p, p)) + rest, mode="symmetric"), ((1, 0), (1, 0)) + rest) for x in (a, b))
    c = np.cumsum(np.stack([pa, pb, pa * pa, pb * pb, pa * pb]), axis=1)
    c = np.cumsum(c[:, win:] - c[:, :-win], axis=2)
    return (c[:, :, win:] - c[:, :, :-win]) / (win * win)


def _ssim_map8(r8: np.ndarray, t8: np.ndarray) -> np.ndarray:
    """SSIM (Wang et al. 2004) per pixel of two 8-bit images, each channel on its own, then averaged over
    the channels: a uniform 7 x 7 window (smaller for tiny images), sample covariances, K1 = 0.01,
    K2 = 0.03, dynamic range 1. scikit-image's structural_similarity(full=True) with those settings, to
    1e-12 (tests/test_metrics.py), without importing it and SciPy's ndimage (most of a second a run)."""
    a, b = r8 / 255.0, t8 / 255.0
    win = max(3, min(7, min(a.shape[:2]) // 2 * 2 - 1))
    n = win * win
    norm = n / (n - 1.0)
    ux, uy, uxx, uyy, uxy = _box_means(a, b, win)
    vx, vy, vxy = norm * (uxx - ux * ux), norm * (uyy - uy * uy), norm * (uxy - ux * uy)
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    smap = ((2 * ux * uy + c1) * (2 * vxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
    return smap.mean(axis=-1) if smap.ndim == 3 else smap


def ssim(reference, test, *, mask=None, similarity_map: np.ndarray | None = None) -> float:
    """SSIM averaged over the mask (pass a precomputed ``similarity_map`` to avoid recomputing it)."""
    r, t, m = check_inputs(reference, test, mask)
    if _empty(m):
        return float("nan")
    smap = ssim_map(r, t) if similarity_map is None else similarity_map
    return float(smap[m].mean())


def flip_map(reference, test) -> np.ndarray:
    """NVIDIA FLIP (flip-evaluator), LDR mode on the sRGB-encoded, clipped images, 67 pixels per degree.

    Returns the H x W error map in [0, 1].
    """
    r, t, _ = check_inputs(reference, test)
    return _flip_map8(srgb_encode(r), srgb_encode(t))


def _flip_map8(r8: np.ndarray, t8: np.ndarray) -> np.ndarray:
    import flip_evaluator

    a = (r8 / 255.0).astype(np.float32)
    b = (t8 / 255.0).astype(np.float32)
    if a.ndim == 2:
        a, b = np.repeat(a[..., None], 3, -1), np.repeat(b[..., None], 3, -1)
    emap, _, _ = flip_evaluator.evaluate(a, b, "LDR", inputsRGB=True, applyMagma=False)
    emap = np.asarray(emap, dtype=np.float64)
    return emap[..., 0] if emap.ndim == 3 else emap


def flip(reference, test, *, mask=None, error_map: np.ndarray | None = None) -> float:
    """Mean FLIP over the mask (pass a precomputed ``error_map`` to avoid recomputing it)."""
    r, t, m = check_inputs(reference, test, mask)
    if _empty(m):
        return float("nan")
    emap = flip_map(r, t) if error_map is None else error_map
    return float(emap[m].mean())


def max_error(reference, test, *, mask=None) -> float:
    return Comparison(reference, test).metric("max_error", mask)


def percentile_error(reference, test, *, mask=None, q: float = 99.0) -> float:
    return Comparison(reference, test).metric("p99_error", mask, q=q)


def fraction_over(reference, test, *, mask=None, threshold: float = 0.016) -> float:
    """Fraction of pixels whose largest channel error exceeds ``threshold`` (idiff's -fail, 0.016 there)."""
    return Comparison(reference, test).metric("fraction_over", mask, threshold=threshold)


class Comparison:
    """Two images checked and converted once, with the per-pixel maps the metrics read, each made when first
    read; ``metric`` and ``metrics`` read any region's values from them by its mask. The functions above
    are this for one metric; a verdict reads every metric of every region from one Comparison, instead of
    checking, converting and differencing the whole images again each time (most of a gate's own time)."""

    def __init__(self, reference, test, *, names=("reference", "test")):
        self._r, self._t, _ = check_inputs(reference, test, names=names)
        self.shape = self._r.shape[:2]
        self._encoded = None

    @cached_property
    def _d(self) -> np.ndarray:
        return self._t - self._r

    @cached_property
    def abs(self) -> np.ndarray:
        return np.abs(self._d)

    @cached_property
    def sq(self) -> np.ndarray:
        return self._d ** 2

    @cached_property
    def rel(self) -> np.ndarray:
        return self.sq / (self._r * self._r + REL_EPS)

    @cached_property
    def pixel_error(self) -> np.ndarray:
        """H x W: the largest absolute channel difference."""
        return self.abs.max(axis=-1) if self.abs.ndim == 3 else self.abs

    @property
    def encoded(self) -> tuple[np.ndarray, np.ndarray]:
        """Both images in 8-bit sRGB (srgb_encode), made once."""
        if self._encoded is None:
            self._encoded = (srgb_encode(self._r), srgb_encode(self._t))
        return self._encoded

    def ssim_map(self) -> np.ndarray:
        """ssim_map(reference, test), from the encoded images made once."""
        return _ssim_map8(*self.encoded)

    def flip_map(self) -> np.ndarray:
        """flip_map(reference, test), likewise."""
        return _flip_map8(*self.encoded)

    def _mask(self, mask) -> np.ndarray:
        if mask is None:
            return np.ones(self.shape, dtype=bool)
        m = np.asarray(mask)
        if m.shape != self.shape:
            raise MetricInputError(f"mask must be {self.shape[0]} x {self.shape[1]}, not {m.shape}")
        return m.astype(bool)

    def metric(self, name: str, mask=None, *, eps: float = REL_EPS, peak: float = 1.0, q: float = 99.0,
               threshold: float = 0.016, ssim_map: np.ndarray | None = None,
               flip_map: np.ndarray | None = None) -> float:
        """One metric (a key of ALL) over ``mask`` (None: the whole image); NaN over an empty mask.
        "ssim" and "flip" read the maps given."""
        m = self._mask(mask)
        if _empty(m):
            return float("nan")
        return self._metric(name, _Picked(self, m), eps=eps, peak=peak, q=q, threshold=threshold,
                            ssim_map=ssim_map, flip_map=flip_map)

    def _metric(self, name: str, px: "_Picked", *, eps: float = REL_EPS, peak: float = 1.0, q: float = 99.0,
                threshold: float = 0.016, ssim_map=None, flip_map=None) -> float:
        if name == "mae":
            return float(px("abs").mean())
        if name in ("rmse", "psnr"):
            e = px.rmse()
            return e if name == "rmse" else (float("inf") if e == 0 else float(20 * np.log10(peak / e)))
        if name == "relative_mse":
            rel = px("rel") if eps == REL_EPS else px.pick(self.sq / (self._r * self._r + eps))
            return float(rel.mean())
        if name == "max_error":
            return float(px("pixel_error").max())
        if name == "p99_error":
            return float(np.percentile(px("pixel_error"), q))
        if name == "fraction_over":
            return float((px("pixel_error") > threshold).mean())
        if name in ("ssim", "flip"):
            emap = ssim_map if name == "ssim" else flip_map
            if emap is None:
                raise ValueError(f"metric {name!r} needs its map")
            return float(px.pick(emap).mean())
        raise ValueError(f"unknown metric {name!r} (metrics are {', '.join(ALL)})")

    def metrics(self, names, mask, *, ssim_map: np.ndarray | None = None,
                flip_map: np.ndarray | None = None) -> dict:
        """``{name: metric(name, mask)}`` for each of ``names``, at the default parameters; each map's pixels
        under the mask picked once for all of them."""
        m = self._mask(mask)
        if _empty(m):
            return {n: float("nan") for n in names}
        px = _Picked(self, m)
        return {n: self._metric(n, px, ssim_map=ssim_map, flip_map=flip_map) for n in names}


class _Picked:
    """A Comparison's maps under one mask, each picked when first read (the same elements, in the same
    order, as indexing the map each time)."""

    def __init__(self, comparison: Comparison, mask: np.ndarray):
        self._c, self._got = comparison, {}
        self._at = np.flatnonzero(mask)  # taking by index is several times faster than a boolean mask

    def __call__(self, name: str) -> np.ndarray:
        """The comparison's map ``name`` under the mask."""
        if name not in self._got:
            self._got[name] = self.pick(getattr(self._c, name))
        return self._got[name]

    def pick(self, a: np.ndarray) -> np.ndarray:
        """``a[mask]`` of an H x W (x C) array."""
        return a.reshape((-1,) + a.shape[2:]).take(self._at, 0)

    def rmse(self) -> float:
        if "rmse" not in self._got:
            self._got["rmse"] = float(np.sqrt(self("sq").mean()))
        return self._got["rmse"]


ALL = {"mae": mae, "rmse": rmse, "relative_mse": relative_mse, "psnr": psnr, "ssim": ssim, "flip": flip,
       "max_error": max_error, "p99_error": percentile_error, "fraction_over": fraction_over}
