"""
Closed-loop runs of the nonlinear pybullet robot under a sampled state-feedback gain, no ROS.

The loop is the one the nodes run in lockstep with their shipped parameters: every control
period the state is sampled, the voltage ``V = K (x - x_ref)`` is saturated to the controller's
``v_max`` and then to the supply, and held (zero-order hold) while the physics advances one
period, the motor force ``F = alpha V - beta xdot`` being recomputed at every physics step. Like
the controller, a tilt beyond ``theta_limit`` or a cart beyond ``x_limit`` latches 0 V. Used by
the reproduction report to compare designs on the nonlinear plant.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from ipc_lmi.physical import PhysicalParams
from ipc_sim.motor import Motor
from ipc_sim.plant.core import FALLEN_ANGLE, LIMIT_TOLERANCE, steps_per_publish
from ipc_sim.robot import Robot
import numpy as np

RECOVERED_THETA = math.radians(0.5)
RECOVERED_X = 0.02                # m


@dataclass(frozen=True)
class Trajectory:
    """Samples at the control rate: time, state ``[x, xdot, theta, thetadot]``, voltage."""

    t: np.ndarray
    states: np.ndarray
    voltage: np.ndarray
    fell: bool
    faulted: bool = False  # the controller's safety limits latched 0 V

    def recovered(self, x_ref: float = 0.0) -> bool:
        """Balanced at the end: upright within 0.5 degree and within 2 cm of ``x_ref``."""
        final = self.states[-1]
        return (not self.fell and not self.faulted and abs(final[2]) < RECOVERED_THETA
                and abs(final[0] - x_ref) < RECOVERED_X)


@dataclass(frozen=True)
class LoopSettings:
    """
    Rates and limits of the simulated loop.

    The defaults are those of the shipped config/plant.yaml and config/controller.yaml
    (``test/test_closed_loop_sim.py`` checks that they agree).
    """

    control_rate_hz: float = 200.0
    physics_rate_hz: float = 1000.0
    supply_voltage: float = 12.0
    v_max: float = 10.0
    theta_limit: float = 0.5
    x_limit: float = 1.0
    # Control periods between sampling a state and applying its command. The nodes in lockstep
    # apply a command over the period of its state (0); 1 is the loop the gain checks and the
    # sampled-loop certificates model (ZOH plus one sample of delay), the worse of the two.
    delay_samples: int = 0

    def substeps(self) -> int:
        """Physics steps per control period (ConfigError unless a whole number >= 1)."""
        return steps_per_publish(self.physics_rate_hz, self.control_rate_hz)


class ClosedLoopSimulator:
    """One pybullet robot reused across runs (building it is the slow part)."""

    def __init__(self, params: PhysicalParams, settings: LoopSettings = LoopSettings()) -> None:
        self.params = params
        self.settings = settings
        self._substeps = settings.substeps()
        self._motor = Motor.from_params(params, settings.supply_voltage)
        self._robot = Robot(params, settings.physics_rate_hz)

    def close(self) -> None:
        self._robot.close()

    def __enter__(self) -> ClosedLoopSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self, gain: Sequence[float], initial_state: Sequence[float], duration: float,
            x_ref: float = 0.0) -> Trajectory:
        """Simulate ``duration`` seconds from ``initial_state`` with ``V = K (x - x_ref)``."""
        k = np.asarray(gain, dtype=float).reshape(4)
        reference = np.array([x_ref, 0.0, 0.0, 0.0])
        n = int(round(duration * self.settings.control_rate_hz)) + 1
        states = np.empty((n, 4))
        voltage = np.empty(n)
        self._robot.reset(initial_state)
        fell = faulted = False
        pending = [0.0] * self.settings.delay_samples  # commands computed, not yet applied
        for i in range(n):
            state = self._robot.state()
            states[i] = state
            faulted = faulted or (abs(state[2]) > self.settings.theta_limit
                                  or abs(state[0]) > self.settings.x_limit)
            command = 0.0 if faulted else float(np.clip(
                k @ (state - reference), -self.settings.v_max, self.settings.v_max))
            if pending:
                pending.append(command)
                command = pending.pop(0)
            applied = self._motor.clip(command).voltage
            voltage[i] = applied
            # The same stops as the plant reports: rod on its rest stop, cart at the rail's end.
            if (abs(state[2]) >= FALLEN_ANGLE
                    or abs(state[0]) >= self._robot.travel_limit - LIMIT_TOLERANCE):
                fell = True
                states, voltage = states[:i + 1], voltage[:i + 1]
                break
            for _ in range(self._substeps):
                self._robot.step(self._motor.force(applied, self._robot.cart_velocity()))
        t = np.arange(len(voltage)) / self.settings.control_rate_hz
        return Trajectory(t, states, voltage, fell, faulted)

    def largest_recoverable_tilt(self, gain: Sequence[float], duration: float = 10.0,
                                 upper: float = 1.4, tolerance: float = 1e-3) -> float:
        """Bisect the largest initial tilt (rad, from rest) after which the robot recovers."""
        def recovers(tilt: float) -> bool:
            return self.run(gain, [0.0, 0.0, tilt, 0.0], duration).recovered()

        if not recovers(tolerance):
            return 0.0
        low, high = tolerance, upper
        if recovers(high):
            return high
        while high - low > tolerance:
            middle = 0.5 * (low + high)
            low, high = (middle, high) if recovers(middle) else (low, middle)
        return low
