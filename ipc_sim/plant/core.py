"""
The plant's simulation loop without ROS: commands in, one publish period of physics, state out.

``PlantCore`` advances the robot one publish period at a time (``steps_per_publish`` physics
steps, checked to be a whole number) and applies, per physics step, the motor force of the
command held over the period (zero-order hold) with the cart's current speed. It owns the
rules every mode shares:

- hold: with ``wait_for_command`` the robot stays at its initial state (sim time still runs)
  until the first good command; ``reset`` puts it back there and holds again.
- bad commands: a non-finite voltage is dropped and counted, and the last good command stays
  in force (the command timeout still runs from that last good one); a voltage beyond the
  supply is clipped to it and counted.
- command timeout: when the last good command is older than ``command_timeout`` (sim time) at
  the start of a period, 0 V is applied until a command comes; each lapse is counted once.
- disturbance: a horizontal force at the rod's centre of mass for ``disturbance_duration``.
- travel limit and fallen rod: the URDF's stops hold the cart at +-travel_limit and the rod at
  +-90 degrees; reaching them is detected here, counted once per event and kept as a flag.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import enum
import math
from typing import Any, Sequence

from ipc_lmi.errors import ConfigError
from ipc_sim.motor import Motor
from ipc_sim.robot import Robot
from ipc_sim.robot_description import ROD_STOP_ANGLE
import numpy as np

RATE_RATIO_TOLERANCE = 1e-9   # relative: how close physics / publish rate must be to a whole
LIMIT_TOLERANCE = 1e-3        # m, the cart counts as at its stop this close to it
FALLEN_TOLERANCE = 1e-2       # rad, the rod counts as fallen this close to its stop
FALLEN_ANGLE = ROD_STOP_ANGLE - FALLEN_TOLERANCE
TIME_EPSILON = 1e-12          # s, slack when comparing sim times


def steps_per_publish(physics_rate_hz: float, publish_rate_hz: float) -> int:
    """Return physics steps per published state; raise ConfigError unless it is a whole >= 1."""
    for name, value in (('physics_rate_hz', physics_rate_hz),
                        ('publish_rate_hz', publish_rate_hz)):
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f'{name} must be finite and > 0, got {value!r}')
    ratio = physics_rate_hz / publish_rate_hz
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > RATE_RATIO_TOLERANCE * ratio:
        raise ConfigError(
            f'the physics rate ({physics_rate_hz:g} Hz) must be a whole multiple of the '
            f'publish rate ({publish_rate_hz:g} Hz); {ratio:.6g} steps per state is not')
    return int(steps)


def validate_initial_state(state: Sequence[float], travel_limit: float) -> np.ndarray:
    """Return the state as an array; raise ConfigError unless it is 4 finite, in-range numbers."""
    values = np.asarray(state, dtype=float).reshape(-1)
    if values.shape != (4,) or not np.all(np.isfinite(values)):
        raise ConfigError(f'initial_state must be 4 finite numbers [x, xdot, theta, thetadot],'
                          f' got {list(state)!r}')
    if abs(values[0]) >= travel_limit - LIMIT_TOLERANCE:
        raise ConfigError(f'initial x {values[0]:g} m is not inside the travel limit '
                          f'+-{travel_limit:g} m')
    if abs(values[2]) >= FALLEN_ANGLE:
        raise ConfigError(f'initial theta {values[2]:g} rad is not inside the rod stops '
                          f'+-{FALLEN_ANGLE:.3g} rad')
    return values


@dataclass(frozen=True)
class PlantSettings:
    """What the loop needs besides the robot; times in sim seconds, rates in Hz."""

    publish_rate_hz: float = 200.0
    supply_voltage: float = 12.0
    command_timeout: float = 0.05
    disturbance_duration: float = 0.1
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    wait_for_command: bool = True


def check_settings(settings: PlantSettings, physics_rate_hz: float,
                   travel_limit: float) -> tuple[int, np.ndarray]:
    """Validate settings; return (steps per publish, initial state) or raise ConfigError."""
    steps = steps_per_publish(physics_rate_hz, settings.publish_rate_hz)
    initial = validate_initial_state(settings.initial_state, travel_limit)
    for name in ('supply_voltage', 'command_timeout', 'disturbance_duration'):
        value = getattr(settings, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ConfigError(f'{name} must be finite and > 0, got {value!r}')
    return steps, initial


@dataclass
class PlantCounters:
    """Event counts since start (diagnostics)."""

    physics_steps: int = 0
    periods: int = 0
    commands: int = 0
    dropped: int = 0
    clipped: int = 0
    timeouts: int = 0
    timeout_periods: int = 0
    limit_hits: int = 0
    falls: int = 0
    disturbances: int = 0
    disturbances_dropped: int = 0
    resets: int = 0
    lockstep_misses: int = 0
    deadline_misses: int = 0

    def as_dict(self) -> dict[str, int]:
        """Return the counters by name."""
        return dict(vars(self))


class CommandOutcome(enum.Enum):
    """What became of one received voltage."""

    ACCEPTED = 'accepted'
    CLIPPED = 'clipped'
    DROPPED = 'dropped'


@dataclass
class _Flags:
    holding: bool
    timed_out: bool = False
    at_limit: bool = False
    fallen: bool = False


class PlantCore:
    """The simulated plant stepped one publish period at a time."""

    def __init__(self, robot: Robot, settings: PlantSettings) -> None:
        self._robot = robot
        self._steps, self._initial = check_settings(settings, robot.physics_rate_hz,
                                                    robot.travel_limit)
        self._motor = Motor.from_params(robot.params, settings.supply_voltage)
        self.settings = settings
        self.counters = PlantCounters()
        self._step = 0
        self._voltage = 0.0
        self._command_step: int | None = None
        self._force = 0.0
        self._disturbance = 0.0
        self._disturbance_end = 0
        # The last push taken: (stamp in ns of the state it acts after, force N).
        self.last_push: tuple[int, float] | None = None
        self._flags = _Flags(holding=settings.wait_for_command)
        robot.reset(self._initial)
        self._state = robot.state()

    # -- queries ----------------------------------------------------------------------------
    @property
    def time_step(self) -> float:
        """Return the physics step (s)."""
        return self._robot.time_step

    @property
    def steps_per_publish(self) -> int:
        """Return the physics steps per publish period."""
        return self._steps

    @property
    def period(self) -> float:
        """Return the publish period in sim seconds."""
        return self._steps * self._robot.time_step

    @property
    def sim_time(self) -> float:
        """Return the simulation time (s) of the current state."""
        return self._step * self._robot.time_step

    @property
    def sim_time_ns(self) -> int:
        """Return the simulation time in integer nanoseconds (for stamps)."""
        return round(self._step * 1e9 / self._robot.physics_rate_hz)

    @property
    def state(self) -> np.ndarray:
        """Return ``[x, xdot, theta, thetadot]`` at ``sim_time`` (a copy)."""
        return self._state.copy()

    @property
    def applied_force(self) -> float:
        """Return the motor force (N) of the last physics step; 0 while holding."""
        return self._force

    @property
    def voltage(self) -> float:
        """Return the voltage held for the next period, before the timeout rule (V)."""
        return self._voltage

    @property
    def holding(self) -> bool:
        """Tell whether the robot is held at its initial state, waiting for a command."""
        return self._flags.holding

    @property
    def timed_out(self) -> bool:
        """Tell whether commands are late and 0 V is applied."""
        return self._flags.timed_out

    @property
    def at_limit(self) -> bool:
        """Tell whether the cart is at a travel stop."""
        return self._flags.at_limit

    @property
    def fallen(self) -> bool:
        """Tell whether the rod lies on a stop (fallen)."""
        return self._flags.fallen

    @property
    def disturbance_active(self) -> bool:
        """Tell whether a disturbance force acts."""
        return self._step < self._disturbance_end

    @property
    def push_force(self) -> float:
        """Return the push acting now (N, at the rod's centre of mass); 0 when none."""
        return self._disturbance if self.disturbance_active else 0.0

    @property
    def motor(self) -> Motor:
        """Return the motor model in use (with the current supply limit)."""
        return self._motor

    # -- inputs -----------------------------------------------------------------------------
    def command(self, voltage: float) -> CommandOutcome:
        """Take a received voltage: hold it from now on (clipped), or drop it if non-finite."""
        if not isinstance(voltage, (int, float)) or not math.isfinite(voltage):
            self.counters.dropped += 1
            return CommandOutcome.DROPPED
        applied, clipped = self._motor.clip(float(voltage))
        self.counters.commands += 1
        if clipped:
            self.counters.clipped += 1
        self._voltage = applied
        self._command_step = self._step
        self._flags.timed_out = False
        self._flags.holding = False
        return CommandOutcome.CLIPPED if clipped else CommandOutcome.ACCEPTED

    def disturb(self, force: float) -> bool:
        """Push the rod's centre of mass along +x with ``force`` N; False (counted) if bad."""
        if not isinstance(force, (int, float)) or not math.isfinite(force):
            self.counters.disturbances_dropped += 1
            return False
        self.counters.disturbances += 1
        self._disturbance = float(force)
        self.last_push = (self.sim_time_ns, float(force))
        self._disturbance_end = self._step + round(
            self.settings.disturbance_duration * self._robot.physics_rate_hz)
        return True

    def reset(self) -> None:
        """Put the robot back to the initial state, 0 V; hold again if wait_for_command."""
        self.counters.resets += 1
        self._robot.reset(self._initial)
        self._state = self._robot.state()
        self._voltage = 0.0
        self._command_step = None
        self._force = 0.0
        self._disturbance_end = 0
        self._flags = _Flags(holding=self.settings.wait_for_command)

    def record_lockstep_miss(self) -> None:
        """Count a lockstep period that went on without a fresh command."""
        self.counters.lockstep_misses += 1

    def record_deadline_miss(self) -> None:
        """Count a real-time period that started late."""
        self.counters.deadline_misses += 1

    # -- settings changes -------------------------------------------------------------------
    def update(self, **changes: Any) -> None:
        """
        Change settings (PlantSettings field names); raise ConfigError and keep all if bad.

        A new publish rate must divide the physics rate; a new initial state is used at the
        next reset, and at once while holding; ``wait_for_command = False`` ends a hold.
        """
        settings = replace(self.settings, **changes)
        self._steps, self._initial = check_settings(settings, self._robot.physics_rate_hz,
                                                    self._robot.travel_limit)
        self.settings = settings
        self._motor = Motor.from_params(self._robot.params, settings.supply_voltage)
        self._voltage = self._motor.clip(self._voltage).voltage
        if self._flags.holding:
            if settings.wait_for_command:
                self._robot.reset(self._initial)
                self._state = self._robot.state()
            else:
                self._flags.holding = False

    # -- stepping ---------------------------------------------------------------------------
    def advance(self) -> np.ndarray:
        """Advance one publish period (hold, or physics with the held command); return state."""
        steps = self._steps
        self.counters.periods += 1
        if self._flags.holding:
            self._step += steps
            self._force = 0.0
            return self.state
        voltage = self._period_voltage()
        robot, motor = self._robot, self._motor
        step, end, push = self._step, self._disturbance_end, self._disturbance
        force = 0.0
        for _ in range(steps):
            force = motor.force(voltage, robot.cart_velocity())
            robot.step(force, push if step < end else 0.0)
            step += 1
        self._step = step
        self._force = force
        self.counters.physics_steps += steps
        self._state = robot.state()
        if robot.gui:
            robot.sync_wheels(self._state[0], self._state[1])
        self._check_stops()
        return self.state

    def _period_voltage(self) -> float:
        if self._command_step is None:
            return 0.0
        age = (self._step - self._command_step) * self._robot.time_step
        if age > self.settings.command_timeout + TIME_EPSILON:
            if not self._flags.timed_out:
                self._flags.timed_out = True
                self.counters.timeouts += 1
            self.counters.timeout_periods += 1
            return 0.0
        return self._voltage

    def _check_stops(self) -> None:
        x, theta = self._state[0], self._state[2]
        at_limit = abs(x) >= self._robot.travel_limit - LIMIT_TOLERANCE
        if at_limit and not self._flags.at_limit:
            self.counters.limit_hits += 1
        fallen = abs(theta) >= FALLEN_ANGLE
        if fallen and not self._flags.fallen:
            self.counters.falls += 1
        self._flags.at_limit, self._flags.fallen = at_limit, fallen
