"""Certificates for the loop as it runs: 200 Hz (or slower), zero-order hold, one sample delay."""
from __future__ import annotations

from pathlib import Path

from ipc_control.design.certificate import RESIDUAL_TOLERANCE
from ipc_control.design.discrete import (
    certify_sampled, design_sampled_input_bound, PEAK_TOLERANCE)
from ipc_control.design.gain_check import sampled_loop_with_delay
from ipc_control.design.lmi import DesignOptions, LmiDesigner
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K, PAPER_Q
from ipc_lmi.physical import load_physical_params
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings
import numpy as np
import pytest

Q = np.diag(PAPER_Q)
X0 = np.array([0.0, 0.0, 0.2, 0.0])
BOUND_V = 6.0
STEPS = 3000                 # 15 s at 200 Hz: the slowest mode (|z| = 0.995) decays by 3e-7
# The worst point sits on the bound by construction; the linear simulation reproduces it to
# round-off of 3000 matrix products.
SIMULATION_TOLERANCE_V = 1.0e-9
# The nonlinear robot departs from the linear model by O(theta^3) at 0.2 rad: a few percent.
NONLINEAR_TOLERANCE_V = 0.05
PHYSICAL = Path(__file__).resolve().parent.parent / 'config' / 'physical.yaml'


def _peak(gain: np.ndarray, xi: np.ndarray, rate_hz: float) -> float:
    """Return max |u_k| = |K x_k| of the linear sampled loop with delay from xi = [x; u]."""
    loop = sampled_loop_with_delay(PAPER_A, PAPER_B, gain, rate_hz)
    peak = 0.0
    for _ in range(STEPS):
        peak = max(peak, abs(float(gain @ xi[:-1])))
        xi = loop @ xi
    return peak


def _continuous(rate_hz: float):
    def design(bound: float) -> np.ndarray:
        return LmiDesigner(PAPER_A, PAPER_B, DesignOptions(v_max=bound), rate_hz).solve(
            Q, 1.0, X0).K
    return design


@pytest.mark.parametrize('rate_hz', [200.0, 50.0])
def test_sampled_input_bound_design_keeps_its_bound_on_the_delayed_loop(rate_hz: float) -> None:
    cert, used = design_sampled_input_bound(PAPER_A, PAPER_B, Q, 1.0, X0, BOUND_V, rate_hz,
                                            _continuous(rate_hz))
    # The design accepts a certified peak up to v_max (1 + PEAK_TOLERANCE): round-off of
    # the certificate (measured 5.80 V at 200 Hz, 5.9957 V at 50 Hz: inside by 3e-2, 7e-4).
    assert cert.peak_input <= BOUND_V * (1.0 + PEAK_TOLERANCE)
    worst = cert.worst_point()
    # The peak is |Kbar xi| at that very point: equal to round-off (1e-15).
    assert abs(float(np.append(cert.K, 0.0) @ worst)) == pytest.approx(cert.peak_input)
    assert _peak(cert.K, worst, rate_hz) <= cert.peak_input + SIMULATION_TOLERANCE_V
    # x0 lies in the ellipsoid: bounded by the certified peak (5.80 V, 5.97 V measured).
    assert _peak(cert.K, np.append(X0, 0.0), rate_hz) <= BOUND_V
    rng = np.random.default_rng(0)
    values, vectors = np.linalg.eigh(cert.ellipsoid)
    root = (vectors * np.sqrt(values)) @ vectors.T
    for _ in range(20):      # random points on the boundary of the certified ellipsoid
        direction = rng.normal(size=5)
        point = root @ (direction / np.linalg.norm(direction))
        assert _peak(cert.K, point, rate_hz) <= cert.peak_input + SIMULATION_TOLERANCE_V
    if rate_hz == 50.0:
        # At 50 Hz the continuous design's gain is NOT certified to 6 V on the delayed loop
        # (6.20 V): the sampled design had to tighten the continuous bound.
        plain = certify_sampled(PAPER_A, PAPER_B, _continuous(rate_hz)(BOUND_V), Q, 1.0, X0,
                                rate_hz)
        assert plain.peak_input > BOUND_V and used < BOUND_V


def test_continuous_ellipsoid_is_not_a_promise_for_the_delayed_loop() -> None:
    """The continuous design's worst ellipsoid point on the 200 Hz loop peaks above 6 V."""
    result = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(v_max=BOUND_V)).solve(Q, 1.0, X0)
    s = result.gamma * np.linalg.inv(result.P)
    worst = s @ result.K / np.sqrt(result.K @ s @ result.K)
    # The design bounds |K x| by v_max (1 - 1e-4) (lmi.INPUT_BOUND_MARGIN_RELATIVE), to the
    # solver's ~1e-5: 5.9994 V measured.
    assert abs(float(result.K @ worst)) == pytest.approx(BOUND_V, rel=1e-3)
    # 6.10 V from that point with no command pending (the issue saw 6.20 V on its loop).
    assert _peak(result.K, np.append(worst, 0.0), 200.0) > BOUND_V * 1.01


def test_sampled_input_bound_holds_on_the_nonlinear_robot_with_delay() -> None:
    cert, _ = design_sampled_input_bound(PAPER_A, PAPER_B, Q, 1.0, X0, BOUND_V, 200.0,
                                         _continuous(200.0))
    params = load_physical_params(PHYSICAL)
    loop = LoopSettings(v_max=12.0, delay_samples=1)
    with ClosedLoopSimulator(params, loop) as sim:
        run = sim.run(cert.K, X0, 10.0)
    assert run.recovered()
    assert np.max(np.abs(run.voltage)) <= BOUND_V + NONLINEAR_TOLERANCE_V


def test_certificates_of_the_paper_gain_are_checked() -> None:
    cert = certify_sampled(PAPER_A, PAPER_B, PAPER_K, Q, 1.0, np.array([0.0, 0.0, 0.1, 0.0]))
    # The input-bound ellipsoid is an SDP answer, checked to RESIDUAL_TOLERANCE (its feasibility
    # tolerance 1e-8 moves the residuals by about that much: -2.5e-9 measured).
    assert min(cert.residuals.values()) > -RESIDUAL_TOLERANCE
    assert 0.99 < cert.spectral_radius < 1.0
    # Sampling and the delay cost a little: gamma of the sampled loop above the continuous
    # x0^T P x0 = 2.90278 (docs/maths.md section 3), by about 10 % (3.194, from a Lyapunov
    # equation, no solver): the bounds are 10 % away from it, not its digits.
    assert 2.9028 < cert.gamma < 1.2 * 2.9028
