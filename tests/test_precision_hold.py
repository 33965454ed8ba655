"""The precision hold's metrics and the adaptive servo gain, against hand
values."""

import math

import numpy as np
import pytest

from uam_drake.control.config import ServoConfig
from uam_drake.control.estimator import ServoGain
from uam_drake.control.mission import LAND, PRECISION, SERVO
from uam_drake.control.uibvs import AdaptiveGain, adaptive_gain, servo_law
from uam_drake.mission.diagram import HoldMetrics


def test_hold_metrics_on_a_synthetic_log():
    # 10 samples at 0.1 s: servo, the precision hold (settling until 0.5 s,
    # then held), landing.
    time = np.arange(10) * 0.1
    phase = np.array([SERVO, SERVO, PRECISION, PRECISION, PRECISION,
                      PRECISION, PRECISION, PRECISION, LAND, LAND])
    position = np.array([9, 9, 9, 9, 9, 0.003, 0.004, 0.0, 9, 9])
    orientation = np.array([9, 9, 9, 9, 9, 0.001, 0.002, 0.002, 9, 9])
    metrics = HoldMetrics(time, phase, position, orientation, hold_start=0.5)
    # Held: samples 5, 6, 7 (t = 0.5, 0.6, 0.7).
    assert metrics["hold_rms_position_error"] == pytest.approx(
        math.sqrt((9e-6 + 16e-6 + 0.0) / 3))
    assert metrics["hold_rms_orientation_error"] == pytest.approx(
        math.sqrt((1e-6 + 4e-6 + 4e-6) / 3))
    assert metrics["hold_max_position_error"] == pytest.approx(0.004)
    assert metrics["hold_max_orientation_error"] == pytest.approx(0.002)
    assert metrics["hold_duration"] == pytest.approx(0.3)


def test_hold_metrics_without_a_hold_are_nan():
    time = np.arange(4) * 0.1
    phase = np.array([SERVO, SERVO, LAND, LAND])
    for start in (-1.0, 0.1):
        metrics = HoldMetrics(time, phase, np.ones(4), np.ones(4), start)
        assert metrics["hold_duration"] == 0.0
        assert math.isnan(metrics["hold_rms_position_error"])
        assert math.isnan(metrics["hold_max_position_error"])


def test_adaptive_gain_hand_values_and_slope():
    l0, linf, slope = 2.0, 0.5, 0.05
    assert adaptive_gain(0.0, l0, linf, slope) == pytest.approx(l0)
    assert adaptive_gain(1e4, l0, linf, slope) == pytest.approx(linf)
    # a = 1.5, b = 0.05 / 1.5 = 1/30: λ(30) = 1.5 e^-1 + 0.5.
    assert adaptive_gain(30.0, l0, linf, slope) == pytest.approx(
        1.5 * math.exp(-1.0) + 0.5)
    # The slope at 0 is −λ'0 (ViSP's "slope at zero" is the rate of fall).
    h = 1e-6
    fd = (adaptive_gain(h, l0, linf, slope)
          - adaptive_gain(0.0, l0, linf, slope)) / h
    assert fd == pytest.approx(-slope, rel=1e-4)
    # Monotone decreasing between the two limits.
    x = np.linspace(0.0, 500.0, 101)
    values = adaptive_gain(x, l0, linf, slope)
    assert np.all(np.diff(values) < 0) and np.all(values > linf)
    # λ0 = λ∞: the constant gain, whatever the slope.
    assert adaptive_gain(123.0, 0.3, 0.3, 0.7) == pytest.approx(0.3)


def test_adaptive_gain_on_the_image_error_uses_its_infinity_norm():
    gain = AdaptiveGain(2.0, 0.5, 0.05)
    error = np.array([3.0, -30.0, 10.0, 0.0, 1.0, 2.0, -4.0, 5.0])
    assert gain(error) == pytest.approx(1.5 * math.exp(-1.0) + 0.5)
    # servo_law with the callable: the twist of the constant λ(‖e‖∞).
    rng = np.random.default_rng(3)
    J = rng.normal(size=(8, 6))
    twist, sigma, _ = servo_law(J, error, gain)
    expected, _, _ = servo_law(J, error, gain(error))
    np.testing.assert_allclose(twist, expected)
    np.testing.assert_allclose(twist, -gain(error) * sigma)


def test_servo_gain_is_constant_unless_the_adaptive_gain_is_enabled():
    config = ServoConfig(gain=0.3)
    assert ServoGain(config) == 0.3
    config.adaptive_gain.enabled = True
    gain = ServoGain(config)
    assert gain(np.zeros(8)) == pytest.approx(
        config.adaptive_gain.gain_at_zero)
