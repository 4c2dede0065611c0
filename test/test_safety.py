"""State validation, latched faults and re-arming (pure module, no ROS)."""
from __future__ import annotations

import math

from ipc_control.loop.safety import (
    derive_state_bounds, FAULT_STALE, FAULT_THETA, FAULT_WATCHDOG, FAULT_X, JointStateParser,
    SafetyLimits, SafetyMonitor, x_ref_violation)
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import default_config_dir, load_physical_params
import pytest

LIMITS = SafetyLimits(theta_limit=0.5, x_limit=1.0, stale_timeout=0.05)
GOOD = (0.1, 0.0, 0.05, 0.0)
NAMES = ['cart_joint', 'pendulum_joint']
CART, PENDULUM = NAMES


def test_parser_reads_joints_by_name_in_any_order() -> None:
    parser = JointStateParser()
    assert parser.parse(NAMES, [0.1, 0.2], [0.3, 0.4]) == (0.1, 0.3, 0.2, 0.4)
    assert parser.parse(NAMES[::-1], [0.2, 0.1], [0.4, 0.3]) == (0.1, 0.3, 0.2, 0.4)
    assert parser.parse(['wheel', *NAMES], [9.0, 0.1, 0.2], [9.0, 0.3, 0.4]) == (
        0.1, 0.3, 0.2, 0.4)
    assert parser.drops.total == 0


@pytest.mark.parametrize('names, position, velocity, counter, reason', [
    (['cart_joint'], [0.1], [0.2], 'malformed', 'lack'),
    (NAMES, [0.1], [0.2, 0.3], 'malformed', 'positions'),
    (NAMES, [0.1, 0.2], [], 'malformed', 'velocities'),
    (NAMES, [math.nan, 0.2], [0.0, 0.0], 'non_finite', 'non-finite'),
    (NAMES, [0.0, 0.2], [0.0, math.inf], 'non_finite', 'non-finite'),
])
def test_parser_drops_and_counts_bad_messages(names, position, velocity, counter,
                                              reason) -> None:
    parser = JointStateParser()
    assert parser.parse(names, position, velocity) is None
    assert getattr(parser.drops, counter) == 1 and parser.drops.total == 1
    assert reason in parser.last_drop_reason


def test_limits_must_be_positive_and_finite() -> None:
    with pytest.raises(ConfigError, match='theta_limit'):
        SafetyLimits(theta_limit=-1.0, x_limit=1.0, stale_timeout=0.05)
    with pytest.raises(ConfigError, match='stale_timeout'):
        SafetyLimits(theta_limit=0.5, x_limit=1.0, stale_timeout=math.nan)


@pytest.mark.parametrize('state, age, kind', [
    (GOOD, 0.06, FAULT_STALE),
    ((0.0, 0.0, 0.51, 0.0), 0.0, FAULT_THETA),
    ((0.0, 0.0, -0.51, 0.0), 0.0, FAULT_THETA),
    ((1.01, 0.0, 0.0, 0.0), 0.0, FAULT_X),
    ((-1.01, 0.0, 0.0, 0.0), 0.0, FAULT_X),
])
def test_each_limit_latches_a_fault(state, age, kind) -> None:
    monitor = SafetyMonitor(LIMITS)
    assert monitor.check(GOOD, 0.0, now=1.0)
    assert not monitor.check(state, age, now=2.0)
    assert monitor.fault.kind == kind and monitor.fault.time == 2.0
    # Latched: a good state afterwards does not clear it.
    assert not monitor.check(GOOD, 0.0, now=3.0)
    assert monitor.faults_total == 1


def test_stale_on_the_wall_clock_holds_off_without_latching() -> None:
    monitor = SafetyMonitor(LIMITS, latch_stale=False)
    assert not monitor.check(GOOD, 0.06, now=1.0)
    assert not monitor.check(GOOD, 0.2, now=1.1)
    assert monitor.fault is None and monitor.stale_holds == 2
    assert monitor.check(GOOD, 0.0, now=1.2)
    # The limits still latch.
    assert not monitor.check((0.0, 0.0, 0.6, 0.0), 0.06, now=1.3)
    assert monitor.fault.kind == FAULT_THETA


def test_plant_time_gaps_are_counted_not_latched() -> None:
    monitor = SafetyMonitor(LIMITS, latch_stale=False)
    assert not monitor.note_stamp_gap(0.005)
    assert not monitor.note_stamp_gap(-3.0)  # a restarted plant: time went back
    assert monitor.note_stamp_gap(0.08) and monitor.note_stamp_gap(0.12)
    assert monitor.stamp_gaps == 2 and monitor.largest_stamp_gap == 0.12
    assert monitor.fault is None and monitor.check(GOOD, 0.0, now=3.0)


def test_new_fault_is_reported_once() -> None:
    monitor = SafetyMonitor(LIMITS)
    monitor.check((0.0, 0.0, 1.0, 0.0), 0.0, now=0.0)
    fault = monitor.take_new_fault()
    assert fault is not None and 'theta_limit' in fault.message
    assert monitor.take_new_fault() is None


def test_rearm_needs_a_fresh_state_inside_the_limits() -> None:
    monitor = SafetyMonitor(LIMITS)
    assert monitor.rearm(GOOD, 0.0) == (True, 'not faulted; nothing to re-arm')
    monitor.check((0.0, 0.0, 0.8, 0.0), 0.0, now=0.0)
    ok, message = monitor.rearm((0.0, 0.0, 0.8, 0.0), 0.0)
    assert not ok and 'cannot re-arm' in message and 'fault kept' in message
    ok, message = monitor.rearm(GOOD, 1.0)
    assert not ok and 'stale' in message
    ok, message = monitor.rearm(None, 0.0)
    assert not ok and 'no valid state' in message
    assert monitor.fault is not None
    ok, message = monitor.rearm(GOOD, 0.0)
    assert ok and 're-armed' in message and monitor.fault is None
    assert monitor.check(GOOD, 0.0, now=1.0)


def test_trip_latches_an_external_fault() -> None:
    monitor = SafetyMonitor(LIMITS)
    assert monitor.trip(FAULT_WATCHDOG, 'no joint_states for 2 s', now=5.0)
    assert not monitor.trip(FAULT_WATCHDOG, 'again', now=6.0)
    assert monitor.fault.message == 'no joint_states for 2 s'
    assert not monitor.check(GOOD, 0.0, now=7.0)


# ---------------------------------------------------------------- plausibility (issue 14 item 4)
PARAMS = load_physical_params(default_config_dir() / 'physical.yaml')
BOUNDS = derive_state_bounds(PARAMS)
PERIOD = 0.005  # s, the plant's 200 Hz state period


def plausible_parser() -> JointStateParser:
    parser = JointStateParser(BOUNDS)
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 0.0) is not None
    return parser


def test_bounds_follow_from_the_robot() -> None:
    """Terminal speed (22.6 N + 30 N push) / 8.43 N s/m = 6.2 m/s, times the factor of 2."""
    force = PARAMS.motor_alpha * 12.0 + 30.0
    assert BOUNDS.value[1] == pytest.approx(2.0 * force / PARAMS.motor_beta, rel=1e-12)
    # The rod's free fall from upright to inverted alone reaches sqrt(3 g / l) = 9.8 rad/s.
    assert BOUNDS.value[3] > 2.0 * math.sqrt(3.0 * PARAMS.gravity / PARAMS.rod_half_length)


@pytest.mark.parametrize('position, velocity, reason', [
    ([0.0, 0.0], [0.0, 1e300], 'thetadot = 1e+300 beyond'),    # gave +10 V in 5 of 5 trials
    ([0.0, 0.45], [0.0, 0.0], 'theta = 0.45 is'),              # kept 10 V for 6 cycles
    ([0.0, 4.0], [0.0, 0.0], 'theta = 4 beyond'),
    ([0.0, 0.0], [30.0, 0.0], 'xdot = 30 beyond'),
    ([0.0, 0.0], [0.0, 20.0], 'thetadot changed by 20'),
    ([0.2, 0.0], [0.0, 0.0], 'x = 0.2 is'),
])
def test_implausible_states_are_dropped_and_counted(position, velocity, reason) -> None:
    parser = plausible_parser()
    assert parser.parse(NAMES, position, velocity, PERIOD) is None
    assert parser.drops.implausible == 1 and reason in parser.last_drop_reason


def test_a_real_fall_is_plausible() -> None:
    """The nonlinear rod falling from 0.05 rad with a saturated push of the cart passes."""
    parser = JointStateParser(BOUNDS)
    theta, omega, x, v, step = 0.05, 0.0, 0.0, 0.0, 1e-4
    assert parser.parse(NAMES, [x, theta], [v, omega], 0.0) is not None
    for k in range(1, 300 * 50 + 1):   # 1.5 s at 10 kHz, sampled every 5 ms
        accel = 3.39 * 10.0 - 15.14 * v
        alpha = 3.0 / (4.0 * PARAMS.rod_half_length) * (
            PARAMS.gravity * math.sin(theta) - accel * math.cos(theta))
        v, x = v + accel * step, x + v * step
        omega, theta = omega + alpha * step, theta + omega * step
        if abs(theta) > 1.5:
            break
        if k % 50 == 0:
            assert parser.parse(NAMES, [x, theta], [v, omega], k * step) is not None, (
                parser.last_drop_reason)
    assert parser.drops.total == 0


def grid_parser() -> JointStateParser:
    """Return a parser as the controller has it: bounds, the plant's period, 1 s ahead at most."""
    parser = JointStateParser(BOUNDS, PERIOD, max_ahead=1.0)
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.0) is not None
    return parser


def test_a_spike_costs_one_state_and_a_reset_one() -> None:
    parser = grid_parser()
    assert parser.parse(NAMES, [0.0, 0.45], [0.0, 0.0], 1.0 + PERIOD) is None   # spike
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.0 + 2 * PERIOD) is not None
    # A reset puts the robot elsewhere at once: the first state after it is dropped only.
    assert parser.parse(NAMES, [0.5, 0.3], [0.0, 0.0], 1.0 + 3 * PERIOD) is None
    assert parser.parse(NAMES, [0.5, 0.3], [0.0, 0.0], 1.0 + 4 * PERIOD) is not None
    assert parser.drops.implausible == 2


def test_duplicates_and_reordered_states_are_dropped() -> None:
    parser = plausible_parser()
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 2 * PERIOD) is not None
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 2 * PERIOD) is None
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1 * PERIOD) is None
    assert parser.drops.out_of_order == 2
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 3 * PERIOD) is not None
    # Time going back is never a restart by itself; after forget() (a new binding of the
    # publisher, after the watchdog) a restarted plant is followed from its first state.
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 0.0) is None
    parser.forget()
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 0.0) is not None
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], PERIOD) is not None
    assert parser.restarts == 1 and parser.drops.out_of_order == 3


@pytest.mark.parametrize('stamp, cause', [
    (0.0, 'out_of_order'), (-1.0, 'off_grid'), (1.0 - 5.0, 'off_grid'),
    (1.0 - 0.2, 'out_of_order'), (1e9, 'far_ahead'), (1.0 + 0.0031, 'off_grid'),
    (1.0 + 0.5 * PERIOD, 'off_grid'), (math.nan, 'off_grid'), (1.0 + 1.5, 'far_ahead'),
])
def test_forged_stamps_are_dropped_and_move_nothing(stamp: float, cause: str) -> None:
    """Issue 21 item 4: stamps 0, negative, seconds back, 1e9 s, off the plant's grid."""
    parser = grid_parser()
    assert parser.parse(NAMES, [0.0, 0.3], [0.0, 0.0], stamp) is None
    assert getattr(parser.drops, cause) == 1 and parser.drops.total == 1, (
        parser.last_drop_reason)
    # The plant's next state is taken as if the forged one had never come.
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.0 + PERIOD) is not None


def test_a_jump_stamped_ahead_needs_the_next_state_to_confirm_it() -> None:
    """Issue 21 item 4: 0 -> 0.45 rad 30 ms ahead passed a h^2 / 4 = 0.64 rad; not now."""
    parser = grid_parser()
    assert parser.parse(NAMES, [0.0, 0.45], [0.0, 0.0], 1.03) is None
    assert parser.drops.unconfirmed == 1
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.005) is not None  # the plant's
    # A real gap (states lost): the first state after it waits for the next one.
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.05) is None
    assert parser.parse(NAMES, [0.0, 0.0], [0.0, 0.0], 1.055) is not None
    assert parser.drops.unconfirmed == 2 and parser.drops.total == 2


@pytest.mark.parametrize('names, cause', [
    ([CART, PENDULUM, PENDULUM], 'duplicate_joint'),
    ([CART, CART, PENDULUM], 'duplicate_joint'),
    ([CART], 'malformed'), ([], 'malformed'),
])
def test_duplicate_or_missing_joint_names_are_dropped(names: list[str], cause: str) -> None:
    """Issue 21 item 4: a second pendulum_joint entry (the first one won) toppled the robot."""
    parser = JointStateParser()
    values = [0.0] * len(names)
    assert parser.parse(names, values, values) is None
    assert getattr(parser.drops, cause) == 1


def test_a_drop_reason_stays_short_whatever_the_message() -> None:
    parser = JointStateParser()
    names = [f'joint_{k}' for k in range(100_000)]
    assert parser.parse(names, [0.0] * len(names), [0.0] * len(names)) is None
    assert '100000 entries' in parser.last_drop_reason and len(parser.last_drop_reason) < 300


def test_stale_holds_before_it_latches() -> None:
    limits = SafetyLimits(theta_limit=0.5, x_limit=1.0, stale_timeout=0.015,
                          stale_latch_timeout=0.1)
    monitor = SafetyMonitor(limits, latch_stale=True)
    assert not monitor.check(GOOD, 0.02, 1.0) and monitor.fault is None
    assert monitor.stale_holds == 1
    assert monitor.check(GOOD, 0.0, 1.01)
    assert not monitor.check(GOOD, 0.11, 1.2) and monitor.fault.kind == FAULT_STALE
    with pytest.raises(ConfigError, match='stale_latch_timeout'):
        SafetyLimits(theta_limit=0.5, x_limit=1.0, stale_timeout=0.1, stale_latch_timeout=0.05)


@pytest.mark.parametrize('x_ref, ok', [
    (0.0, True), (0.999, True), (-0.999, True), (1.0, False), (-1.0, False), (1.5, False),
    (math.nan, False), (math.inf, False), (1, False), (True, False), ('0.2', False)])
def test_x_ref_has_one_check_with_a_strict_edge(x_ref: object, ok: bool) -> None:
    """Issue 12: start-up and live sets use this one check; the edge is strict everywhere."""
    assert (x_ref_violation(x_ref, 1.0) is None) == ok
