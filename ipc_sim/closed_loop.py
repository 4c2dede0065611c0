"""
Closed-loop runs of the nonlinear pybullet robot under a sampled state-feedback gain, no ROS.

The loop is the one the nodes run in lockstep with their shipped parameters, and its decision
is the controller's own code: every control period the state is sampled and
``ipc_lmi.loop_law.cycle`` (the law, the saturation to ``v_max`` and the theta/x fault latch
that the controller node runs; ``ipc_sim`` may not import ``ipc_control``, so it lives in the
base) gives the voltage. The plant's side is modelled here, as ``ipc_sim.plant.core`` does it:
the command is clipped to the supply and held (zero-order hold) while the physics advances one
period, the motor force ``F = alpha V - beta xdot`` being recomputed at every physics step.
With ``delay_samples = 0`` the command from the state at t_k acts over [t_k, t_k+1], which is
what the lockstep plant does with the controller's answer to that state (the plant holds its
initial state until the first answer); ``test/test_one_loop.py`` checks that the nodes in
lockstep and this loop command the same voltages. Used by the reproduction report, the spec
check and the study's figures to judge designs on the nonlinear plant.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from ipc_lmi.loop_law import cycle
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

    def run(self, gain: Sequence[float] | np.ndarray,
            initial_state: Sequence[float] | np.ndarray, duration: float,
            x_ref: float = 0.0) -> Trajectory:
        """Simulate ``duration`` seconds from ``initial_state`` with ``V = K (x - x_ref)``."""
        k = tuple(float(entry) for entry in np.asarray(gain, dtype=float).reshape(4))
        loop = self.settings
        n = int(round(duration * loop.control_rate_hz)) + 1
        states = np.empty((n, 4))
        voltage = np.empty(n)
        self._robot.reset(initial_state)
        fell = faulted = False
        pending = [0.0] * loop.delay_samples  # commands computed, not yet applied
        for i in range(n):
            state = self._robot.state()
            states[i] = state
            # The controller's cycle, as floats like the ones it reads from joint_states.
            decision = cycle(k, state.tolist(), x_ref, loop.v_max, loop.theta_limit,
                             loop.x_limit, faulted)
            faulted, command = decision.latched, decision.voltage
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

    def largest_recoverable_tilt(self, gain: Sequence[float] | np.ndarray,
                                 duration: float = 10.0, upper: float = 1.4,
                                 tolerance: float = 1e-3) -> float:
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
