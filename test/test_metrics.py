"""Step-response metrics against signals whose answers are known exactly."""
from __future__ import annotations

import math

from ipc_control.analysis import metrics
from ipc_lmi.errors import SignalError
import numpy as np
import pytest
from scipy.optimize import brentq

RATE_HZ = 200.0
DT = 1.0 / RATE_HZ
# Linear interpolation between 5 ms samples of smooth signals is accurate to well under this.
TIME_TOL_S = 1.0e-3
ZETA = 0.5
OMEGA_N = 4.0
OMEGA_D = OMEGA_N * math.sqrt(1.0 - ZETA ** 2)


def second_order(t: np.ndarray | float) -> np.ndarray | float:
    """Return the exact unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    phi = math.acos(ZETA)
    return 1.0 - np.exp(-ZETA * OMEGA_N * t) / math.sqrt(1.0 - ZETA ** 2) * np.sin(
        OMEGA_D * t + phi)


def exact_second_order_settling(band: float) -> float:
    """Last time |y - 1| = band: between the last extremum above the band and the next one."""
    # Extrema of y - 1 are at k pi / wd with magnitude exp(-zeta wn t_k).
    k = 1
    while math.exp(-ZETA * OMEGA_N * (k + 1) * math.pi / OMEGA_D) > band:
        k += 1
    t_k = k * math.pi / OMEGA_D
    t_zero = t_k + (math.pi - math.acos(ZETA)) / OMEGA_D  # next zero of y - 1 after t_k
    return brentq(lambda t: abs(second_order(t) - 1.0) - band, t_k, t_zero, xtol=1e-12)


def time_axis(duration: float) -> np.ndarray:
    return np.arange(0.0, duration, DT)


def test_second_order_unit_step_matches_closed_form() -> None:
    t = time_axis(8.0)
    result = metrics.step_response(t, second_order(t), 0.0, 1.0)
    overshoot = math.exp(-math.pi * ZETA / math.sqrt(1.0 - ZETA ** 2))
    t10 = brentq(lambda s: second_order(s) - 0.1, 0.0, math.pi / OMEGA_D)
    t90 = brentq(lambda s: second_order(s) - 0.9, 0.0, math.pi / OMEGA_D)
    # The peak is taken on the 5 ms grid: it falls up to DT / 2 from a sample, where the
    # overshoot is lower by (wn DT / 2)^2 / 2 relative at most, 5e-5 (2.9e-5 measured).
    assert result.overshoot_fraction == pytest.approx(overshoot, rel=2e-3)
    assert result.peak_time == pytest.approx(math.pi / OMEGA_D, abs=DT)
    assert result.rise_time == pytest.approx(t90 - t10, abs=TIME_TOL_S)
    assert result.settling_time == pytest.approx(exact_second_order_settling(0.02),
                                                 abs=TIME_TOL_S)
    assert result.band == pytest.approx(0.02)  # 2 % of a unit step: round-off only


def test_first_order_rise_and_settling_are_tau_ln9_and_tau_ln50() -> None:
    tau = 0.3
    t = time_axis(5.0)
    result = metrics.step_response(t, 1.0 - np.exp(-t / tau), 0.0, 1.0)
    assert result.rise_time == pytest.approx(tau * math.log(9.0), abs=TIME_TOL_S)
    assert result.settling_time == pytest.approx(tau * math.log(50.0), abs=TIME_TOL_S)
    assert result.overshoot == 0.0
    assert result.peak_time is None


def test_tilt_recovery_overshoot_is_opposite_side_peak_in_degrees() -> None:
    theta0 = 0.1
    t = time_axis(8.0)
    theta = theta0 * (1.0 - second_order(t))
    result = metrics.tilt_recovery(t, np.zeros_like(t), theta, x_ref=0.0)
    overshoot = math.exp(-math.pi * ZETA / math.sqrt(1.0 - ZETA ** 2))
    # The 5 ms grid, as in the unit-step test above.
    assert result.overshoot_deg == pytest.approx(math.degrees(theta0 * overshoot), rel=2e-3)
    assert result.settling_time_s == pytest.approx(exact_second_order_settling(0.02),
                                                   abs=TIME_TOL_S)
    assert result.theta_band_deg == pytest.approx(math.degrees(0.02 * theta0))
    rows = {row.metric: row for row in metrics.specification_table(result)}
    assert rows['settling time'].result == 'pass'
    assert rows['overshoot'].result == 'pass'
    # 10-90 % of this response takes 0.41 s: inside the paper's 0.5 s.
    assert rows['rise time'].result == 'pass'


def test_tilt_recovery_small_tilt_uses_the_absolute_band_floor() -> None:
    theta0 = 0.02  # 2 % of it is 0.4 mrad, below the 1 mrad floor
    t = time_axis(8.0)
    result = metrics.tilt_recovery(t, np.zeros_like(t), theta0 * (1.0 - second_order(t)), 0.0)
    band = metrics.THETA_BAND_FLOOR_RAD / theta0
    assert result.theta_band_deg == pytest.approx(math.degrees(metrics.THETA_BAND_FLOOR_RAD))
    assert result.settling_time_s == pytest.approx(exact_second_order_settling(band),
                                                   abs=TIME_TOL_S)


def test_cart_step_with_initial_wrong_way_motion() -> None:
    # Step response of (1 - a s) / (s + 1)^2: undershoot 3 exp(-2/3) - 1 at t = 2/3 for a = 2.
    a = 2.0
    t = time_axis(12.0)
    y = 1.0 - np.exp(-t) * (1.0 + t) - a * t * np.exp(-t)
    x0, step = 0.05, 0.1
    theta = 0.03 * np.sin(t) * np.exp(-t)
    result = metrics.cart_step(t, x0 + step * y, theta, x_ref=x0 + step)
    # The minimum at 2/3 s lies 1.7 ms from a sample: y'' (1.7 ms)^2 / 2 = 2e-6 of the 0.54
    # undershoot, 4e-6 relative (measured).
    assert result.cart_undershoot_m == pytest.approx(step * (3.0 * math.exp(-2.0 / 3.0) - 1.0),
                                                     rel=1e-4)
    t10 = brentq(lambda s: 1.0 - math.exp(-s) * (1 + s) - a * s * math.exp(-s) - 0.1, 0.7, 10)
    t90 = brentq(lambda s: 1.0 - math.exp(-s) * (1 + s) - a * s * math.exp(-s) - 0.9, 0.7, 10)
    assert result.rise_time_s == pytest.approx(t90 - t10, abs=TIME_TOL_S)
    assert result.cart_overshoot_percent == 0.0
    # The same samples and the definition itself: round-off only.
    assert result.overshoot_deg == pytest.approx(math.degrees(np.max(np.abs(theta))))
    assert result.x_band_m == pytest.approx(0.02 * step)


def test_record_ending_outside_the_band_has_not_settled_and_fails() -> None:
    t = time_axis(1.5)  # the 2 % settling time of this response is 2.02 s
    theta = 0.1 * (1.0 - second_order(t))
    result = metrics.tilt_recovery(t, np.zeros_like(t), theta, 0.0)
    assert result.settling_time_s is None
    rows = {row.metric: row for row in metrics.specification_table(result)}
    assert rows['settling time'].result == 'fail'


def test_settling_needs_confirmation_before_the_end_of_the_record() -> None:
    t = time_axis(3.0)
    y = 1.0 - np.exp(-t / 0.3)  # enters the band at 0.3 ln 50 = 1.17 s
    t_settle, note = metrics.settling_time(t, y, 1.0, 0.02, confirm_s=2.0)
    assert t_settle is None and 'after entering the band' in note
    t_settle, note = metrics.settling_time(t, y, 1.0, 0.02, confirm_s=1.0)
    assert t_settle == pytest.approx(0.3 * math.log(50.0), abs=TIME_TOL_S)


def test_unexcited_response_is_not_judged() -> None:
    t = time_axis(3.0)
    theta = np.full_like(t, 1.0e-4)
    result = metrics.tilt_recovery(t, np.zeros_like(t), theta, 0.0)
    assert not result.excited and result.rise_time_s is None
    assert {row.result for row in metrics.specification_table(result)} == {'n/a'}


def test_diverging_response_fails_every_row() -> None:
    t = time_axis(2.0)
    theta = 0.1 * np.exp(5.1 * t)
    result = metrics.tilt_recovery(t, np.zeros_like(t), theta, 0.0)
    rows = {row.metric: row.result for row in metrics.specification_table(result)}
    assert rows == {'settling time': 'fail', 'overshoot': 'pass', 'rise time': 'fail'}


def test_control_effort_of_zero_order_held_commands() -> None:
    t = np.arange(0.0, 1.0, DT)
    voltage = np.where(t < 0.5, 2.0, -3.0)
    effort = metrics.control_effort(t, voltage, t_end=1.0)
    # Held commands on an exact grid: the sum is the integral, to round-off.
    assert effort.peak_abs_voltage_v == 3.0
    assert effort.control_energy_v2s == pytest.approx(0.5 * 4.0 + 0.5 * 9.0)
    assert metrics.control_effort(np.array([]), np.array([]), 1.0).commands == 0


def test_final_errors_average_the_last_window() -> None:
    t = time_axis(4.0)
    x = np.where(t > 3.0, 0.012, 0.5)
    theta = np.where(t > 3.0, math.radians(0.2), 0.3)
    errors = metrics.final_errors(t, x, theta, x_ref=0.01)
    # Means of constants: round-off only.
    assert errors.final_error_x_m == pytest.approx(0.002)
    assert errors.final_error_theta_deg == pytest.approx(0.2)


@pytest.mark.parametrize('t, y', [
    (np.array([0.0]), np.array([1.0])),
    (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0])),
    (np.array([0.0, 1.0]), np.array([0.0, np.nan])),
    (np.array([0.0, 1.0]), np.array([0.0, 1.0, 2.0])),
])
def test_invalid_signals_are_refused(t: np.ndarray, y: np.ndarray) -> None:
    with pytest.raises(SignalError):
        metrics.step_response(t, y, 0.0, 1.0)
