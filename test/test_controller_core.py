"""The controller's decisions without ROS (ipc_control/loop/controller_core.py)."""
from __future__ import annotations

from typing import Any

from ipc_control.design.gain_check import check_gain
from ipc_control.design.model import linearise, PAPER_K
from ipc_control.loop.control_law import GainHolder
from ipc_control.loop.controller_core import ControllerCore, FAULT_ZERO_COMMANDS
from ipc_control.loop.safety import JointStateParser, SafetyLimits, SafetyMonitor
from ipc_control.loop.set_point import SampledModel
from ipc_control.loop.sources import (
    SourceVerdict, WRITER_BOUND, WRITER_FOREIGN, WRITER_UNIDENTIFIED)
from ipc_control.loop.stats import LoopStats
from ipc_lmi.contract import (
    CART_JOINT, DIAG_COMMAND_READERS, DIAG_ERROR, DIAG_INFO_READERS, DIAG_OK, DIAG_WARN,
    GAIN_TOPIC, LOCKSTEP_MODE, PENDULUM_JOINT)
from ipc_lmi.physical import default_config_dir, load_physical_params
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

NAMES = [CART_JOINT, PENDULUM_JOINT]
A, B = linearise(load_physical_params(default_config_dir() / 'physical.yaml'))
SOLE = SourceVerdict(foreign=(), undecided=False)
READERS = {DIAG_COMMAND_READERS: 1, DIAG_INFO_READERS: 0}


class Log:
    """Collects what the core logs, by level."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str, **kwargs: Any) -> None:
        self.lines.append(('info', message))

    def warning(self, message: str, **kwargs: Any) -> None:
        self.lines.append(('warning', message))

    def error(self, message: str, **kwargs: Any) -> None:
        self.lines.append(('error', message))


def make_core(mode: str = 'loop_thread', clock: list[float] | None = None) -> ControllerCore:
    now = clock if clock is not None else [0.0]
    return ControllerCore(
        holder=GainHolder(PAPER_K, source='test'),
        monitor=SafetyMonitor(SafetyLimits(0.5, 1.0, 0.01), latch_stale=False),
        parser=JointStateParser(), check_gain=lambda gain: check_gain(gain, A, B),
        mode=mode, x_ref=0.0, v_max=10.0, watchdog_timeout=1.0, gain_source='gain_service',
        loop_now=lambda: now[0], log=Log())


def take(core: ControllerCore, theta: float, number: int, wall: float,
         stamp: float = 1.0, writer: str = WRITER_BOUND) -> bool:
    return core.take_state(NAMES, [0.0, theta], [0.0, 0.0], stamp, number, wall, writer)


def bound() -> tuple[str, str]:
    return WRITER_BOUND, '/gain_service'


def offer(core: ControllerCore, gain: list[float], verdict: SourceVerdict = SOLE,
          writer=bound, wall: float = 0.0, layout: str | None = None) -> None:
    core.offer_gain(gain, layout, lambda: verdict, writer, wall)


def test_a_cycle_commands_the_law_and_nothing_before_a_state() -> None:
    core = make_core()
    assert core.cycle(0.0) is None
    assert take(core, 0.05, number=1, wall=0.0)
    out = core.cycle(0.0)
    assert out is not None and out.version == 0 and out.state == (0.0, 0.0, 0.05, 0.0)
    assert out.voltage == pytest.approx(float(np.dot(PAPER_K, [0.0, 0.0, 0.05, 0.0])))


def test_a_latched_fault_sends_a_few_zeros_then_nothing() -> None:
    core = make_core()
    assert take(core, 0.6, number=1, wall=0.0)  # beyond theta_limit 0.5: latches
    sent = [core.cycle(0.0) for _ in range(FAULT_ZERO_COMMANDS + 3)]
    assert [out.voltage for out in sent if out is not None] == [0.0] * FAULT_ZERO_COMMANDS
    assert sent[-1] is None and core.monitor.fault is not None


def test_lockstep_answers_every_state_even_when_latched() -> None:
    core = make_core(LOCKSTEP_MODE)
    assert take(core, 0.6, number=1, wall=0.0)
    assert all(core.cycle(0.0) is not None for _ in range(FAULT_ZERO_COMMANDS + 3))


def test_the_failsafe_fires_once_per_silence() -> None:
    core = make_core()
    assert core.failsafe_at() is None   # no state yet: nothing to go stale
    assert take(core, 0.05, number=1, wall=0.0)
    assert core.failsafe_at() == pytest.approx(0.01)   # stale_timeout after the state
    assert not core.failsafe_due(0.005)
    assert core.failsafe_due(0.02) and not core.failsafe_due(0.03)
    assert core.failsafe_at() is None   # sent: the loop thread need not wake for it again
    assert core.zero_between_cycles().voltage == 0.0
    assert take(core, 0.05, number=2, wall=0.04, stamp=1.005)
    assert core.failsafe_at() == pytest.approx(0.05)
    assert core.failsafe_due(0.06)  # a new silence, a new 0 V


def test_no_failsafe_is_due_while_latched() -> None:
    core = make_core()
    assert take(core, 0.6, number=1, wall=0.0)   # beyond theta_limit: latches at the cycle
    core.cycle(0.0)
    assert core.failsafe_at() is None and not core.failsafe_due(1.0)


def test_silence_trips_the_watchdog_before_a_new_publisher_is_taken() -> None:
    core = make_core()
    assert take(core, 0.05, number=10, wall=0.0)
    assert not take(core, 0.05, number=3, wall=0.5)  # another series while bound: dropped
    assert not core.trip_on_silence(0.9)
    take(core, 0.05, number=1, wall=1.5, stamp=1.5)  # after the silence: latched first
    assert core.monitor.fault is not None and core.monitor.fault.kind == 'watchdog'


def test_gains_are_applied_refused_or_deferred() -> None:
    core = make_core()
    offer(core, [1.0, 2.0, 3.0], layout='layout: 3 entries')
    offer(core, list(PAPER_K), SourceVerdict(('/rogue',), False))
    assert core.gains_rejected == 2 and core.gain_refused_foreign
    assert '/rogue' in core.last_gain_rejection
    offer(core, [0.0, 0.0, 0.0, 0.0])  # unstable: the policy refuses
    assert core.gains_rejected == 3 and core.holder.snapshot().version == 0
    offer(core, [5.0, 10.0, 40.0, 5.0], SourceVerdict((), True))  # beside an unnamed one
    assert core.deferred_gain is not None and core.gains_accepted == 0
    core.retry_deferred_gain(lambda: SOLE, 0.5)
    assert core.gains_accepted == 1 and core.deferred_gain is None
    offer(core, list(PAPER_K))
    assert core.gains_accepted == 2 and core.holder.snapshot().version == 2
    assert core.gains_refused == {'layout': 1, 'foreign_publisher': 1,
                                  'unidentified_publisher': 0, 'policy': 1}


def test_a_gain_from_a_writer_not_named_the_gain_service_is_never_applied() -> None:
    """Issue 21 item 3: a writer the graph cannot name when asked is refused, not deferred."""
    core = make_core()
    offer(core, list(PAPER_K), writer=lambda: (WRITER_FOREIGN, '/rogue_gain'))
    assert core.gains_refused['foreign_publisher'] == 1 and core.deferred_gain is None
    assert '/rogue_gain' in core.last_gain_rejection
    # Unnamed at first, gone later: asked at each graph check, refused after the grace.
    offer(core, list(PAPER_K), writer=lambda: (WRITER_UNIDENTIFIED, ''), wall=10.0)
    for wall in (10.25, 10.5, 10.75):
        core.retry_deferred_gain(lambda: SOLE, wall)
        assert core.deferred_gain is not None and core.gains_accepted == 0
    core.retry_deferred_gain(lambda: SOLE, 11.0)
    assert core.deferred_gain is None and core.gains_refused['unidentified_publisher'] == 1
    assert core.holder.snapshot().version == 0
    # Named the gain service within the grace: applied then.
    names = iter([(WRITER_UNIDENTIFIED, ''), bound()])
    offer(core, list(PAPER_K), writer=lambda: next(names), wall=20.0)
    core.retry_deferred_gain(lambda: SOLE, 20.25)
    assert core.gains_accepted == 1
    # A newer gain replaces a deferred one: the older one is never applied later.
    offer(core, [5.0, 10.0, 40.0, 5.0], writer=lambda: (WRITER_UNIDENTIFIED, ''), wall=30.0)
    offer(core, list(PAPER_K), SourceVerdict(('/rogue',), False), wall=30.1)
    core.retry_deferred_gain(lambda: SOLE, 30.2)
    assert core.gains_accepted == 1 and core.deferred_gain is None


def test_a_huge_gain_is_refused_by_its_size_in_one_bounded_line() -> None:
    """Issue 21 item 6: the log names the size, never the entries, and is rate-limited."""
    core = make_core()
    huge = [0.5] * 1_000_000
    for _ in range(50):
        offer(core, huge)
    warnings = [line for level, line in core._log.lines if level == 'warning']
    assert core.gains_refused['layout'] == 50 and len(warnings) == 1
    assert '1000000 entries' in warnings[0] and len(warnings[0]) < 300
    assert '0.5' not in warnings[0].split('kept')[0]


def test_states_of_another_writer_are_dropped_by_cause() -> None:
    core = make_core()
    assert not take(core, 0.05, number=1, wall=0.0, writer=WRITER_FOREIGN)
    assert not take(core, 0.05, number=1, wall=0.0, writer=WRITER_UNIDENTIFIED)
    assert core.latest is None
    assert take(core, 0.05, number=1, wall=0.0)
    values = core.report(LoopStats(0.005, 10).summary(), 200.0, True, READERS)[2]
    assert values['states_dropped_foreign_publisher'] == 1
    assert values['states_dropped_unidentified_publisher'] == 1


def test_a_bad_layout_is_refused_before_the_graph_is_asked() -> None:
    core = make_core()
    asked = []
    core.offer_gain(list(PAPER_K), 'bad layout', lambda: asked.append(1) or SOLE,
                    lambda: asked.append(2) or bound(), 0.0)
    assert asked == [] and core.gains_rejected == 1


def test_x_ref_refusal_keeps_the_old_set_point() -> None:
    core = make_core()
    model = SampledModel(A, B, 200.0)
    assert core.x_ref_refusal(0.5, model) is None
    for beyond in (1.0, 0.99, -0.99):   # at the limit; inside it, but the path leaves it
        refusal = core.x_ref_refusal(beyond, model)
        assert refusal is not None and 'kept x_ref=0.0' in refusal
    core.x_ref = 0.5
    # A step is judged from the set-point in force: 0.5 -> 0.8 is a step of 0.3 m.
    assert core.x_ref_refusal(0.8, model) is None
    assert core.x_ref_refusal(0.85, model, x_from=-0.85) is not None   # runs back to -0.95


def test_rearm_needs_a_fresh_state_within_the_limits() -> None:
    clock = [0.0]
    core = make_core(clock=clock)
    assert take(core, 0.6, number=1, wall=0.0)
    core.cycle(0.0)
    assert not core.rearm(0.0)[0]  # still tilted beyond the limit
    assert take(core, 0.05, number=2, wall=0.005, stamp=1.005)
    assert core.rearm(0.005)[0] and core.monitor.fault is None


def test_the_report_level_follows_the_worst_condition() -> None:
    core = make_core()
    summary = LoopStats(0.005, 10).summary()
    level, message, values = core.report(summary, 200.0, True, READERS)
    assert (level, message) == (DIAG_WARN, 'waiting for joint_states')
    assert take(core, 0.05, number=1, wall=0.0)
    assert core.report(summary, 200.0, True, READERS)[:2] == (DIAG_OK, 'running')
    core.note_foreign(GAIN_TOPIC, SourceVerdict(('/rogue',), False))
    assert core.report(summary, 200.0, True, READERS)[0] == DIAG_WARN
    level, message, values = core.report(summary, 200.0, False, READERS)
    assert level == DIAG_ERROR and 'loop thread stopped' in message
    assert values['foreign_gain_publishers'] == '/rogue' and values['fault'] == 'none'


def test_serialized_states_are_read_and_undecodable_bytes_dropped_as_malformed() -> None:
    core = make_core()
    msg = JointState(name=NAMES, position=[0.0, 0.05], velocity=[0.0, 0.0])
    msg.header.stamp.sec = 1
    assert core.take_serialized_state(serialize_message(msg), 1, 0.0, WRITER_BOUND)
    assert core.latest is not None and core.latest[0] == (0.0, 0.0, 0.05, 0.0)
    assert core.latest[2] == 1.0
    garbage = b'\x00\x01\x00\x00' + b'\xff' * 12
    assert not core.take_serialized_state(garbage, 2, 0.005, WRITER_BOUND)
    assert core.parser.drops.malformed == 1
    assert 'undecodable JointState' in core.parser.last_drop_reason
    # The writer is judged first: a foreign writer's garbage is a foreign drop.
    assert not core.take_serialized_state(garbage, 3, 0.006, WRITER_FOREIGN)
    assert core.parser.drops.malformed == 1 and core.writer_drops['foreign_publisher'] == 1
