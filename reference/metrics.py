"""Image error metrics: plain functions ``metric(reference, test, *, mask=None, ...)``.

Images are H x W x 3 linear RGB (or H x W); ``mask`` is an H x W boolean region. Inputs are checked first
and refused with a message that says what is wrong. Per-pixel errors for the max/percentile/fraction
metrics are the largest absolute channel difference, as idiff does.
"""
from __future__ import annotations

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


def _pixels(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return a[mask]


def pixel_error(reference, test) -> np.ndarray:
    """H x W map of the largest absolute channel difference."""
    d = np.abs(np.asarray(test, np.float64) - np.asarray(reference, np.float64))
    return d.max(axis=-1) if d.ndim == 3 else d


def _empty(mask):
    return not mask.any()


def mae(reference, test, *, mask=None) -> float:
    """Mean absolute error over the masked pixels and all channels."""
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float(np.abs(_pixels(t - r, m)).mean())


def rmse(reference, test, *, mask=None) -> float:
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float(np.sqrt((_pixels(t - r, m) ** 2).mean()))


def relative_mse(reference, test, *, mask=None, eps: float = REL_EPS) -> float:
    """mean((test - ref)^2 / (ref^2 + eps)); scale-aware, and well-defined on black pixels."""
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float((_pixels((t - r) ** 2 / (r * r + eps), m)).mean())


def psnr(reference, test, *, mask=None, peak: float = 1.0) -> float:
    """PSNR in dB against a fixed peak (1.0: display white); inf for identical images."""
    e = rmse(reference, test, mask=mask)
    return float("inf") if e == 0 else float(20 * np.log10(peak / e))


def ssim_map(reference, test) -> np.ndarray:
    """scikit-image's H x W SSIM map on the sRGB-encoded images in [0, 1] (what people see)."""
    from skimage.metrics import structural_similarity

    r, t, _ = check_inputs(reference, test)
    a, b = srgb_encode(r) / 255.0, srgb_encode(t) / 255.0
    win = max(3, min(7, min(a.shape[:2]) // 2 * 2 - 1))
    _, smap = structural_similarity(a, b, data_range=1.0, channel_axis=-1 if a.ndim == 3 else None,
                                    full=True, win_size=win)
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
    import flip_evaluator

    r, t, _ = check_inputs(reference, test)
    a = (srgb_encode(r) / 255.0).astype(np.float32)
    b = (srgb_encode(t) / 255.0).astype(np.float32)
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
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float(pixel_error(r, t)[m].max())


def percentile_error(reference, test, *, mask=None, q: float = 99.0) -> float:
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float(np.percentile(pixel_error(r, t)[m], q))


def fraction_over(reference, test, *, mask=None, threshold: float = 0.016) -> float:
    """Fraction of pixels whose largest channel error exceeds ``threshold`` (idiff's -fail, 0.016 there)."""
    r, t, m = check_inputs(reference, test, mask)
    return float("nan") if _empty(m) else float((pixel_error(r, t)[m] > threshold).mean())


ALL = {"mae": mae, "rmse": rmse, "relative_mse": relative_mse, "psnr": psnr, "ssim": ssim, "flip": flip,
       "max_error": max_error, "p99_error": percentile_error, "fraction_over": fraction_over}
