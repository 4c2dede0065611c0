"""
Safety of the control loop: state validation, latched faults and re-arming. No ROS in here.

A state is used only if both joints are present with finite position and velocity; anything
else is dropped and counted. The :class:`SafetyMonitor` latches a fault, after which the loop
commands 0 V, when the pendulum is beyond ``theta_limit``, the cart beyond ``x_limit``, or the
state is stale on a loop clock that is the plant's own; the fault stays until ``rearm`` finds a
fresh state inside the limits. A state that is only old on the wall clock gives 0 V without
latching (the node's watchdog latches when states stay away).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import threading
from typing import Sequence

from ipc_lmi.errors import ConfigError

CART_JOINT = 'cart_joint'
PENDULUM_JOINT = 'pendulum_joint'

# Fault kinds, as reported in logs and diagnostics.
FAULT_STALE = 'stale_state'
FAULT_THETA = 'theta_limit'
FAULT_X = 'x_limit'
FAULT_WATCHDOG = 'watchdog'

State = tuple[float, float, float, float]


@dataclass(frozen=True)
class SafetyLimits:
    """Limits beyond which the loop stops commanding: angle (rad), travel (m), state age (s)."""

    theta_limit: float
    x_limit: float
    stale_timeout: float

    def __post_init__(self) -> None:
        for name in ('theta_limit', 'x_limit', 'stale_timeout'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f'safety limit {name} must be finite and > 0, got {value!r}')


@dataclass(frozen=True)
class Fault:
    """A latched fault: its kind, a sentence for the log, and when it happened (loop clock, s)."""

    kind: str
    message: str
    time: float


@dataclass
class DropCounters:
    """State messages dropped, by cause."""

    malformed: int = 0
    non_finite: int = 0

    @property
    def total(self) -> int:
        """Return the number of dropped messages."""
        return self.malformed + self.non_finite


class JointStateParser:
    """
    Turn the name, position and velocity arrays of a joint state into ``[x, xdot, th, thdot]``.

    ``parse`` returns None for a message it cannot use and counts why (``drops``), with the
    reason of the last drop in ``last_drop_reason``.
    """

    def __init__(self) -> None:
        self.drops = DropCounters()
        self.last_drop_reason = ''
        self._names: Sequence[str] = ()
        self._indices = (0, 0)

    def _drop(self, reason: str, non_finite: bool = False) -> None:
        if non_finite:
            self.drops.non_finite += 1
        else:
            self.drops.malformed += 1
        self.last_drop_reason = reason

    def _lookup(self, names: Sequence[str]) -> tuple[int, int] | None:
        if names == self._names:
            return self._indices
        try:
            indices = (list(names).index(CART_JOINT), list(names).index(PENDULUM_JOINT))
        except ValueError:
            return None
        self._names, self._indices = list(names), indices
        return indices

    def parse(self, names: Sequence[str], position: Sequence[float],
              velocity: Sequence[float]) -> State | None:
        """Return the state, or None (counted) if the message is malformed or non-finite."""
        indices = self._lookup(names)
        if indices is None:
            self._drop(f'joint names {list(names)} lack {CART_JOINT} or {PENDULUM_JOINT}')
            return None
        if len(position) != len(names) or len(velocity) != len(names):
            self._drop(f'{len(names)} names but {len(position)} positions and '
                       f'{len(velocity)} velocities')
            return None
        cart, pendulum = indices
        state = (float(position[cart]), float(velocity[cart]),
                 float(position[pendulum]), float(velocity[pendulum]))
        if not all(math.isfinite(value) for value in state):
            self._drop(f'non-finite state {list(state)}', non_finite=True)
            return None
        return state


class SafetyMonitor:
    """
    Decide each cycle whether the loop may command; latch a fault until it is re-armed.

    Limits (angle, travel) always latch. A stale state (older than ``stale_timeout`` on the
    loop clock) gives 0 V for that cycle; it latches only with ``latch_stale`` (when the loop
    clock is the plant's own clock, so an old state means the plant ran on without feedback).
    On the wall clock a plant that merely stalls is not a fault: the cycle holds off (0 V,
    counted) and resumes with the next state, while a dead plant is latched by the watchdog
    (``trip``). ``note_stamp_gap`` counts jumps of the plant's time between received states.

    ``check`` runs in the loop; ``trip`` and ``rearm`` may run in other callbacks or threads,
    so the latch is guarded by a lock (held for a few comparisons only).
    """

    def __init__(self, limits: SafetyLimits, latch_stale: bool = True) -> None:
        self.limits = limits
        self.latch_stale = latch_stale
        self._lock = threading.Lock()
        self._fault: Fault | None = None
        self._unreported: Fault | None = None
        self.faults_total = 0
        self.stale_holds = 0
        self.stamp_gaps = 0
        self.largest_stamp_gap = 0.0

    @property
    def fault(self) -> Fault | None:
        """Return the latched fault, None while armed."""
        return self._fault

    def _latch(self, kind: str, message: str, now: float) -> None:
        with self._lock:
            if self._fault is None:
                self._fault = Fault(kind, message, now)
                self._unreported = self._fault
                self.faults_total += 1

    def limit_violation(self, state: State) -> tuple[str, str] | None:
        """Return (kind, message) of the first limit the state breaks, None if it is inside."""
        limits = self.limits
        if abs(state[2]) > limits.theta_limit:
            return FAULT_THETA, (f'pendulum angle {state[2]:+.3f} rad beyond theta_limit '
                                 f'{limits.theta_limit:.3f} rad')
        if abs(state[0]) > limits.x_limit:
            return FAULT_X, (f'cart position {state[0]:+.3f} m beyond x_limit '
                             f'{limits.x_limit:.3f} m')
        return None

    def _stale_message(self, state_age: float) -> str:
        return (f'stale state: last joint_states {state_age * 1e3:.0f} ms ago, limit '
                f'{self.limits.stale_timeout * 1e3:.0f} ms')

    def check(self, state: State, state_age: float, now: float) -> bool:
        """Return True if the loop may command from ``state``; False means 0 V this cycle."""
        if self._fault is not None:
            return False
        found = self.limit_violation(state)
        if found is None and state_age <= self.limits.stale_timeout:
            return True
        if found is None:
            if not self.latch_stale:
                self.stale_holds += 1
                return False
            found = FAULT_STALE, self._stale_message(state_age)
        self._latch(found[0], found[1], now)
        return False

    def note_stamp_gap(self, gap: float) -> bool:
        """
        Count a jump of the plant's time between two received states; True if over the limit.

        Not latched: a real-time plant that stalled on a loaded machine catches up in a burst
        whose intermediate states the loop never sees. The plant's own command timeout covers
        that stretch; the count and the largest gap go to the diagnostics.
        """
        if gap <= self.limits.stale_timeout:
            return False
        self.stamp_gaps += 1
        self.largest_stamp_gap = max(self.largest_stamp_gap, gap)
        return True

    def trip(self, kind: str, message: str, now: float) -> bool:
        """Latch a fault found outside the loop (e.g. a watchdog); True if it is a new one."""
        was_armed = self._fault is None
        self._latch(kind, message, now)
        return was_armed

    def take_new_fault(self) -> Fault | None:
        """Return a fault latched since the last call (to log it once), else None."""
        with self._lock:
            fault, self._unreported = self._unreported, None
        return fault

    def rearm(self, state: State | None, state_age: float) -> tuple[bool, str]:
        """Clear the latched fault if a fresh state is inside the limits; say what happened."""
        with self._lock:
            if self._fault is None:
                return True, 'not faulted; nothing to re-arm'
            if state is None:
                return False, f'no valid state received yet; fault kept ({self._fault.message})'
            found = self.limit_violation(state)
            if found is None and state_age > self.limits.stale_timeout:
                found = FAULT_STALE, self._stale_message(state_age)
            if found is not None:
                return False, f'cannot re-arm: {found[1]}; fault kept ({self._fault.message})'
            cleared = self._fault
            self._fault = None
            self._unreported = None
        return True, f're-armed; cleared fault: {cleared.message}'
