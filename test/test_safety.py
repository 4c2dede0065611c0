"""State validation, latched faults and re-arming (pure module, no ROS)."""
from __future__ import annotations

import math

from ipc_control.loop.safety import (
    FAULT_STALE, FAULT_THETA, FAULT_WATCHDOG, FAULT_X, JointStateParser, SafetyLimits,
    SafetyMonitor)
from ipc_lmi.errors import ConfigError
import pytest

LIMITS = SafetyLimits(theta_limit=0.5, x_limit=1.0, stale_timeout=0.05)
GOOD = (0.1, 0.0, 0.05, 0.0)
NAMES = ['cart_joint', 'pendulum_joint']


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
