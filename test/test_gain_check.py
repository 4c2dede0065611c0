"""Gain checks against known answers: ZOH of a double integrator, a delayed integrator loop."""
from __future__ import annotations

from ipc_control.design.gain_check import (
    as_gain_row, check_gain, discretise_zoh, GainPolicy, sampled_loop_with_delay)
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K
from ipc_lmi.errors import GainRejectedError
import numpy as np
import pytest

RATE_HZ = 200.0
PERIOD = 1.0 / RATE_HZ
INTEGRATOR_A = np.zeros((1, 1))
INTEGRATOR_B = np.ones((1, 1))


def test_paper_gain_passes() -> None:
    check = check_gain(PAPER_K, PAPER_A, PAPER_B, RATE_HZ)
    assert np.max(check.continuous_eigenvalues.real) < 0.0
    assert 0.0 < check.sampled_spectral_radius < 1.0
    assert check.rate_hz == RATE_HZ


def test_zoh_of_double_integrator_is_exact() -> None:
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    ad, bd = discretise_zoh(a, b, RATE_HZ)
    # The series of expm ends after two terms for this nilpotent A: exact but for round-off.
    np.testing.assert_allclose(ad, [[1.0, PERIOD], [0.0, 1.0]], atol=1e-14)
    np.testing.assert_allclose(bd, [[PERIOD ** 2 / 2.0], [PERIOD]], atol=1e-14)


def test_sampled_loop_structure() -> None:
    gain = np.array([-3.0])
    loop = sampled_loop_with_delay(INTEGRATOR_A, INTEGRATOR_B, gain, RATE_HZ)
    # x_{k+1} = x_k + T u_{k-1};  u_k = K x_k  (exact entries: round-off only)
    np.testing.assert_allclose(loop, [[1.0, PERIOD], [-3.0, 0.0]], atol=1e-14)


@pytest.mark.parametrize('k_times_period, stable', [(-0.5, True), (-1.5, False)])
def test_delay_destabilises_a_gain_the_continuous_loop_accepts(k_times_period: float,
                                                               stable: bool) -> None:
    """For xdot = u, u = k x with one sample of delay: z^2 - z - k T = 0, |z|^2 = -k T."""
    gain = np.array([k_times_period / PERIOD])
    expected_radius = np.sqrt(-k_times_period)
    if stable:
        check = check_gain(gain, INTEGRATOR_A, INTEGRATOR_B, RATE_HZ)
        # Eigenvalues of a 2x2 companion matrix: LAPACK round-off (1e-16) against 1e-9.
        assert check.sampled_spectral_radius == pytest.approx(expected_radius, rel=1e-9)
    else:
        with pytest.raises(GainRejectedError, match='one sample of delay is unstable'):
            check_gain(gain, INTEGRATOR_A, INTEGRATOR_B, RATE_HZ)


@pytest.mark.parametrize('gain, reason', [
    (np.zeros(4), 'not Hurwitz'),                   # open loop: the pendulum falls
    (-PAPER_K, 'not Hurwitz'),                      # the sign convention flipped
    ([np.nan, 1.0, 1.0, 1.0], 'non-finite'),
    ([1.0, 2.0, 3.0], 'must have 4 entries'),
    ('fast', 'not numeric'),
    (PAPER_K * 1e4, 'exceeds the limit'),
])
def test_bad_gains_are_rejected(gain: object, reason: str) -> None:
    with pytest.raises(GainRejectedError, match=reason):
        check_gain(gain, PAPER_A, PAPER_B, RATE_HZ)


@pytest.mark.parametrize('rate_hz', [0.0, -200.0, float('nan')])
def test_bad_rate_is_rejected(rate_hz: float) -> None:
    with pytest.raises(GainRejectedError, match='control rate'):
        check_gain(PAPER_K, PAPER_A, PAPER_B, rate_hz)


def test_as_gain_row_accepts_column_and_nested_forms() -> None:
    for form in (PAPER_K.tolist(), PAPER_K.reshape(1, 4), PAPER_K.reshape(4, 1)):
        np.testing.assert_array_equal(as_gain_row(form), PAPER_K)


def test_a_gain_without_margin_is_refused() -> None:
    """
    Refuse K_x = 0.0003 (issue 14 item 5): Hurwitz, but its slowest pole never returns the cart.

    The pole is at about -3e-5 1/s; the default margins refuse it, zero margins would not.
    """
    slow = [0.0003, 16.5, 64.4, 9.2]
    with pytest.raises(GainRejectedError, match='min_decay_rate'):
        check_gain(slow, PAPER_A, PAPER_B, RATE_HZ)
    with pytest.raises(GainRejectedError, match='max_spectral_radius'):
        check_gain(slow, PAPER_A, PAPER_B, RATE_HZ, GainPolicy(min_decay_rate=0.0))
    check = check_gain(slow, PAPER_A, PAPER_B, RATE_HZ,
                       GainPolicy(min_decay_rate=0.0, max_spectral_radius=1.0))
    # The slow pole is at -3e-5 1/s: 1e-3 tells it from the paper gain's -1.17, not its digits.
    assert -1e-3 < np.max(check.continuous_eigenvalues.real) < 0.0


def test_the_papers_gain_has_the_margins() -> None:
    """Slowest pole -1.17 1/s and radius exp(-1.17 / 200) = 0.9942, inside both defaults."""
    check = check_gain(PAPER_K, PAPER_A, PAPER_B, RATE_HZ,
                       GainPolicy(min_decay_rate=1.0, max_spectral_radius=0.995))
    # exp(-1.17 / 200) ignores the delay, which moves the slow mode by 3.7e-5 (0.994130
    # against 0.994167); rounding -1.1698 to -1.17 adds 1.2e-6.
    assert check.sampled_spectral_radius == pytest.approx(np.exp(-1.17 / RATE_HZ), abs=1e-4)
