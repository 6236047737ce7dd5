import numpy as np
import pytest

from pixelpilot.worlds.illumination.quality import (QualityConfig, calibrate_c, combined_level, entropy,
                                                  luminance_fraction, quality_terms, reward, user_weight)


def test_uniform_image_has_zero_entropy():
    assert entropy(np.full((3, 32, 32), 117, np.uint8)) == 0.0


def test_two_equal_grey_levels_have_one_bit():
    img = np.zeros((3, 32, 32), np.uint8)
    img[:, :16] = 200
    assert entropy(img) == pytest.approx(1.0)


def test_four_equal_levels_have_two_bits_and_sign_is_positive():
    img = np.zeros((3, 8, 8), np.uint8)
    for j, v in enumerate((0, 60, 120, 250)):
        img[:, 2 * j: 2 * j + 2] = v
    assert entropy(img) == pytest.approx(2.0)


def test_half_saturated_image_has_luminance_half():
    img = np.zeros((3, 10, 10), np.uint8)
    img[:, :5] = 255
    assert luminance_fraction(img) == pytest.approx(0.5)
    # HWC gives the same
    assert luminance_fraction(img.transpose(1, 2, 0)) == pytest.approx(0.5)


def test_luminance_threshold_is_on_0_255_lightness_scale():
    # sRGB grey 226 has L* ~ 89.9 -> 229 on 0-255; 229 -> L* ~ 91 -> 232: only the second counts
    low = np.full((3, 4, 4), 226, np.uint8)
    high = np.full((3, 4, 4), 229, np.uint8)
    assert luminance_fraction(low, 230) == 0.0
    assert luminance_fraction(high, 230) == 1.0


def test_weight_peak_and_pdf():
    cfg = QualityConfig()
    assert user_weight(205.3, cfg) == pytest.approx(1.0)
    assert user_weight(205.3 + 20.2, cfg) == pytest.approx(np.exp(-0.5))
    pdf = QualityConfig(weight_norm="pdf")
    assert user_weight(205.3, pdf) == pytest.approx(1 / (20.2 * np.sqrt(2 * np.pi)))


def test_quality_and_reward_by_hand():
    cfg = QualityConfig(c=-0.5)
    t = quality_terms(np.array([8.0, 0.0]), np.array([1.0, 1.0]), np.array([205.3, 205.3]), cfg)
    # 0.3 * 8/8 + 0.7 * 1 - 0.5 = 0.5 ; 0.3 * 0 + 0.7 - 0.5 = 0.2
    np.testing.assert_allclose(t["q"], [0.5, 0.2])
    np.testing.assert_array_equal(reward(np.array([-1e-9, 0.0, 0.3])), [0.0, 1.0, 1.0])


def test_calibrated_c_puts_the_chosen_share_in_the_zone():
    rng = np.random.default_rng(0)
    E, L, lvl = rng.uniform(0, 8, 1000), rng.uniform(0, 1, 1000), rng.uniform(0, 254, 1000)
    cfg = QualityConfig(zone_fraction=0.25)
    c = calibrate_c(E, L, lvl, cfg)
    q = quality_terms(E, L, lvl, cfg, c=c)["q"]
    assert (q >= 0).mean() == pytest.approx(0.25, abs=0.002)


def test_combined_level():
    np.testing.assert_allclose(combined_level(np.array([0, 254]), np.array([254, 254])), [127, 254])
