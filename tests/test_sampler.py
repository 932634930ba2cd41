"""The tracer's jittered sampler, tested directly on the points its core traces (tracer.sample_points).

Statistical mode sees only pixel means, and a sampler can keep those unbiased while its two-dimensional
distribution is wrong: axes correlated, samples confined to part of their stratum, pixels sharing one
sequence. These tests look at the points themselves, and each is shown failing on a planted sampler fault.
Every test uses fixed seeds, so a pass is reproducible; the significance level is 1e-3 per statistic.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import scenes
import tracer

ROOT = Path(__file__).resolve().parents[1]
ALPHA = 1e-3
K = 4  # 4 x 4 strata: spp 16


@pytest.fixture(scope="module")
def small_scene():
    s = scenes.load(ROOT / "scenes/canonical/hard_shadow.toml")
    return s


def offsets(points: np.ndarray, k: int):
    """Each sample's position inside its own stratum, in [0, 1)^2, and the stratum it fell in."""
    h, w, spp, _ = points.shape
    x = points[..., 0] - np.arange(w)[None, :, None]
    y = points[..., 1] - np.arange(h)[:, None, None]
    a, b = np.floor(x * k), np.floor(y * k)
    return x * k - a, y * k - b, a, b


def sampler_problems(points: np.ndarray, k: int) -> list[str]:
    """Every way the points fail to be independent, stratified and uniform (empty when they pass)."""
    from scipy import stats  # imported when a test runs: scipy.stats takes seconds to import
    problems = []
    u, v, a, b = offsets(points, k)
    s = np.arange(k * k)
    if not (np.array_equal(a, np.broadcast_to(s % k, a.shape)) and np.array_equal(b, np.broadcast_to(s // k, b.shape))):
        problems.append("samples outside their strata")
    uf, vf = u.ravel(), v.ravel()
    for name, x in (("x", uf), ("y", vf)):
        p = stats.kstest(x, "uniform").pvalue
        if p < ALPHA:
            problems.append(f"{name} offsets not uniform within strata (KS p = {p:.2g})")
    # joint uniformity on an 8 x 8 grid of the stratum: catches samples confined to part of it and any
    # dependence between the axes, linear or not
    hist, _, _ = np.histogram2d(uf, vf, bins=8, range=[[0, 1], [0, 1]])
    p = stats.chisquare(hist.ravel()).pvalue
    if p < ALPHA:
        problems.append(f"(x, y) not uniform over the stratum (chi-square p = {p:.2g})")
    r, p = stats.pearsonr(uf, vf)
    if p < ALPHA:
        problems.append(f"x and y correlated (r = {r:.3f}, p = {p:.2g})")
    # neighbouring pixels: sample i of pixel (x, y) against sample i of pixel (x + 1, y) and (x, y + 1)
    for name, (p0, p1) in (("horizontal", (u[:, :-1], u[:, 1:])), ("vertical", (v[:-1], v[1:]))):
        r, p = stats.pearsonr(p0.ravel(), p1.ravel())
        if p < ALPHA:
            problems.append(f"{name} neighbours correlated (r = {r:.3f}, p = {p:.2g})")
    flat = np.round(np.stack([u, v], -1).reshape(-1, k * k * 2), 12)
    if len(np.unique(flat, axis=0)) < len(flat):
        problems.append("pixels share a sample sequence")
    return problems


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_jittered_points_are_stratified_uniform_and_independent(small_scene, seed):
    pts = tracer.sample_points(small_scene, spp=K * K, seed=seed)
    assert not np.isnan(pts).any()
    assert sampler_problems(pts, K) == []


@pytest.mark.parametrize("fault,expected", [
    ("correlated_jitter", "x and y correlated"),
    ("half_stratum", "x offsets not uniform"),
    ("shared_sequence", "pixels share a sample sequence"),
])
def test_the_sampler_tests_fail_on_a_planted_sampler_fault(small_scene, fault, expected):
    pts = tracer.sample_points(small_scene, spp=K * K, seed=0, faults=tracer.FAULTS[fault])
    problems = sampler_problems(pts, K)
    assert any(expected in p for p in problems), problems


def test_correlated_axes_keep_pixel_means_unbiased_but_fail_here(small_scene):
    """Why these tests exist: with v = u every stratum is still sampled, so the pixel mean of a smooth
    image stays unbiased, yet half the stratum's area is never sampled off its diagonal."""
    pts = tracer.sample_points(small_scene, spp=K * K, seed=0, faults=tracer.FAULTS["correlated_jitter"])
    u, v, _, _ = offsets(pts, K)
    assert abs(u.mean() - 0.5) < 0.01 and abs(v.mean() - 0.5) < 0.01  # marginals look fine
    assert np.allclose(u, v)


def test_points_depend_on_the_seed_not_on_the_threads(small_scene):
    a = tracer.sample_points(small_scene, spp=16, seed=3, threads=1)
    b = tracer.sample_points(small_scene, spp=16, seed=3, threads=2)
    c = tracer.sample_points(small_scene, spp=16, seed=4, threads=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("spp", [1, 4, 16, 64])
def test_centers_are_mitsubas_unjittered_stratified_points(small_scene, spp):
    k = round(spp ** 0.5)
    pts = tracer.sample_points(small_scene, spp=spp, pattern="centers")
    s = np.arange(spp)
    expect_x = np.arange(pts.shape[1])[None, :, None] + ((s % k) + 0.5)[None, None] / k
    expect_y = np.arange(pts.shape[0])[:, None, None] + ((s // k) + 0.5)[None, None] / k
    assert np.array_equal(pts[..., 0], np.broadcast_to(expect_x, pts.shape[:3]))
    assert np.array_equal(pts[..., 1], np.broadcast_to(expect_y, pts.shape[:3]))


def test_a_non_square_spp_gives_independent_uniform_points_over_the_pixel(small_scene):
    pts = tracer.sample_points(small_scene, spp=5, seed=2)  # not a square: no strata (k = 1)
    assert sampler_problems(pts, 1) == []
