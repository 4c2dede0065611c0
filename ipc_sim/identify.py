"""
Identify the simulated robot: linearise pybullet's dynamics numerically, fit the open-loop pole.

``identify_linear_model`` takes central finite differences of the SIMULATED state derivative
(pybullet plus the motor model, one physics step from a state set with ``reset``) about upright,
column by column, so it checks the URDF, the inertias, the joint set-up and the motor together,
independently of ``ipc_control.design.model.linearise``. pybullet integrates semi-implicitly
(velocities first, then positions with the new velocities), so one step of ``dt`` gives the
accelerations exactly and the position rows with an error of ``dt`` times an acceleration; a fine
step (100 kHz by default) keeps that error below 0.01%.


``open_loop_growth_rate`` lets the robot fall from a small tilt at zero volts at the plant's
physics rate and fits ``log|theta|`` against time: the slope is the unstable pole.
"""
from __future__ import annotations

from dataclasses import dataclass

from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import PhysicalParams
from ipc_sim.motor import Motor
from ipc_sim.robot import Robot
import numpy as np

IDENTIFY_RATE_HZ = 1.0e5      # physics rate of the finite-difference step
STATE_STEP = 1.0e-4           # perturbation of each state entry (m, m/s, rad, rad/s)
VOLTAGE_STEP = 1.0e-2         # perturbation of the voltage (V)
UPRIGHT = np.zeros(len(STATE_NAMES))

GROWTH_TILT = 1.0e-3          # rad, initial tilt of the open-loop fall
GROWTH_SETTLE = 0.5           # s, let the stable modes die out before fitting
GROWTH_MAX_TILT = 0.1         # rad, fit only while the fall is still nearly linear
GROWTH_MAX_DURATION = 5.0     # s, give up if the pendulum has not fallen by then
GROWTH_MIN_SAMPLES = 20


@dataclass(frozen=True)
class LinearModel:
    """``xdot = A x + B V`` identified about a state."""

    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class GrowthFit:
    """Open-loop fall: fitted growth rate of ``|theta|`` (1/s) and how many samples fit it."""

    rate: float
    samples: int


def simulated_derivative(robot: Robot, motor: Motor, state: np.ndarray,
                         voltage: float) -> np.ndarray:
    """Return ``(state after one physics step - state) / dt`` from ``state`` at ``voltage``."""
    robot.reset(state)
    robot.step(motor.force(voltage, float(state[1])))
    return (robot.state() - state) / robot.time_step


def identify_linear_model(params: PhysicalParams, physics_rate_hz: float = IDENTIFY_RATE_HZ,
                          about: np.ndarray = UPRIGHT, state_step: float = STATE_STEP,
                          voltage_step: float = VOLTAGE_STEP) -> LinearModel:
    """Linearise the pybullet robot with its motor by central differences about ``about``."""
    if state_step <= 0.0 or voltage_step <= 0.0:
        raise ConfigError('finite-difference steps must be > 0')
    motor = Motor.from_params(params)
    size = len(STATE_NAMES)
    a = np.zeros((size, size))
    b = np.zeros((size, 1))
    with Robot(params, physics_rate_hz) as robot:
        for column in range(size):
            delta = np.zeros(size)
            delta[column] = state_step
            plus = simulated_derivative(robot, motor, about + delta, 0.0)
            minus = simulated_derivative(robot, motor, about - delta, 0.0)
            a[:, column] = (plus - minus) / (2.0 * state_step)
        plus = simulated_derivative(robot, motor, about, voltage_step)
        minus = simulated_derivative(robot, motor, about, -voltage_step)
        b[:, 0] = (plus - minus) / (2.0 * voltage_step)
    return LinearModel(a, b)


def relative_errors(identified: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Return ``|identified - reference| / |reference|`` per entry; NaN where reference is 0."""
    identified = np.asarray(identified, dtype=float)
    reference = np.asarray(reference, dtype=float)
    errors = np.full(reference.shape, np.nan)
    nonzero = reference != 0.0
    errors[nonzero] = np.abs(identified[nonzero] - reference[nonzero]) / np.abs(
        reference[nonzero])
    return errors


def unstable_pole(a: np.ndarray) -> float:
    """Return the largest real part of the eigenvalues of ``a`` (1/s)."""
    return float(np.max(np.linalg.eigvals(a).real))


def open_loop_fall(params: PhysicalParams, physics_rate_hz: float = 1000.0,
                   tilt: float = GROWTH_TILT,
                   duration: float = GROWTH_MAX_DURATION) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a fall at 0 V from ``theta = tilt``; return times (s) and theta (rad)."""
    motor = Motor.from_params(params)
    times, thetas = [0.0], [tilt]
    with Robot(params, physics_rate_hz) as robot:
        robot.reset([0.0, 0.0, tilt, 0.0])
        steps = int(round(duration * physics_rate_hz))
        for step in range(1, steps + 1):
            robot.step(motor.force(0.0, robot.cart_velocity()))
            theta = robot.state()[2]
            times.append(step * robot.time_step)
            thetas.append(theta)
            if abs(theta) > GROWTH_MAX_TILT:
                break
    return np.array(times), np.array(thetas)


def fit_growth_rate(times: np.ndarray, thetas: np.ndarray, settle: float = GROWTH_SETTLE,
                    max_tilt: float = GROWTH_MAX_TILT) -> GrowthFit:
    """Fit ``log|theta| = rate t + c`` over ``t >= settle`` while ``0 < |theta| <= max_tilt``."""
    magnitude = np.abs(thetas)
    window = (times >= settle) & (magnitude > 0.0) & (magnitude <= max_tilt)
    samples = int(window.sum())
    if samples < GROWTH_MIN_SAMPLES:
        raise ConfigError(f'only {samples} samples to fit the growth rate; '
                          f'the pendulum did not fall as an unstable plant should')
    rate = float(np.polyfit(times[window], np.log(magnitude[window]), 1)[0])
    return GrowthFit(rate, samples)


def open_loop_growth_rate(params: PhysicalParams, physics_rate_hz: float = 1000.0) -> GrowthFit:
    """Return the growth rate of an open-loop fall of the simulated robot."""
    return fit_growth_rate(*open_loop_fall(params, physics_rate_hz))
