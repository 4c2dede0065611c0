"""
Safety of the control loop: state validation, latched faults and re-arming. No ROS in here.

A state is used only if both joints are present with finite position and velocity, every
component is inside :class:`StateBounds` and it is consistent with the previous state under the
robot's largest possible accelerations (:func:`derive_state_bounds`); anything else is dropped
and counted, and a dropped state is never used. The :class:`SafetyMonitor` latches a fault,
after which the loop commands 0 V, when the pendulum is beyond ``theta_limit``, the cart
beyond ``x_limit``, or the state is stale on a loop clock that is the plant's own; the fault
stays until ``rearm`` finds a fresh state inside the limits. A state older than
``stale_timeout`` gives 0 V for the cycle without latching; it latches only when older than
``stale_latch_timeout`` on the plant's own clock (the node's watchdog latches on the wall clock
when states stay away).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math
import threading
from typing import Sequence

from ipc_lmi.bounded_log import clip, shape_of
from ipc_lmi.contract import CART_JOINT, PENDULUM_JOINT
from ipc_lmi.errors import ConfigError
# The limit latch (theta_limit, x_limit) is the one the offline simulator runs too.
from ipc_lmi.loop_law import FAULT_THETA, FAULT_X, gate, limit_violation  # noqa: F401
from ipc_lmi.physical import PhysicalParams

# Fault kinds, as reported in logs and diagnostics (FAULT_THETA and FAULT_X: ipc_lmi.loop_law).
FAULT_STALE = 'stale_state'
FAULT_WATCHDOG = 'watchdog'

State = tuple[float, float, float, float]


@dataclass(frozen=True)
class SafetyLimits:
    """
    Limits beyond which the loop stops commanding: angle (rad), travel (m), state age (s).

    A state older than ``stale_timeout`` gives 0 V for the cycle; one older than
    ``stale_latch_timeout`` (default: the same) latches, where staleness latches at all.
    """

    theta_limit: float
    x_limit: float
    stale_timeout: float
    stale_latch_timeout: float | None = None

    def __post_init__(self) -> None:
        if self.stale_latch_timeout is None:
            object.__setattr__(self, 'stale_latch_timeout', self.stale_timeout)
        for name in ('theta_limit', 'x_limit', 'stale_timeout', 'stale_latch_timeout'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f'safety limit {name} must be finite and > 0, got {value!r}')
        if self.latch_timeout < self.stale_timeout:
            raise ConfigError(f'stale_latch_timeout {self.stale_latch_timeout} s must be >= '
                              f'stale_timeout {self.stale_timeout} s')

    @property
    def latch_timeout(self) -> float:
        """Return ``stale_latch_timeout``, which ``__post_init__`` always sets (s)."""
        if self.stale_latch_timeout is None:
            raise ConfigError('stale_latch_timeout is not set')  # __post_init__ sets it
        return self.stale_latch_timeout


def x_ref_violation(x_ref: object, x_limit: float) -> str | None:
    """
    Return why ``x_ref`` is not a usable set-point, None if it is: the one check of x_ref.

    A set-point must be a finite double strictly inside the travel limit (at the limit itself
    the loop would fault as it arrives).
    """
    if isinstance(x_ref, bool) or not isinstance(x_ref, float) or not math.isfinite(x_ref):
        return f'x_ref must be a finite double (m), got {x_ref!r}'
    if abs(x_ref) >= x_limit:
        return f'x_ref {x_ref} m must lie strictly inside x_limit {x_limit} m (|x_ref| < x_limit)'
    return None


@dataclass(frozen=True)
class Fault:
    """A latched fault: its kind, a sentence for the log, and when it happened (loop clock, s)."""

    kind: str
    message: str
    time: float


# The plausibility bounds assume at most this supply voltage and this push (N, at the rod's
# centre of mass, the plant's disturbance): a 30 N push already topples the robot (issue 10).
DEFAULT_SUPPLY_VOLTAGE = 12.0
DEFAULT_MAX_PUSH = 30.0
# Every derived bound is multiplied by this: the derivation is a worst case on the rigid-body
# model, the factor covers what it leaves out (integration error, contact at the stops).
BOUND_SAFETY_FACTOR = 2.0
# Absolute allowance on every consistency test (float rounding of stamps and states).
CONSISTENCY_SLACK = 1.0e-6
# A state stamped more than this many plant periods after the last good one is not used on its
# own: the dynamics bound (a h^2 / 4) grows with the interval h and soon no longer tells a
# forged jump from the robot's motion; the next state, at most this far after it, confirms it.
CONFIRM_AFTER_PERIODS = 2
# A stamp within this of a whole number of plant periods is on the grid (the plant stamps
# integer nanoseconds of its physics steps; sec + nanosec as a float loses far less).
GRID_TOLERANCE_S = 1.0e-6


@dataclass(frozen=True)
class StateBounds:
    """
    What a state of this robot can be: |x_i| <= ``value[i]`` and |d x_i / dt| <= ``rate[i]``.

    Order ``[x, xdot, theta, thetadot]``; ``rate`` of a position is the velocity bound and of
    a velocity the acceleration bound.
    """

    value: tuple[float, float, float, float]
    rate: tuple[float, float, float, float]

    def violation(self, state: State) -> str | None:
        """Return why ``state`` is outside the value bounds, None if it is inside."""
        for name, entry, bound in zip(STATE_LABELS, state, self.value):
            if abs(entry) > bound:
                return f'{name} = {entry:.4g} beyond the plausible {bound:.4g}'
        return None

    def inconsistency(self, previous: State, state: State, step: float) -> str | None:
        """
        Return why ``state`` cannot follow ``previous`` after ``step`` s, None if it can.

        A velocity changes by at most its acceleration bound times the step; a position must
        match the trapezoid of the two velocities to within ``a h^2 / 4`` (the trapezoid
        rule's error for a derivative whose own rate is bounded by ``a``).
        """
        for index in (1, 3):
            change = abs(state[index] - previous[index])
            allowed = self.rate[index] * step + CONSISTENCY_SLACK
            if change > allowed:
                return (f'{STATE_LABELS[index]} changed by {change:.4g} in {step * 1e3:.1f} ms, '
                        f'more than the plausible {allowed:.4g}')
        for index in (0, 2):
            predicted = previous[index] + 0.5 * step * (previous[index + 1] + state[index + 1])
            error = abs(state[index] - predicted)
            allowed = self.rate[index + 1] * step * step / 4.0 + CONSISTENCY_SLACK
            if error > allowed:
                return (f'{STATE_LABELS[index]} = {state[index]:.4g} is {error:.4g} away from '
                        f'what its velocity gives in {step * 1e3:.1f} ms (plausible '
                        f'{allowed:.4g})')
        return None


STATE_LABELS = ('x', 'xdot', 'theta', 'thetadot')


def derive_state_bounds(params: PhysicalParams, supply_voltage: float = DEFAULT_SUPPLY_VOLTAGE,
                        max_push: float = DEFAULT_MAX_PUSH, x_bound: float = 100.0) -> StateBounds:
    """
    Return the state bounds of the robot ``params`` (derivation in docs/reliability.md).

    Largest force on the cart ``F = alpha V_s + P``; speed at most the terminal speed
    ``F / beta`` where the back-EMF balances it; the rod's rate at most its free fall from
    upright to inverted, ``sqrt(3 g / l)``, plus what a cart speed change of twice that speed
    gives it, ``3 dv / (4 l)``; the cart's acceleration at most all forces (drive, push,
    back-EMF at top speed, the rod's centripetal pull ``m l w^2``) on the cart alone; the rod's
    at most gravity, the push and that cart acceleration through the pivot, over ``J``. Each
    bound times ``BOUND_SAFETY_FACTOR``. ``x_bound`` is the travel beyond which no state is
    plausible (the largest ``x_limit``).
    """
    m, big_m, half = params.rod_mass, params.cart_mass, params.rod_half_length
    g, beta = params.gravity, params.motor_beta
    force = params.motor_alpha * supply_voltage + max_push
    speed = force / beta
    spin = math.sqrt(3.0 * g / half) + 3.0 * (2.0 * speed) / (4.0 * half)
    cart_acc = (force + beta * speed + m * half * spin ** 2) / big_m
    rod_acc = (m * g * half + max_push * half + m * half * cart_acc) / (
        params.rod_inertia_about_pivot)
    k = BOUND_SAFETY_FACTOR
    return StateBounds(value=(x_bound, k * speed, math.pi, k * spin),
                       rate=(k * speed, k * cart_acc, k * spin, k * rod_acc))


@dataclass
class DropCounters:
    """State messages the parser dropped, by cause (names as in ipc_lmi.contract)."""

    malformed: int = 0        # a joint missing, array lengths wrong
    duplicate_joint: int = 0  # a joint name listed more than once
    non_finite: int = 0
    implausible: int = 0      # outside the bounds or inconsistent with the last good state
    out_of_order: int = 0     # a stamp not after the last good one (duplicate, reordered)
    off_grid: int = 0         # a stamp not a whole number of plant periods after it, or < 0
    far_ahead: int = 0        # a stamp more than max_ahead after it
    unconfirmed: int = 0      # after a gap of over CONFIRM_AFTER_PERIODS, not yet confirmed

    @property
    def total(self) -> int:
        """Return the number of dropped messages."""
        return sum(self.as_dict().values())

    def as_dict(self) -> dict[str, int]:
        """Return cause -> count."""
        return {item.name: getattr(self, item.name) for item in fields(self)}


Verdict = tuple[str, str]  # (cause, reason) of a dropped state


class JointStateParser:
    """
    Turn the name, position and velocity arrays of a joint state into ``[x, xdot, th, thdot]``.

    ``parse`` returns None for a message it cannot use and counts why (``drops``), with the
    reason of the last drop in ``last_drop_reason``. Each of the two joints must be named
    exactly once. With ``bounds`` a state must be inside the value bounds; with a stamp it must
    also come as the plant makes states: stamped after the last good (used) state, by a whole
    number of plant periods (``period``, when given), at most ``max_ahead`` s after it, and
    consistent with it under the robot's accelerations. A state more than
    ``CONFIRM_AFTER_PERIODS`` periods after the last good one is used only when the next state
    confirms it. A well-formed state that failed only the dynamics is kept as the candidate:
    the next state consistent with it is used (after a plant ``reset`` the first state is
    dropped, the next one used). The reference is never moved by a state stamped before it,
    off the grid or far ahead; only :meth:`forget` (a new binding of the publisher, after the
    watchdog) lets the time start afresh, e.g. for a restarted plant.
    """

    def __init__(self, bounds: StateBounds | None = None, period: float | None = None,
                 max_ahead: float = math.inf) -> None:
        self.drops = DropCounters()
        self.last_drop_reason = ''
        self.last_drop_cause = ''
        self.bounds = bounds
        self.period = period
        self.max_ahead = max_ahead
        self._names: list[str] = []
        self._indices: tuple[int, int] | str = ''
        self._good: tuple[State, float] | None = None
        self._candidate: tuple[State, float] | None = None
        self.restarts = 0  # times the reference was forgotten after a state was used

    def forget(self) -> None:
        """Drop the reference: the next state is checked against the value bounds only."""
        if self._good is not None:
            self.restarts += 1
        self._good = self._candidate = None

    def _drop(self, reason: str, counter: str = 'malformed') -> None:
        setattr(self.drops, counter, getattr(self.drops, counter) + 1)
        self.last_drop_reason = clip(reason)
        self.last_drop_cause = counter

    def _on_grid(self, step: float) -> bool:
        period = self.period
        if period is None:
            return True
        periods = round(step / period)
        return periods >= 1 and abs(step - periods * period) <= GRID_TOLERANCE_S

    def _stamp_problem(self, stamp: float, good: tuple[State, float]) -> Verdict | None:
        step = stamp - good[1]
        if step <= 0.0:
            return 'out_of_order', (f'stamp {stamp:.6f} s not after the last good '
                                    f'{good[1]:.6f} s (duplicate, reordered or forged)')
        if step > self.max_ahead:
            return 'far_ahead', (f'stamp {stamp:.6g} s is {step:.3g} s after the last good '
                                 f'state, more than {self.max_ahead:g} s')
        if not self._on_grid(step):
            return 'off_grid', (f'stamp {stamp:.6f} s is {step * 1e3:.3f} ms after the last good '
                                f'state, not a whole number of plant periods')
        return None

    def _follows(self, reference: tuple[State, float], state: State,
                 stamp: float) -> Verdict | None:
        """Return why ``state`` cannot be used right after ``reference``, None if it can."""
        step = stamp - reference[1]
        if self.period is not None and step > (
                CONFIRM_AFTER_PERIODS * self.period + GRID_TOLERANCE_S):
            return 'unconfirmed', (f'{step * 1e3:.1f} ms after the last good state: used only '
                                   'once the next state confirms it')
        assert self.bounds is not None
        found = self.bounds.inconsistency(reference[0], state, step)
        if found is not None:
            return 'implausible', f'implausible state {_short(state)}: {found}'
        return None

    def _implausible(self, state: State, stamp: float | None) -> Verdict | None:
        """Return (cause, reason) if the state is not usable; move the reference if it is."""
        bounds = self.bounds
        if bounds is not None:
            found = bounds.violation(state)
            if found is not None:
                return 'implausible', f'implausible state {_short(state)}: {found}'
        if stamp is None:
            return None  # unstamped (offline probes): only the value bounds can be checked
        if stamp < 0.0 or not math.isfinite(stamp):
            return 'off_grid', f'stamp {stamp:.6g} s: a plant stamps its time from 0'
        good = self._good
        if good is None:
            self._good = (state, stamp)
            return None
        problem = self._stamp_problem(stamp, good)
        if problem is not None:
            return problem
        problem = None if bounds is None else self._follows(good, state, stamp)
        candidate = self._candidate
        if problem is not None and candidate is not None and stamp > candidate[1] and (
                self._on_grid(stamp - candidate[1])):
            if self._follows(candidate, state, stamp) is None:
                problem = None  # confirms the candidate: the robot really is there now
        if problem is not None:
            self._candidate = (state, stamp)
            return problem
        self._good, self._candidate = (state, stamp), None
        return None

    def _lookup(self, names: Sequence[str]) -> tuple[int, int] | str:
        """Return the indices of the two joints, or why the names cannot be used."""
        if names == self._names:
            return self._indices
        listed = list(names)
        found: tuple[int, int] | str
        if len(set(listed)) != len(listed):
            found = (f'joint names: {len(listed)} names with duplicates '
                     f'(each joint must be named once)')
        elif CART_JOINT not in listed or PENDULUM_JOINT not in listed:
            found = f'joint names lack {CART_JOINT} or {PENDULUM_JOINT} ({shape_of(listed)})'
        else:
            found = (listed.index(CART_JOINT), listed.index(PENDULUM_JOINT))
        self._names, self._indices = listed, found
        return found

    def refuse(self, reason: str) -> None:
        """Count a message that is not a JointState at all (undecodable bytes) as malformed."""
        self._drop(reason)

    def parse(self, names: Sequence[str], position: Sequence[float],
              velocity: Sequence[float], stamp: float | None = None) -> State | None:
        """Return the state, or None (counted by cause) if it is not usable."""
        indices = self._lookup(names)
        if isinstance(indices, str):
            self._drop(indices, 'duplicate_joint' if 'duplicates' in indices else 'malformed')
            return None
        if len(position) != len(names) or len(velocity) != len(names):
            self._drop(f'{len(names)} names but {len(position)} positions and '
                       f'{len(velocity)} velocities')
            return None
        cart, pendulum = indices
        state = (float(position[cart]), float(velocity[cart]),
                 float(position[pendulum]), float(velocity[pendulum]))
        if not all(math.isfinite(value) for value in state):
            self._drop(f'non-finite state {_short(state)}', 'non_finite')
            return None
        found = self._implausible(state, stamp)
        if found is not None:
            self._drop(found[1], found[0])
            return None
        return state


def _short(state: State) -> str:
    """Format a state for a log line: 4 significant digits (1e300 stays short)."""
    return '[' + ', '.join(f'{value:.4g}' for value in state) + ']'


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
        return limit_violation(state, self.limits.theta_limit, self.limits.x_limit)

    def _stale_message(self, state_age: float) -> str:
        return (f'stale state: last joint_states {state_age * 1e3:.0f} ms ago, limit '
                f'{self.limits.latch_timeout * 1e3:.0f} ms')

    def check(self, state: State, state_age: float, now: float) -> bool:
        """
        Return True if the loop may command from ``state``; False means 0 V this cycle.

        The limit latch is ``ipc_lmi.loop_law.gate`` (the offline simulator's too); the
        staleness rules come after it and never act on a state of age 0 (lockstep).
        """
        limits = self.limits
        passed = gate(state, limits.theta_limit, limits.x_limit, self._fault is not None)
        found = passed.fault
        if passed.commands and state_age <= limits.stale_timeout:
            return True
        if not passed.commands and found is None:
            return False  # latched before this cycle
        if found is None:
            if not self.latch_stale or state_age <= limits.latch_timeout:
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
            # Fresh enough to re-arm: the latch's limit, not the 0 V one (a busy machine
            # delays a service call's view of the newest state by a few periods).
            if found is None and state_age > self.limits.latch_timeout:
                found = FAULT_STALE, self._stale_message(state_age)
            if found is not None:
                return False, f'cannot re-arm: {found[1]}; fault kept ({self._fault.message})'
            cleared = self._fault
            self._fault = None
            self._unreported = None
        return True, f're-armed; cleared fault: {cleared.message}'
