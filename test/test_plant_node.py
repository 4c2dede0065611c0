"""
The ``plant`` node as a user starts it: its own process on the test run's ROS domain.

Checks over ROS only: joint_states (names, sim-time stamps), /clock, the hold until the first
command, lockstep stepping (one period per command, and each step is exactly the simulated
response to the command computed from the state before it), command timeout, dropped and
clipped commands, reset, disturbance, diagnostics and parameter validation. Assertions are on
sim time and counters, never on wall-clock speed; wall timeouts are generous.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Wrench
from ipc_control.design.model import PAPER_K
from ipc_lmi.physical import load_physical_params
from ipc_lmi.ros.wire import RECORD_STREAM_QOS
from ipc_sim.motor import Motor
from ipc_sim.plant.parameters import PARAMETER_TABLE
from ipc_sim.robot import Robot
from node_process import NodeProcess, run_executable, spin_until
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
import yaml

ROOT = Path(__file__).resolve().parent.parent
PHYSICAL = ROOT / 'config' / 'physical.yaml'
PARAMS = load_physical_params(PHYSICAL)
PERIOD_NS = 5_000_000
STEPS_PER_PERIOD = 5
STARTUP_TIMEOUT = 30.0   # wall s for a plant to start and be discovered on a loaded machine
QUEUE = RECORD_STREAM_QOS  # deep enough that the probe loses nothing

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


class Sample:
    """One joint_states message."""

    def __init__(self, msg: JointState) -> None:
        self.names = list(msg.name)
        self.stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.state = np.array([msg.position[0], msg.velocity[0], msg.position[1],
                               msg.velocity[1]])
        self.effort = list(msg.effort)


class Probe:
    """Subscriber to the plant's outputs, optionally answering each state (lockstep)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.samples: list[Sample] = []
        self.clock_ns: list[int] = []
        self.diagnostics: list[dict[str, str]] = []
        self.levels: list[int] = []
        self.messages: list[str] = []
        self.answer: Callable[[Sample], float | bytes | None] | None = None
        self.answered = 0
        self.voltage = node.create_publisher(Float64, 'motor_voltage', QUEUE)
        self.disturbance = node.create_publisher(Wrench, 'disturbance', 10)
        node.create_subscription(JointState, 'joint_states', self._on_state, QUEUE)
        node.create_subscription(Clock, '/clock', self._on_clock, QUEUE)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_state(self, msg: JointState) -> None:
        sample = Sample(msg)
        self.samples.append(sample)
        if self.answer is not None:
            volts = self.answer(sample)
            if volts is not None:   # bytes go out as they are: a malformed Float64
                self.voltage.publish(volts if isinstance(volts, bytes) else Float64(data=volts))
                self.answered += 1

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        status = msg.status[0]
        self.diagnostics.append({kv.key: kv.value for kv in status.values})
        self.levels.append(status.level[0] if isinstance(status.level, bytes) else status.level)
        self.messages.append(status.message)

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        return spin_until(self.node, done, timeout)

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def send(self, volts: float) -> None:
        self.voltage.publish(Float64(data=volts))

    def diagnostics_where(self, check: Callable[[dict[str, str]], bool],
                          timeout: float = 10.0) -> dict[str, str]:
        assert self.spin_until(lambda: any(check(d) for d in self.diagnostics), timeout), (
            self.diagnostics[-1:])
        return next(d for d in self.diagnostics if check(d))

    def set_parameters(self, **values: object) -> list:
        client = AsyncParameterClient(self.node, 'plant')
        assert client.wait_for_services(timeout_sec=STARTUP_TIMEOUT)
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=STARTUP_TIMEOUT)
        assert future.result() is not None
        return list(future.result().results)

    def reset(self) -> Trigger.Response:
        client = self.node.create_client(Trigger, 'plant/reset')
        assert client.wait_for_service(timeout_sec=STARTUP_TIMEOUT)
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=STARTUP_TIMEOUT)
        return future.result()


def _start_plant(start_node: Callable[..., NodeProcess], *params: str) -> NodeProcess:
    args = ['--ros-args', '-p', f'physical_params_file:={PHYSICAL}']
    for param in params:
        args += ['-p', param]
    return start_node('plant', *args)


def _stop_cleanly(plant: NodeProcess) -> None:
    """SIGINT ends the plant with exit code 0 and no traceback."""
    assert plant.alive(), plant.output()
    code = plant.stop()
    log = plant.log_path.read_text(errors='replace')
    assert code == 0, log
    assert 'Traceback' not in log, log


def _simulate_period(robot: Robot, motor: Motor, state: np.ndarray, volts: float) -> np.ndarray:
    """One publish period of the plant's physics from ``state`` at ``volts``, in this process."""
    robot.reset(state)
    applied = motor.clip(volts).voltage
    for _ in range(STEPS_PER_PERIOD):
        robot.step(motor.force(applied, robot.cart_velocity()))
    return robot.state()


def _voltage_of(sample: Sample) -> float:
    """Return the voltage behind a state's effort (to ~0.2 V: xdot moved in the last step)."""
    return (sample.effort[0] + PARAMS.motor_beta * sample.state[1]) / PARAMS.motor_alpha


def _once_per_state(initial: list[float],
                    law: Callable[[Sample], float | None]) -> Callable[[Sample], float | None]:
    """
    Answer like a lockstep controller: once per state.

    The held state is answered once (the plant may publish it again before it takes the
    answer); every later state is answered with ``law`` (None: no answer).
    """
    seen = {'held': False}

    def answer(sample: Sample) -> float | None:
        if np.array_equal(sample.state, initial):
            if seen['held']:
                return None
            seen['held'] = True
        return law(sample)
    return answer


def _moved(probe: Probe, initial: list[float]) -> list[Sample]:
    """Return the received states that are not the held initial state."""
    return [s for s in probe.samples if not np.array_equal(s.state, initial)]


def _sequence(values: list[float | bytes]) -> Callable[[Sample], float | bytes | None]:
    """Answer with ``values`` in turn, then stop answering."""
    remaining = list(values)
    return lambda sample: remaining.pop(0) if remaining else None


def test_holds_then_runs_in_real_time(start_node, ros_node) -> None:
    plant = _start_plant(start_node, 'initial_state:=[0.0, 0.0, 0.05, 0.0]')
    probe = Probe(ros_node)
    assert probe.spin_until(lambda: len(probe.samples) >= 100, STARTUP_TIMEOUT), plant.output()
    # Holding: the initial state, stamped with sim time that advances 5 ms per message.
    held = probe.samples[:100]
    assert all(s.names == ['cart_joint', 'pendulum_joint'] for s in held)
    assert all(s.state == pytest.approx([0.0, 0.0, 0.05, 0.0]) for s in held)
    assert all(s.effort == [0.0, 0.0] for s in held)
    steps = np.diff([s.stamp_ns for s in held])
    assert np.all(steps > 0) and np.all(steps % PERIOD_NS == 0)
    assert np.mean(steps == PERIOD_NS) > 0.9
    assert {s.stamp_ns for s in held} & set(probe.clock_ns), '/clock carries the sim time'
    report = probe.diagnostics_where(lambda d: d['holding'] == 'True')
    assert report['mode'] == 'real time x1'
    for key in ('real_time_factor_achieved', 'publish_rate_hz_achieved', 'deadline_misses',
                'dropped', 'clipped', 'timeouts', 'lockstep_misses', 'limit_hits', 'falls'):
        assert key in report
    # The first command starts the physics: at 0 V the tilted rod falls toward +x.
    count = len(probe.samples)
    probe.send(0.0)
    assert probe.spin_until(lambda: probe.samples[-1].state[2] > 0.06, 10.0)
    assert all(s.stamp_ns > held[-1].stamp_ns for s in probe.samples[count:])
    # Reset: back to the initial state and holding again, sim time still running forward.
    last = probe.samples[-1].stamp_ns
    response = probe.reset()
    assert response.success and 'holding' in response.message
    count = len(probe.samples)
    assert probe.spin_until(lambda: len(probe.samples) > count + 20, 10.0)
    assert probe.samples[-1].state == pytest.approx([0.0, 0.0, 0.05, 0.0])
    assert probe.samples[-1].stamp_ns > last
    _stop_cleanly(plant)


def test_lockstep_advances_one_period_per_command_with_that_command(start_node,
                                                                    ros_node) -> None:
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=5.0',
                         'initial_state:=[0.0, 0.0, 0.1, 0.0]')
    probe = Probe(ros_node)
    answers = 150
    initial = [0.0, 0.0, 0.1, 0.0]
    # u = K x: the held state's answer and then `answers` more; then silence.
    probe.answer = _once_per_state(initial, lambda sample: (
        float(PAPER_K @ sample.state) if probe.answered <= answers else None))
    assert probe.spin_until(lambda: len(_moved(probe, initial)) > answers, STARTUP_TIMEOUT), (
        plant.output())
    probe.spin_for(1.0)  # the plant now waits (lockstep_timeout 5 s): nothing more comes
    moved = _moved(probe, initial)
    assert probe.answered == answers + 1
    assert len(moved) == probe.answered, 'N commands give exactly N steps'
    stamps = np.array([s.stamp_ns for s in moved])
    assert np.all(np.diff(stamps) == PERIOD_NS)
    held_stamp = max(s.stamp_ns for s in probe.samples if s.stamp_ns < stamps[0])
    assert stamps[0] == held_stamp + PERIOD_NS
    # Every step is exactly the simulated period under the command computed from its start.
    motor = Motor.from_params(PARAMS)
    with Robot(PARAMS) as robot:
        previous = np.array(initial)
        for sample in moved:
            expected = _simulate_period(robot, motor, previous, float(PAPER_K @ previous))
            # The same pybullet steps on this machine, from the state the plant published
            # (float64, exact): equal to round-off of a reset against a continued run.
            assert sample.state == pytest.approx(expected, abs=1e-9)
            previous = sample.state
    assert abs(moved[-1].state[2]) < 0.1, 'the paper gain balances the simulated robot'
    report = probe.diagnostics_where(lambda d: int(d['commands']) == answers + 1)
    assert report['mode'] == 'lockstep' and report['lockstep_misses'] == '0'
    _stop_cleanly(plant)


def _command_reliability(node: Node) -> list[ReliabilityPolicy]:
    """Return the reliability of each plant reader of motor_voltage in the graph."""
    return [info.qos_profile.reliability
            for info in node.get_subscriptions_info_by_topic('/motor_voltage')
            if info.node_name == 'plant']


def test_commands_are_best_effort_in_real_time_and_reliable_in_lockstep_switched_live(
        start_node, ros_node) -> None:
    plant = _start_plant(start_node, 'initial_state:=[0.0, 0.0, 0.1, 0.0]',
                         'lockstep_timeout:=5.0')
    probe = Probe(ros_node)
    best_effort, reliable = [ReliabilityPolicy.BEST_EFFORT], [ReliabilityPolicy.RELIABLE]
    assert probe.spin_until(lambda: _command_reliability(ros_node) == best_effort,
                            STARTUP_TIMEOUT), (_command_reliability(ros_node), plant.output())
    assert all(r.successful for r in probe.set_parameters(lockstep=True))
    # One reader at a time, the new one made before the old one goes.
    assert probe.spin_until(lambda: _command_reliability(ros_node) == reliable,
                            STARTUP_TIMEOUT), _command_reliability(ros_node)
    initial = [0.0, 0.0, 0.1, 0.0]
    answers = 20
    probe.answer = _once_per_state(initial, lambda sample: (
        float(PAPER_K @ sample.state) if probe.answered <= answers else None))
    assert probe.spin_until(lambda: len(_moved(probe, initial)) > answers, STARTUP_TIMEOUT), (
        plant.output())
    probe.spin_for(1.0)   # lockstep: no answer, no step
    assert len(_moved(probe, initial)) == probe.answered == answers + 1
    assert all(r.successful for r in probe.set_parameters(lockstep=False))
    assert probe.spin_until(lambda: _command_reliability(ros_node) == best_effort,
                            STARTUP_TIMEOUT), _command_reliability(ros_node)
    steps = len(_moved(probe, initial))
    probe.answer = None
    assert probe.spin_until(lambda: len(_moved(probe, initial)) > steps + 50, STARTUP_TIMEOUT), (
        'in real time again, the plant runs on without answers')
    _stop_cleanly(plant)


def test_lockstep_pairs_each_answer_with_its_state_across_a_reset(
        start_node, ros_node) -> None:
    initial = [0.0, 0.0, 0.1, 0.0]
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=5.0',
                         'initial_state:=[0.0, 0.0, 0.1, 0.0]')
    probe = Probe(ros_node)
    probe.answer = lambda sample: float(PAPER_K @ sample.state)  # every state, held ones too
    assert probe.spin_until(lambda: len(_moved(probe, initial)) > 50, STARTUP_TIMEOUT), (
        plant.output())
    assert probe.reset().success  # the answers go on while the reset is served
    count = len(probe.samples)
    assert probe.spin_until(lambda: len(probe.samples) > count + 50, 30.0)
    probe.answer = None
    probe.spin_for(0.5)
    samples = probe.samples
    assert sum(np.array_equal(s.state, initial) for s in samples[1:]) >= 1, 'a reset happened'
    assert np.all(np.diff([s.stamp_ns for s in samples]) == PERIOD_NS)
    motor = Motor.from_params(PARAMS)
    with Robot(PARAMS) as robot:
        for before, after in zip(samples, samples[1:]):
            if np.array_equal(after.state, initial):
                continue  # held, or just reset
            expected = _simulate_period(robot, motor, before.state,
                                        float(PAPER_K @ before.state))
            assert after.state == pytest.approx(expected, abs=1e-9)  # round-off, as above
    _stop_cleanly(plant)


def test_clipped_dropped_and_timed_out_commands(start_node, ros_node) -> None:
    initial = [0.0, 0.0, 0.01, 0.0]
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=5.0',
                         'initial_state:=[0.0, 0.0, 0.01, 0.0]')
    probe = Probe(ros_node)
    # Bytes on motor_voltage that are no classic-CDR Float64 (the plant takes its commands as
    # bytes): XCDR2, a parameter list, a header that is none, a header alone, half a value.
    # Each is an answer, dropped and counted as a NaN is. (Fast DDS sends no Float64 of more
    # than 12 bytes and none of 0, and pads to a multiple of 4: 11 bytes arrive as a valid 12;
    # test_cdr.py checks the reader on other sizes, 0 to 36 bytes.)
    good = serialize_message(Float64(data=1.0))
    malformed = [code + good[2:] for code in (b'\x00\x07', b'\x00\x03', b'\x7f\x01')]
    malformed += [good[:4], good[:8]]
    sequence = [20.0] * 3 + [math.nan] * 10 + malformed + [0.0] * 5
    probe.answer = _once_per_state(initial, _sequence(sequence))
    assert probe.spin_until(lambda: len(_moved(probe, initial)) == len(sequence),
                            STARTUP_TIMEOUT), plant.output()
    # State k+1 shows the voltage of the answer to state k. The last good command (the third
    # 20 V, clipped to 12 V) holds through the NaNs and the malformed bytes until it is 50 ms
    # old, then 0 V.
    volts = [_voltage_of(s) for s in _moved(probe, initial)]
    expected = [12.0] * 3 + [12.0] * 10 + [0.0] * 5 + [0.0] * 5
    assert volts == pytest.approx(expected, abs=0.5)
    report = probe.diagnostics_where(lambda d: int(d['commands']) == 3 + 5)
    assert (report['clipped'], report['dropped'], report['timeouts']) == ('3', '15', '1')
    # Without answers, lockstep waits lockstep_timeout, keeps the last command and counts.
    result = probe.set_parameters(lockstep_timeout=0.01)[0]
    assert result.successful, result.reason
    report = probe.diagnostics_where(lambda d: int(d['lockstep_misses']) >= 10)
    assert int(report['lockstep_misses']) >= 10
    _stop_cleanly(plant)


def test_disturbance_pushes_the_rod_and_reset_brings_it_back(start_node, ros_node) -> None:
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=0.5')
    probe = Probe(ros_node)
    probe.answer = lambda sample: 0.0
    assert probe.spin_until(lambda: len(probe.samples) > 20, STARTUP_TIMEOUT), plant.output()
    assert all(s.state[2] == 0.0 for s in probe.samples), 'upright at 0 V stays upright'
    push = Wrench()
    push.force.x = 2.0
    probe.disturbance.publish(push)
    assert probe.spin_until(lambda: probe.samples[-1].state[2] > 1e-3, 10.0)
    tilted = probe.samples[-1].state
    assert tilted[3] > 0.0, 'a push along +x at the centre of mass tips the top toward +x'
    report = probe.diagnostics_where(lambda d: d['disturbances'] == '1')
    assert report['disturbances_dropped'] == '0'
    probe.answer = None
    response = probe.reset()
    assert response.success and 'holding' in response.message, response.message
    # Unanswered, a lockstep plant republishes the held state once per lockstep_timeout.
    count = len(probe.samples)
    assert probe.spin_until(lambda: len(probe.samples) > count + 2, 10.0)
    assert probe.samples[-1].state == pytest.approx([0.0, 0.0, 0.0, 0.0])
    probe.diagnostics_where(lambda d: d['resets'] == '1' and d['holding'] == 'True')
    _stop_cleanly(plant)


def test_travel_limit_and_fall_are_reported_not_fatal(start_node, ros_node) -> None:
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=5.0')
    probe = Probe(ros_node)
    probe.answer = lambda sample: 12.0
    report = probe.diagnostics_where(lambda d: d['at_limit'] == 'True' and d['fallen'] == 'True',
                                     timeout=STARTUP_TIMEOUT)
    assert report['limit_hits'] == '1' and report['falls'] == '1'
    assert probe.levels[-1] == 2 and 'fallen' in probe.messages[-1]
    # Held at the 1 m joint limit (to 1e-15 in test_robot.py); 1 mm allows a stop that gives.
    assert probe.samples[-1].state[0] == pytest.approx(1.0, abs=1e-3)
    _stop_cleanly(plant)


def test_bad_parameter_values_are_refused_with_a_reason(start_node, ros_node) -> None:
    # The rate set at start-up: every step 10 ms.
    plant = _start_plant(start_node, 'wait_for_command:=false', 'publish_rate_hz:=100.0')
    probe = Probe(ros_node)
    assert probe.spin_until(lambda: len(probe.samples) > 5, STARTUP_TIMEOUT), plant.output()
    bad = [({'initial_state': [0.0, 0.0]}, '4 finite'),
           ({'initial_state': [0.0, 0.0, 3.0, 0.0]}, 'rod stops'),
           ({'lockstep_timeout': 0.0}, 'lockstep_timeout'),
           ({'disturbance_duration': 100.0}, 'disturbance_duration'),
           # Issue 21: rates and the plant's own safety limits are not for other nodes to set.
           ({'publish_rate_hz': 1.0}, 'read-only'),
           ({'real_time_factor': 1000.0}, 'read-only'),
           ({'supply_voltage': 100.0}, 'read-only'),
           ({'command_timeout': 10.0}, 'read-only'),
           ({'physics_rate_hz': 500.0}, 'read-only')]
    for values, reason in bad:
        result = probe.set_parameters(**values)[0]
        assert not result.successful, values
        assert reason in result.reason, (values, result.reason)
    assert probe.spin_until(lambda: len(probe.samples) > 30, 20.0)
    assert np.all(np.diff([s.stamp_ns for s in probe.samples]) == 2 * PERIOD_NS)
    _stop_cleanly(plant)


def test_bad_start_up_values_end_the_plant_with_a_message() -> None:
    # (value, expected text, whether the message must name the parameter: rclpy's own errors
    # do; the plant's physics and file checks explain themselves in their own words)
    cases = (('publish_rate_hz:=300.0', 'whole multiple', False),
             ('physical_params_file:=/nonexistent/physical.yaml', 'cannot read', False),
             ('real_time_factor:=10', 'decimal point', True),
             ('real_time_factor:=5000.0', 'out of range', True),
             ('hold_until_subscribers:=3.0', 'write an integer, e.g. 3', True),
             ('initial_state:=[]', 'no value', True))
    for param, reason, names_it in cases:
        args = ['--ros-args', '-p', f'physical_params_file:={PHYSICAL}', '-p', param]
        done = run_executable('plant', args, timeout=60.0)
        assert done.returncode == 1, done.stdout + done.stderr
        assert reason in done.stderr and 'Traceback' not in done.stderr, done.stderr
        assert not names_it or param.split(':=')[0] in done.stderr, done.stderr


def test_shipped_parameter_file_lists_every_parameter_with_its_default() -> None:
    shipped = yaml.safe_load((ROOT / 'config' / 'plant.yaml').read_text())
    values = shipped['/**']['ros__parameters']
    assert values == {name: spec.default for name, spec in PARAMETER_TABLE.items()}
    for name, spec in PARAMETER_TABLE.items():
        assert spec.description, name


def test_hold_lasts_until_enough_subscribers_listen(start_node, ros_node) -> None:
    """hold_until_subscribers: commands are answers but do not end the hold until N listen."""
    plant = _start_plant(start_node, 'lockstep:=true', 'hold_until_subscribers:=2',
                         'initial_state:=[0.0, 0.0, 0.1, 0.0]')
    probe = Probe(ros_node)
    probe.answer = lambda sample: 0.0
    assert probe.spin_until(lambda: probe.answered >= 3, STARTUP_TIMEOUT), plant.output()
    held = [s.state for s in probe.samples]
    assert all(np.allclose(state, [0.0, 0.0, 0.1, 0.0]) for state in held), held[-1]
    second = rclpy.create_node('second_listener')
    try:
        second.create_subscription(JointState, 'joint_states', lambda msg: None, QUEUE)
        # A zero-volt open loop: once the hold ends the tilted rod falls further.
        assert probe.spin_until(lambda: probe.samples[-1].state[2] > 0.11, STARTUP_TIMEOUT)
        # The count only grows: wait for a report that has it (an early report, sent before
        # the probe's first answer was ignored, says 0).
        ignored = 'commands ignored waiting for subscribers'
        probe.diagnostics_where(lambda d: int(d.get(ignored, '0')) >= 1)  # asserts it comes
    finally:
        second.destroy_node()
    _stop_cleanly(plant)


def test_a_held_state_is_sent_again_when_a_command_publisher_appears(start_node,
                                                                     ros_node) -> None:
    """
    A held state goes out again when a new motor_voltage publisher matches.

    A controller that answered before it matched the plant lost that answer (motor_voltage is
    volatile): the plant asks again then, not only after lockstep_timeout (here 60 s, far
    beyond the wait below).
    """
    plant = _start_plant(start_node, 'lockstep:=true', 'lockstep_timeout:=60.0')
    probe = Probe(ros_node)  # listens, never answers
    assert probe.spin_until(lambda: len(probe.samples) >= 1, STARTUP_TIMEOUT), plant.output()
    probe.spin_for(1.0)  # a re-send for the probe's own late match, if any, comes now
    sent = len(probe.samples)
    late = rclpy.create_node('late_controller')
    try:
        late.create_publisher(Float64, 'motor_voltage', QUEUE)
        assert probe.spin_until(lambda: len(probe.samples) > sent, STARTUP_TIMEOUT), (
            'the held state was not sent again for a new motor_voltage publisher')
    finally:
        late.destroy_node()
    assert all(np.array_equal(s.state, probe.samples[0].state) for s in probe.samples)
    _stop_cleanly(plant)
