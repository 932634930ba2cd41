"""Noise-aware per-pixel and per-region tests.

A pixel is compared as two means with variances (the variance of each mean, not of one sample):
Welch's t-test when both sides have a variance estimate with known degrees of freedom, Mitsuba's z-test
when only the reference has one. The p-values of the three channels are combined by Sidak (the smallest,
corrected for three looks), and the per-pixel significance is Sidak-corrected for the number of pixels,
so ``alpha`` is the chance of one false alarm in the whole image. An image passes when at least
``min_pass_fraction`` of its pixels pass (99.75 %, Mitsuba's own rule).

Both renderers compute in floating point, so two pixels never agree better than float32 allows: a variance
floor of (1e-4 |mean| + 1e-7)^2 stops noiseless pixels (background, flat light) from failing on round-off.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def sidak(alpha: float, m: int) -> float:
    """Per-test significance giving family-wise significance ``alpha`` over ``m`` independent tests."""
    return 1.0 - (1.0 - alpha) ** (1.0 / max(1, m))


def variance_floor(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (1e-4 * np.maximum(np.abs(a), np.abs(b)) + 1e-7) ** 2


def welch_p(mean_a, var_a, n_a, mean_b, var_b, n_b):
    """Two-sided Welch p-values per element; var_* are variances of the means, n_* sample counts."""
    va = np.asarray(var_a, np.float64)
    vb = np.asarray(var_b, np.float64)
    floor = variance_floor(mean_a, mean_b)
    denom = va + vb + floor
    t = (np.asarray(mean_a, np.float64) - mean_b) / np.sqrt(denom)
    dfa, dfb = max(n_a - 1, 1), max(n_b - 1, 1)
    df = denom ** 2 / ((va ** 2) / dfa + (vb ** 2) / dfb + floor ** 2 / 1e6 + 1e-300)
    df = np.clip(df, 1.0, 1e6)
    return 2 * _special().stdtr(df, -np.abs(t))  # scipy.stats.t.sf, without importing scipy.stats


def z_p(mean_test, mean_ref, var):
    """Two-sided z-test p-values with a known variance of the difference."""
    z = (np.asarray(mean_test, np.float64) - mean_ref) / np.sqrt(np.asarray(var, np.float64)
                                                                   + variance_floor(mean_test, mean_ref))
    return 2 * _special().ndtr(-np.abs(z))  # scipy.stats.norm.sf


@dataclass
class PixelTest:
    p: np.ndarray  # H x W combined p-value per pixel
    passed: np.ndarray  # H x W bool
    alpha_pixel: float
    test: str  # "welch" or "z"

    def pass_fraction(self, mask=None) -> float:
        m = np.ones_like(self.passed) if mask is None else mask
        return float(self.passed[m].mean()) if m.any() else float("nan")


def pixel_test(test, test_var, test_n, ref, ref_var, ref_n, *, alpha: float = 0.01) -> PixelTest:
    """Per-pixel test of a test image against a reference, both H x W x 3 means with variances of the mean.

    ``test_var=None`` selects the z-test (the test's variance unknown: the caller passes the reference's
    per-sample variance scaled to the test's sample count as ``ref_var``).
    """
    if test_var is None:
        p = z_p(test, ref, ref_var)
        kind = "z"
    else:
        p = welch_p(test, test_var, test_n, ref, ref_var, ref_n)
        kind = "welch"
    p_min = p.min(axis=-1)
    p_pix = 1 - (1 - p_min) ** 3  # Sidak over the three channels
    a = sidak(alpha, p_pix.size)
    return PixelTest(p=p_pix, passed=p_pix >= a, alpha_pixel=a, test=kind)


@dataclass
class BiasTest:
    mean_difference: float  # test - reference, averaged over the region's pixels and channels
    standard_error: float
    z: float
    p: float


def region_bias(test, test_var, ref, ref_var, mask, allowance: float = 0.0) -> BiasTest:
    """Is the region's mean difference explained by noise? Pixels are independent, channels are not: a
    pixel's channel-mean variance is bounded by the square of its mean channel standard deviation.
    ``allowance``: a mean difference that needs no explaining (what a legitimate choice moves it by); only
    the excess over it is tested."""
    return BiasMaps(test, test_var, ref, ref_var).test(mask, allowance)


class BiasMaps:
    """Each pixel's mean channel difference and mean channel standard deviation, made once for the bias
    tests of every region of one image."""

    def __init__(self, test, test_var, ref, ref_var):
        self.d = (np.asarray(test, np.float64) - ref).mean(axis=-1)
        self.sd = np.sqrt(np.asarray(test_var, np.float64) + ref_var + variance_floor(test, ref)).mean(axis=-1)

    def test(self, mask, allowance: float = 0.0) -> BiasTest:
        """region_bias over ``mask``."""
        d, sd = self.d[mask], self.sd[mask]
        n = d.size
        if n == 0:
            return BiasTest(float("nan"), float("nan"), float("nan"), 1.0)
        mean = float(d.mean())
        se = float(np.sqrt((sd ** 2).sum()) / n)
        excess = np.sign(mean) * max(0.0, abs(mean) - allowance)
        z = excess / se if se > 0 else (0.0 if excess == 0 else float("inf"))
        return BiasTest(mean, se, float(z), float(2 * _special().ndtr(-abs(z))))


def _special():
    """scipy.special, imported on first use (scipy.stats, which computes the same functions through it,
    takes seconds to import)."""
    from scipy import special
    return special
