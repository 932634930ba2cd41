"""Metrics and statistics on images with known answers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from reference import metrics as M
from reference import regions as R
from reference import stats as S

rng = np.random.default_rng(7)
REF = rng.uniform(0.05, 0.9, (24, 32, 3))


def test_identical_images_have_zero_error():
    for name in ("mae", "rmse", "relative_mse", "max_error", "p99_error", "fraction_over", "flip"):
        assert M.ALL[name](REF, REF.copy()) == pytest.approx(0.0, abs=1e-7), name
    assert M.psnr(REF, REF) == math.inf
    assert M.ssim(REF, REF) == pytest.approx(1.0)


def test_known_values():
    t = REF + 0.1
    assert M.mae(REF, t) == pytest.approx(0.1)
    assert M.rmse(REF, t) == pytest.approx(0.1)
    assert M.psnr(REF, t) == pytest.approx(20.0)  # 20 log10(1 / 0.1)
    assert M.relative_mse(REF, t) == pytest.approx(np.mean(0.01 / (REF ** 2 + 0.01)))
    assert M.max_error(REF, t) == pytest.approx(0.1)
    t2 = REF.copy()
    t2[:6] += 0.02  # a quarter of the rows, above idiff's 0.016
    assert M.fraction_over(REF, t2) == pytest.approx(0.25)
    assert M.fraction_over(REF, t2, threshold=0.05) == 0.0


def test_masks_restrict_every_metric():
    t = REF.copy()
    t[:, :16] += 0.5
    left = np.zeros(REF.shape[:2], bool)
    left[:, :16] = True
    assert M.mae(REF, t, mask=~left) == 0.0
    assert M.mae(REF, t, mask=left) == pytest.approx(0.5)
    assert M.flip(REF, t, mask=left) > M.flip(REF, t, mask=~left)
    assert math.isnan(M.rmse(REF, t, mask=np.zeros_like(left)))


def test_ssim_and_flip_grow_with_the_error():
    small, big = REF + rng.normal(0, 0.01, REF.shape), REF + rng.normal(0, 0.1, REF.shape)
    assert M.ssim(REF, big) < M.ssim(REF, small) < 1
    assert 0 < M.flip(REF, small) < M.flip(REF, big) <= 1


@pytest.mark.parametrize("bad,words", [
    (REF[:, :10], "differ in shape"),
    (np.where(REF > 0.5, np.nan, REF), "non-finite"),
    (REF.astype(str), "must hold numbers"),
    (REF[..., :2], "H x W x 3"),
    ([[1.0]], "numpy array"),
])
def test_bad_inputs_get_actionable_messages(bad, words):
    with pytest.raises(M.MetricInputError, match=words):
        M.mae(REF, bad)


def test_nan_message_names_the_first_pixel():
    t = REF.copy()
    t[3, 5, 1] = np.inf
    with pytest.raises(M.MetricInputError, match="row 3, column 5"):
        M.rmse(REF, t)


def test_sidak():
    assert S.sidak(0.01, 1) == pytest.approx(0.01)
    assert S.sidak(0.05, 10) == pytest.approx(1 - 0.95 ** 0.1)


def test_pixel_test_holds_its_false_alarm_rate_and_finds_bias():
    n, m = 16, 64
    truth = rng.uniform(0.1, 1.0, (64, 64, 3))
    sigma = 0.3
    fails = 0
    for trial in range(20):  # noise alone: whole-image false alarms at most alpha (Sidak over pixels)
        a = truth + rng.normal(0, sigma / math.sqrt(n), truth.shape)
        b = truth + rng.normal(0, sigma / math.sqrt(m), truth.shape)
        pt = S.pixel_test(a, np.full_like(a, sigma ** 2 / n), n, b, np.full_like(b, sigma ** 2 / m), m)
        fails += (~pt.passed).any()
    assert fails <= 2
    a = truth + 1.0 + rng.normal(0, sigma / math.sqrt(n), truth.shape)  # 13 sigma: t-test with 15 dof
    pt = S.pixel_test(a, np.full_like(a, sigma ** 2 / n), n, truth, np.full_like(truth, 1e-6), m)
    assert pt.pass_fraction() < 0.5


def test_bias_test_finds_a_small_shift_that_pixels_miss():
    # Jung, Hanika and Dachsbacher's point: a bias far below per-pixel noise is plain over a region.
    truth = np.full((100, 100, 3), 0.5)
    var = np.full_like(truth, 0.01)
    mask = np.ones(truth.shape[:2], bool)
    noisy = truth + rng.normal(0, 0.1, truth.shape)
    assert S.region_bias(noisy, var, truth, var * 0, mask).p > 0.001
    shifted = noisy + 0.01  # a tenth of one pixel's standard deviation
    pt = S.pixel_test(shifted, var, 16, truth, var * 0, 1024)
    assert pt.pass_fraction() > 0.99
    assert S.region_bias(shifted, var, truth, var * 0, mask).p < 1e-6


def test_round_off_never_fails_noiseless_pixels():
    a = np.full((8, 8, 3), 0.3)
    b = a * (1 + 1e-6)
    zero = np.zeros_like(a)
    assert S.pixel_test(a, zero, 16, b, zero, 1024).pass_fraction() == 1.0
    assert S.pixel_test(a + 0.01, zero, 16, b, zero, 1024).pass_fraction() == 0.0


def test_regions_from_aovs():
    h, w = 6, 8
    aov = {k: np.zeros((h, w), np.float32) for k in ("refl", "refr", "diffuse", "shape", "shape2", "occ_0")}
    aov["diffuse"][:, :4] = 1
    aov["shape"][:, :4] = 1
    aov["shape2"][:, :4] = 1
    aov["occ_0"][:2, :2] = 1
    aov["refl"][:, 6:] = 1
    aov["shape"][:, 6:] = 2
    aov["shape2"][:, 6:] = 4
    aov["shape"][:, 5], aov["shape2"][:, 5] = 1.5, 2.5  # samples on two shapes: a silhouette
    m = R.regions(aov)
    assert m["shadow"][:2, :2].all() and m["shadow"].sum() == 4
    assert m["reflection"][:, 6:].all() and not m["reflection"][:, :6].any()
    assert m["edges"][:, 4:7].all() and not m["edges"][:, :4].any()
    assert not (m["lit_diffuse"] & m["shadow"]).any() and m["lit_diffuse"][3:, :4].all()
    # column 4: every sample missed, but it touches surfaces on both sides, which a jittered sample there can
    # hit: no background pixel; in a wider band only the pixels whose neighbours missed too
    assert not m["background"].any()
    aov["shape"][:, 4:6], aov["shape2"][:, 4:6] = 0, 0
    aov["shape"][:, 6:7], aov["shape2"][:, 6:7] = 0, 0
    wide = R.regions(aov)["background"]
    assert wide[:, 5].all() and wide.sum() == h
    assert R.iou(m["shadow"], m["shadow"]) == 1.0 and R.iou(m["shadow"], ~m["shadow"]) == 0.0


@pytest.mark.parametrize("shape", [(192, 256, 3), (9, 5, 3), (40, 30)])
def test_ssim_map_is_scikit_images(shape):
    """The SSIM map is scikit-image's structural_similarity (uniform 7 x 7 window, sample covariance,
    reflected borders) on the 8-bit sRGB images, averaged over the channels, to rounding."""
    from skimage.metrics import structural_similarity

    from scenes.images import srgb_encode
    g = np.random.default_rng(11)
    a = g.random(shape)
    b = np.clip(a + g.normal(0, 0.05, shape), 0, 1)
    b[: shape[0] // 3] = a[: shape[0] // 3]  # identical rows too: SSIM 1 there
    a8, b8 = srgb_encode(a), srgb_encode(b)
    win = max(3, min(7, min(shape[:2]) // 2 * 2 - 1))
    _, want = structural_similarity(a8 / 255.0, b8 / 255.0, data_range=1.0, full=True, win_size=win,
                                    channel_axis=-1 if len(shape) == 3 else None)
    want = want.mean(-1) if want.ndim == 3 else want
    got = M.ssim_map(a, b)
    assert got.shape == shape[:2] and np.abs(got - want).max() < 1e-12
    assert M.ssim(a, b) < 1 and M.ssim(a, a) == pytest.approx(1.0, abs=1e-12)
