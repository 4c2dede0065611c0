"""
Whether a new cart set-point is reachable without leaving the safe travel (issue 21).

``|x_ref| < x_limit`` is not enough: the cart does not glide to a new set-point, it first runs
the other way to tilt the rod towards the target, then overshoots it (the loop is non-minimum
phase in x). A set-point of 0.99 m with x_limit 1 m therefore drove the cart into its stop.
:func:`set_point_problem` predicts the cart's path for the step from the set-point in force to
the asked one (the robot at rest at the old one), with the loop as it runs: the sampled linear
model (zero-order hold at the loop rate), the gain in force, the saturation to v_max and one
sample of delay, and refuses the step if that path comes closer than TRAVEL_MARGIN of x_limit
to either stop. The margin is what the prediction leaves out: pushes, sensor noise and the
model's nonlinearity (under 1 % at the tilts of a set-point step); a tenth of the travel
keeps a 1.2 N push during the step from reaching the stop.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from ipc_lmi.loop_law import control_voltage
import numpy as np
from scipy.linalg import expm

# The share of x_limit kept free of the predicted path of a set-point step.
TRAVEL_MARGIN = 0.1
# How long the step is followed (s): the shipped gains settle the cart in about 3 s.
HORIZON_S = 10.0
# A predicted path this many x_limits out is a loop that diverges (saturated), not a peak.
DIVERGED = 10.0


@dataclass(frozen=True)
class SampledModel:
    """The linear model x' = A x + B u sampled with a zero-order hold at the loop rate."""

    ad: np.ndarray
    bd: np.ndarray
    rate_hz: float

    def __init__(self, a: np.ndarray, b: np.ndarray, rate_hz: float) -> None:
        n = a.shape[0]
        block = np.zeros((n + 1, n + 1))
        block[:n, :n] = a
        block[:n, n:] = np.reshape(b, (n, 1))
        exact = expm(block / rate_hz)
        object.__setattr__(self, 'ad', exact[:n, :n])
        object.__setattr__(self, 'bd', exact[:n, n])
        object.__setattr__(self, 'rate_hz', rate_hz)


def step_path(model: SampledModel, gain: Sequence[float] | np.ndarray, x_from: float,
              x_to: float, v_max: float) -> np.ndarray:
    """Return the states (steps x 4) of the step from rest at ``x_from`` to ``x_to``."""
    ad, bd = model.ad, model.bd
    k_row = tuple(float(entry) for entry in gain)
    steps = int(HORIZON_S * model.rate_hz)
    state = np.array([x_from, 0.0, 0.0, 0.0])
    pending = 0.0        # the command computed last cycle, applied this one (one-sample delay)
    path = np.empty((steps, 4))
    with np.errstate(over='ignore', invalid='ignore'):
        for k in range(steps):
            command = control_voltage(k_row, state.tolist(), x_to, v_max).voltage
            state = ad @ state + bd * pending
            pending = command
            path[k] = state
    return path


def set_point_problem(model: SampledModel, gain: Sequence[float] | np.ndarray, x_from: float,
                      x_to: float, v_max: float, x_limit: float, theta_limit: float) -> str | None:
    """
    Return why the step to ``x_to`` would leave the safe travel or tilt, None if it is safe.

    Safe: the predicted |x| stays below (1 - TRAVEL_MARGIN) x_limit and the predicted |theta|
    below (1 - TRAVEL_MARGIN) theta_limit (a large step saturates and tilts the rod far).
    """
    path = step_path(model, gain, x_from, x_to, v_max)
    keep = f'{1 - TRAVEL_MARGIN:.0%}'
    why = ('the rest is kept for pushes and what the linear prediction leaves out; step '
           'there in smaller steps')
    if not np.all(np.isfinite(path)) or np.max(np.abs(path[:, 0])) > DIVERGED * x_limit:
        return (f'x_ref {x_to} m: with the gain in force and the saturation to {v_max} V the '
                f'loop does not settle on it from {x_from} m; step there in smaller steps')
    peak_x = float(np.max(np.abs(path[:, 0])))
    peak_theta = float(np.max(np.abs(path[:, 2])))
    if peak_x >= (1.0 - TRAVEL_MARGIN) * x_limit:
        return (f'x_ref {x_to} m: on the way from {x_from} m the cart would reach |x| = '
                f'{peak_x:.3f} m (its undershoot and overshoot with the gain in force), beyond '
                f'{keep} of x_limit {x_limit} m ({why})')
    if peak_theta >= (1.0 - TRAVEL_MARGIN) * theta_limit:
        return (f'x_ref {x_to} m: on the way from {x_from} m the rod would tilt to '
                f'{peak_theta:.3f} rad with the gain in force, beyond {keep} of theta_limit '
                f'{theta_limit} rad ({why})')
    return None
