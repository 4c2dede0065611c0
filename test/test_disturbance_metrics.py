"""Disturbance-rejection metrics (a push) against a signal whose answers are known exactly."""
from __future__ import annotations

import math

from ipc_control.analysis import metrics, segment_report as analysis
import numpy as np
import pytest
from scipy.special import lambertw

DT = 0.005
# Linear interpolation of a band crossing between 5 ms samples of these smooth signals: error
# O(DT^2 y'' / y'), 9e-6 s measured.
TIME_TOL_S = 1.0e-3
TAU = 0.25          # s: time constant of the tilt response
TAU_X = 0.6         # s: time constant of the cart's excursion
X_REF = 0.2


def impulse(t: np.ndarray, amplitude: float, tau: float) -> np.ndarray:
    """Critically damped impulse response a t exp(-t / tau): peak a tau / e at t = tau."""
    return amplitude * t * np.exp(-t / tau)


def falling_crossing(amplitude: float, tau: float, level: float) -> float:
    """Time after the peak where a t exp(-t / tau) = level: -tau W_-1(-level / (a tau))."""
    return float(-tau * lambertw(-level / (amplitude * tau), -1).real)


def response(amplitude: float, duration: float = 8.0) -> tuple[np.ndarray, ...]:
    t = np.arange(0.0, duration, DT)
    theta = -impulse(t, amplitude, TAU)     # a push toward +x the controller overcorrects
    x = X_REF + impulse(t, amplitude / 4.0, TAU_X)
    return t, x, theta


def test_peak_recovery_and_cart_excursion_match_closed_form() -> None:
    amplitude = 1.2  # rad/s: peak 0.11 rad = 6.3 deg
    t, x, theta = response(amplitude)
    m = metrics.disturbance_rejection(t, x, theta, X_REF, force=1.5)
    peak = amplitude * TAU / math.e
    # Both peaks (t = TAU = 50 DT, TAU_X = 120 DT) fall on samples: exact but for round-off,
    # so rel 1e-4 is slack; their times are taken on the 5 ms grid (abs DT).
    assert m.kind == 'disturbance' and m.excited and m.push_force_n == 1.5
    assert m.peak_abs_theta_deg == pytest.approx(math.degrees(peak), rel=1e-4)
    assert m.peak_theta_deg < 0.0
    assert m.peak_time_s == pytest.approx(TAU, abs=DT)
    band = 0.02 * peak
    assert m.theta_band_deg == pytest.approx(math.degrees(band), rel=1e-4)
    assert m.settling_time_s == pytest.approx(falling_crossing(amplitude, TAU, band),
                                              abs=TIME_TOL_S)
    x_peak = amplitude / 4.0 * TAU_X / math.e
    assert m.peak_abs_x_m == pytest.approx(x_peak, rel=1e-4)
    assert m.peak_x_time_s == pytest.approx(TAU_X, abs=DT)
    assert m.cart_settling_time_s == pytest.approx(
        falling_crossing(amplitude / 4.0, TAU_X, 0.02 * x_peak), abs=TIME_TOL_S)
    assert m.rise_time_s is None and analysis.not_excited_reason(m) is None
    rows = {r.metric: r for r in metrics.specification_table(m)}
    assert [r.result for r in rows.values()] == ['pass', 'pass', 'n/a']
    assert rows['peak tilt'].value == pytest.approx(m.peak_abs_theta_deg)  # the same figure
    assert 'not defined for a push' in rows['rise time'].definition


def test_small_push_uses_the_absolute_band_floor() -> None:
    amplitude = 0.15  # peak 0.0138 rad: 2 % of it is below 1 mrad
    t, x, theta = response(amplitude)
    m = metrics.disturbance_rejection(t, x, theta, X_REF)
    assert m.theta_band_deg == pytest.approx(math.degrees(metrics.THETA_BAND_FLOOR_RAD))
    assert m.settling_time_s == pytest.approx(
        falling_crossing(amplitude, TAU, metrics.THETA_BAND_FLOOR_RAD), abs=TIME_TOL_S)


def test_large_push_fails_the_angle_limit_and_a_late_one_never_recovers() -> None:
    t, x, theta = response(3.0)  # peak 0.276 rad = 15.8 deg
    rows = {r.metric: r.result
            for r in metrics.specification_table(metrics.disturbance_rejection(
                t, x, theta, X_REF))}
    assert rows == {'settling time': 'pass', 'peak tilt': 'fail', 'rise time': 'n/a'}
    short = t < 1.5  # the record ends before theta is back in the band
    m = metrics.disturbance_rejection(t[short], x[short], theta[short], X_REF)
    assert m.settling_time_s is None and 'outside the band' in m.settling_note
    assert metrics.specification_table(m)[0].result == 'fail'


def test_push_that_hardly_moves_the_pendulum_is_not_excited() -> None:
    t, x, theta = response(0.02)  # peak 0.1 deg
    m = metrics.disturbance_rejection(t, x, theta + 0.05, X_REF)  # offset: deviation counts
    assert not m.excited
    # The peak at t = TAU falls on a sample: exact but for round-off.
    assert m.max_theta_change_deg == pytest.approx(math.degrees(0.02 * TAU / math.e), rel=1e-4)
    assert 'from its value at the push' in analysis.not_excited_reason(m)
    assert {r.result for r in metrics.specification_table(m)} == {'n/a'}
