"""A set-point step is refused when the loop would leave the safe travel (issue 21)."""
from __future__ import annotations

from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import linearise
from ipc_control.loop.set_point import (
    HORIZON_S, SampledModel, set_point_problem, step_path, TRAVEL_MARGIN)
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings
import numpy as np
import pytest

PHYSICAL = load_physical_params(default_config_dir() / 'physical.yaml')
MODEL = SampledModel(*linearise(PHYSICAL), 200.0)
PAPER = read_gain_file(default_config_dir() / 'gain.yaml').K
SPEC = read_gain_file(default_config_dir() / 'gain_spec.yaml').K
X_LIMIT, THETA_LIMIT, V_MAX = 1.0, 0.5, 12.0


def problem(gain: np.ndarray, x_to: float, x_from: float = 0.0) -> str | None:
    return set_point_problem(MODEL, gain, x_from, x_to, V_MAX, X_LIMIT, THETA_LIMIT)


def test_the_issue_set_point_is_refused_and_a_modest_one_taken() -> None:
    refusal = problem(PAPER, 0.99)
    assert refusal is not None and 'x_limit' in refusal
    assert problem(PAPER, -0.99) is not None      # the same on the other side
    assert problem(PAPER, 0.5) is None
    assert problem(PAPER, 0.3, x_from=0.5) is None


@pytest.mark.parametrize('gain', [PAPER, SPEC], ids=['paper', 'spec'])
def test_every_accepted_step_keeps_the_margin_and_every_refused_one_breaks_it(
        gain: np.ndarray) -> None:
    for x_to in np.linspace(-0.95, 0.95, 39):
        path = step_path(MODEL, gain, 0.0, float(x_to), V_MAX)
        inside = (np.all(np.abs(path[:, 0]) < (1 - TRAVEL_MARGIN) * X_LIMIT)
                  and np.all(np.abs(path[:, 2]) < (1 - TRAVEL_MARGIN) * THETA_LIMIT))
        assert (problem(gain, float(x_to)) is None) == bool(inside), x_to


def test_a_stiff_gain_is_limited_by_the_tilt_of_a_large_step() -> None:
    refusal = problem(SPEC, 0.5)
    assert refusal is not None and 'tilt' in refusal


def test_the_prediction_follows_the_nonlinear_robot() -> None:
    # The pybullet robot, stepped 0.5 m with the paper's gain: its peak |x| within 1 cm of
    # the linear prediction (the tilt stays under 0.1 rad, where sin(t) = t to 0.2 %).
    settings = LoopSettings(v_max=V_MAX, delay_samples=1)
    with ClosedLoopSimulator(PHYSICAL, settings) as simulator:
        run = simulator.run(PAPER, np.zeros(4), HORIZON_S, x_ref=0.5)
    predicted = step_path(MODEL, PAPER, 0.0, 0.5, V_MAX)
    assert np.max(np.abs(run.states[:, 0])) == pytest.approx(
        np.max(np.abs(predicted[:, 0])), abs=0.01)
