"""
Closed loop over ROS: plant, gain_service and controller as separate processes.

Each node is started as its own executable (the ``start_node`` fixture: own ROS domain,
LOCALHOST discovery). The balancing and response checks run in the plant's deterministic mode
(``lockstep:=true`` on plant and controller), so results do not depend on machine load; wall
timeouts only bound how long a test waits for processes to come up. The controller publishes
``~/command_info`` (gain version, voltage, x_ref, the state it used and its stamp) with each
command, which tells which gain computed which command.
"""
from __future__ import annotations

import math
import signal
import time
from typing import Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.design.gain_check import discretise_zoh
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import linearise
from ipc_lmi.contract import CONTROLLER_NODE, GAIN_SERVICE_NODE, status_node
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.wire import LATCHED_QOS, RECORD_STREAM_QOS
from node_process import NodeProcess, run_executable, spin_until
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import (
    Float64, Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout)
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros

LATCHED = LATCHED_QOS
DEEP = RECORD_STREAM_QOS  # every command record, like the recorder
THETA0 = 0.1
V_MAX = 10.0
RATE_HZ = 200.0
START_TIMEOUT = 60.0   # wall s for processes to come up on a loaded machine
SIM_TIMEOUT = 60.0     # wall s for a stretch of lockstep sim time
SERVICE_TIMEOUT = 30.0
STOP_TIMEOUT = 10.0     # wall s for a node to end after a signal (its timers: 15-30 s)
LOCKSTEP_PLANT = ('--ros-args', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=5.0',
                  '-p', f'initial_state:=[0.0, 0.0, {THETA0}, 0.0]')
LOCKSTEP_CONTROLLER = ('--ros-args', '-p', 'lockstep:=true', '-p', 'publish_command_info:=true',
                       '-p', 'diagnostics_period:=0.2')
# command_info fields
VERSION, VOLTAGE, X_REF, X, XDOT, THETA, THETADOT, STAMP = range(8)
# A loaded machine may make this test's subscriber lose command records (keep-last history);
# the checks index by stamp and need only enough of them.
MIN_RECORDS = 50    # 50 of the 800 records of a 4 s step still pin the response down


class Probe:
    """Subscriptions and parameter calls of the test process, spun by hand."""

    def __init__(self, node: Node, read_volts: bool = False) -> None:
        self.node = node
        self.info: list[np.ndarray] = []
        self.volts: list[float] = []
        self.gains: list[list[float]] = []
        self.diagnostics: list[dict[str, str]] = []
        node.create_subscription(Float64MultiArray, 'controller/command_info',
                                 lambda m: self.info.append(np.array(m.data)), DEEP)
        if read_volts:
            # Only where asked: a lockstep loop sends hundreds a second, and each one costs this
            # process a callback; on a loaded machine a reader that falls behind on every stream
            # delays the records the tests wait for.
            node.create_subscription(Float64, 'motor_voltage',
                                     lambda m: self.volts.append(m.data), DEEP)
        node.create_subscription(Float64MultiArray, 'gain',
                                 lambda m: self.gains.append(list(m.data)), LATCHED)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        self.clients: dict[str, AsyncParameterClient] = {}

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status_node(status.name)[1] == CONTROLLER_NODE:
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        return spin_until(self.node, predicate, timeout)

    def sim_time(self) -> float:
        return self.info[-1][STAMP] if self.info else -math.inf

    def run_sim(self, seconds: float) -> None:
        """Spin until the controller has answered ``seconds`` more of sim time."""
        start = self.sim_time()
        assert self.spin_until(lambda: self.sim_time() >= start + seconds, SIM_TIMEOUT), (
            f'sim time stuck at {self.sim_time()}')

    def client(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self.clients:
            client = AsyncParameterClient(self.node, node_name)
            assert client.wait_for_services(timeout_sec=START_TIMEOUT), node_name
            self.clients[node_name] = client
        return self.clients[node_name]

    def _wait(self, future):
        assert self.spin_until(future.done, SERVICE_TIMEOUT), 'parameter service timed out'
        return future.result()

    def set_params(self, node_name: str, **values: object):
        """Set parameters through SetParameters (what `ros2 param set` calls)."""
        future = self.client(node_name).set_parameters(
            [Parameter(name, value=value) for name, value in values.items()])
        return list(self._wait(future).results)

    def set_atomically(self, node_name: str, **values: object):
        future = self.client(node_name).set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])
        return self._wait(future).result

    def get(self, node_name: str, *names: str) -> list[object]:
        response = self._wait(self.client(node_name).get_parameters(list(names)))
        values = [parameter_value_to_python(value) for value in response.values]
        return [list(v) if hasattr(v, 'tolist') else v for v in values]

    def trigger(self, service: str) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=START_TIMEOUT), service
        return self._wait(client.call_async(Trigger.Request()))

    def version(self) -> int:
        return int(self.info[-1][VERSION])


def start_closed_loop(start_node: Callable[..., NodeProcess], probe: Probe,
                      gain_service: bool = True) -> dict[str, NodeProcess]:
    """Start plant and controller in lockstep (and gain_service); wait until it balances."""
    nodes = {'plant': start_node('plant', *LOCKSTEP_PLANT)}
    if gain_service:
        nodes['gain_service'] = start_node('gain_service')
        assert probe.spin_until(lambda: probe.gains, START_TIMEOUT), 'no gain published'
    nodes['controller'] = start_node('controller', *LOCKSTEP_CONTROLLER)
    assert probe.spin_until(lambda: probe.info, START_TIMEOUT), (
        'no command: ' + nodes['controller'].output()[-2000:])
    if gain_service:
        assert probe.spin_until(lambda: probe.version() >= 1, START_TIMEOUT), (
            'controller did not apply the published gain')
    return nodes


def linear_prediction(gain: np.ndarray, state: np.ndarray, x_ref: float,
                      steps: int) -> np.ndarray:
    """Return the states of the sampled linear closed loop (lockstep: no input delay)."""
    a, b = linearise(load_physical_params(default_config_dir() / 'physical.yaml'))
    ad, bd = discretise_zoh(a, b, RATE_HZ)
    target = np.array([x_ref, 0.0, 0.0, 0.0])
    states = [np.array(state, dtype=float)]
    for _ in range(steps - 1):
        s = states[-1]
        u = float(np.clip(gain @ (s - target), -V_MAX, V_MAX))
        states.append(ad @ s + bd[:, 0] * u)
    return np.array(states)


def step_response(probe: Probe, x_ref: float, seconds: float) -> np.ndarray:
    """Set x_ref, run ``seconds`` of sim time; return command_info rows from the step on."""
    probe.spin_until(lambda: False, 0.05)  # take what is queued before clearing
    probe.info.clear()
    result = probe.set_params('controller', x_ref=x_ref)[0]
    assert result.successful, result.reason
    assert probe.spin_until(lambda: probe.info and probe.info[-1][X_REF] == x_ref, SIM_TIMEOUT)
    probe.run_sim(seconds)
    rows = np.array(probe.info)
    return rows[np.argmax(rows[:, X_REF] == x_ref):]


def test_balances_from_tilt_and_moves_to_a_new_set_point(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    start_closed_loop(start_node, probe)
    t0 = probe.info[0][STAMP]
    probe.run_sim(5.0 - (probe.sim_time() - t0))
    rows = np.array(probe.info)
    state = rows[-1]
    assert state[STAMP] >= t0 + 5.0   # as run_sim compares (12.075 - 7.075 < 5.0 in floats)
    assert abs(state[THETA]) < math.radians(0.5), f'theta {math.degrees(state[THETA]):.3f} deg'
    assert abs(state[X] - state[X_REF]) < 0.02, f'x {state[X]:.4f} m'
    # It started tilted and recovered: the first state is the reset tilt itself and the first
    # command turns the rod back at once (theta'' = -51 rad/s^2), so 1e-6 is read-back slack.
    assert np.max(np.abs(rows[:, THETA])) <= THETA0 + 1e-6
    response = step_response(probe, 0.1, 8.0)
    final = response[-1]
    assert abs(final[X] - 0.1) < 0.02 and abs(final[THETA]) < math.radians(0.5), final
    # The design keeps the unclipped command inside v_max from this start: recompute
    # K (x - x_ref) from every recorded state with the gain of that row's version
    # (0 = the gain file, 1 = the gain service's first gain).
    rows = np.vstack([rows, response])
    gains = {0: read_gain_file(default_config_dir() / 'gain.yaml').K, 1: probe.gains[0]}
    assert set(rows[:, VERSION].astype(int)) <= set(gains), 'unexpected gain version'
    errors = rows[:, X:THETADOT + 1] - np.outer(rows[:, X_REF], [1.0, 0.0, 0.0, 0.0])
    unclipped = np.array([np.dot(gains[int(row[VERSION])], error)
                          for row, error in zip(rows, errors)])
    assert np.max(np.abs(unclipped)) < V_MAX, f'max |K (x - x_ref)| {np.max(np.abs(unclipped))}'
    # The same K (the file's float64, or the topic's) on the same float64 state: the dot
    # product to round-off (~1e-14 V).
    assert rows[:, VOLTAGE] == pytest.approx(unclipped, abs=1e-9)
    assert probe.spin_until(lambda: probe.diagnostics, 5.0)
    assert probe.diagnostics[-1]['saturated_cycles'] == '0'


# Serial: this process reads every record of a lockstep loop as fast as it runs; starved by the
# parallel tests on a loaded machine it fell 60 s behind the records it waits for.
@pytest.mark.serial
def test_q_change_is_applied_and_speeds_up_the_cart_as_predicted(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    start_closed_loop(start_node, probe)
    responses = {}
    for q0 in (100.0, 400.0):
        version = probe.version()
        if q0 != 100.0:
            result = probe.set_params('gain_service', q=[q0, 1.0, 2000.0, 1.0])[0]
            assert result.successful, result.reason
            assert probe.spin_until(lambda: probe.version() > version, SIM_TIMEOUT), (
                'the controller did not apply the new gain')
        settled = step_response(probe, 0.0, 4.0)[-1]  # at rest at the origin first
        assert np.max(np.abs(settled[X:THETADOT + 1])) < 2e-3, settled
        gain = np.array(probe.gains[-1])
        rows = step_response(probe, 0.1, 4.0)
        assert np.all(rows[:, VERSION] == rows[0, VERSION]), 'gain changed during the step'
        # Index the prediction by each row's own stamp: on a loaded machine this test's
        # subscriber may lose some command_info records (keep-last history), not the loop.
        periods = np.round((rows[:, STAMP] - rows[0, STAMP]) * RATE_HZ).astype(int)
        assert len(rows) >= MIN_RECORDS and periods[-1] >= 3.5 * RATE_HZ, (
            f'{len(rows)} command records over {periods[-1]} periods')
        full = linear_prediction(gain, rows[0, X:THETADOT + 1], 0.1, int(4.0 * RATE_HZ))
        predicted = linear_prediction(gain, rows[0, X:THETADOT + 1], 0.1,
                                      periods[-1] + 1)[periods]
        responses[q0] = (rows, predicted, gain, full)
    old_gain, new_gain = responses[100.0][2], responses[400.0][2]
    # K[0] = sqrt(q[0] / r) exactly for this plant's LQR gain (10 and 20), which the plain
    # design is polished to (1e-12): 1 % only tells the retune happened.
    assert new_gain[0] == pytest.approx(2.0 * old_gain[0], rel=0.01)
    iae = {}
    for q0, (rows, predicted, _, full) in responses.items():
        # The pybullet robot follows the linear model closely for a 10 cm step (~0.1 mm).
        assert np.max(np.abs(rows[:, X] - predicted[:, 0])) < 0.001, q0
        measured = np.mean(np.abs(rows[:, X] - 0.1))
        expected = np.mean(np.abs(predicted[:, 0] - 0.1))
        # Model mismatch of ~0.1 mm against a mean error of ~3 cm is 0.3 %: 3 % is ten times it.
        assert measured == pytest.approx(expected, rel=0.03), q0
        iae[q0] = (np.sum(np.abs(full[:, 0] - 0.1)) / RATE_HZ, expected)
    # Larger q[0]: the cart converges faster (IAE over the 4 s, 0.125 -> 0.091 m s); the robot
    # follows the prediction to 1 mm at every recorded period, so this is its response too.
    assert iae[400.0][0] / iae[100.0][0] < 0.85


BAD_INPUTS = [
    ({'q': [-1.0, 1.0, 2000.0, 1.0]}, 'entries >= 0'),
    ({'q': [math.nan, 1.0, 2000.0, 1.0]}, 'non-finite'),
    ({'q': [math.inf, 1.0, 2000.0, 1.0]}, 'non-finite'),
    ({'q': [1.0, 2.0]}, '4 entries'),
    ({'x0': [0.0, 0.1]}, '4 entries'),
    ({'q': [100, 1, 2000, 1]}, 'DOUBLE_ARRAY'),
    ({'r': 1}, "expected 'Type.DOUBLE' got 'Type.INTEGER'"),
    ({'q': [0.0, 0.0, 0.0, 0.0]}, 'all zeros'),
    ({'r': 0.0}, 'Parameter r out of range'),
    ({'r': -1.0}, 'Parameter r out of range'),
    ({'decay_rate': -1.0}, 'Parameter decay_rate out of range'),
    ({'v_max_bound': -1.0}, 'Parameter v_max_bound out of range'),
    ({'decay_rate': 60.0}, 'decay_rate=60'),
    ({'v_max_bound': 0.5}, 'no gain satisfies'),
    ({'q_full': [1.0, 2.0]}, '16 entries'),
    ({'robust_rod_mass': [1.3, 0.7]}, '0 < low <= 1 <= high'),
]


def test_bad_inputs_are_rejected_with_a_reason_and_change_nothing(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    start_closed_loop(start_node, probe)
    names = ('q', 'r', 'x0', 'decay_rate', 'v_max_bound', 'q_full', 'robust_rod_mass')
    before = probe.get('gain_service', *names)
    gains_before, version_before = list(probe.gains), probe.version()
    for values, expected in BAD_INPUTS:
        result = probe.set_params('gain_service', **values)[0]
        assert not result.successful, values
        assert expected in result.reason, (values, result.reason)
        # rclpy's own type and range checks say only what was wrong.
        if 'Type.' not in result.reason and 'out of range' not in result.reason:
            assert 'kept' in result.reason and 'K=[' in result.reason, result.reason
    # Atomic: a valid q with a refused r changes nothing. Plain SetParameters (rclpy's rule):
    # each entry on its own, so an unchanged q is accepted (no solve) and x0 refused alone.
    result = probe.set_atomically('gain_service', q=[400.0, 1.0, 2000.0, 1.0], r=0.0)
    assert not result.successful and 'r out of range' in result.reason
    results = probe.set_params('gain_service', q=before[0], x0=[0.0, 0.1])
    assert len(results) == 2 and results[0].successful and not results[1].successful, results
    assert '4 entries' in results[1].reason
    # Deleting a parameter (NOT_SET, as `ros2 param delete` sends) is refused: every parameter
    # is statically typed, and rclpy refuses undeclaring one.
    for name in ('q_full', 'robust_rod_mass'):
        result = probe.set_params('gain_service', **{name: None})[0]
        assert not result.successful, name
        assert 'cannot be undeclared' in result.reason, result.reason
    result = probe.set_params('gain_service', r=None)[0]
    assert not result.successful and 'cannot be undeclared' in result.reason, result.reason
    probe.run_sim(0.5)
    assert probe.get('gain_service', *names) == before
    assert probe.gains == gains_before, 'a refused change published a gain'
    assert probe.version() == version_before, "the controller's gain changed"
    # The service still re-solves after the refused deletes.
    result = probe.set_params('gain_service', q=[400.0, 1.0, 2000.0, 1.0])[0]
    assert result.successful, result.reason
    assert probe.spin_until(lambda: len(probe.gains) == len(gains_before) + 1, 10.0)
    # Controller: the set-point must stay inside the travel limit and be a double.
    assert not probe.set_params('controller', x_ref=5.0)[0].successful
    assert not probe.set_params('controller', x_ref=1)[0].successful
    assert not probe.set_params('controller', v_max=20.0)[0].successful  # read-only
    assert probe.get('controller', 'x_ref', 'v_max') == [0.0, V_MAX]


def test_killing_the_plant_faults_to_zero_volts_and_rearm(start_node, ros_node) -> None:
    probe = Probe(ros_node, read_volts=True)
    plant = start_node('plant', *LOCKSTEP_PLANT)
    controller = start_node('controller', *LOCKSTEP_CONTROLLER, '-p', 'watchdog_timeout:=0.5')
    assert probe.spin_until(lambda: probe.info, START_TIMEOUT), controller.output()[-2000:]
    probe.run_sim(1.0)
    # Taken before kill() (which waits for the process to end): the controller's last state
    # came at most one lockstep round trip before this.
    killed = time.monotonic()
    plant.kill()
    assert probe.spin_until(lambda: probe.diagnostics and
                            probe.diagnostics[-1]['fault'] == 'watchdog', 10.0)
    assert time.monotonic() - killed >= 0.5
    # Lockstep: no unsolicited command (it would answer the next plant's first state).
    probe.spin_until(lambda: False, 0.5)  # take the commands sent before the kill first
    probe.volts.clear()
    probe.spin_until(lambda: False, 1.0)
    assert probe.volts == []
    assert 'FAULT watchdog' in controller.output()
    rearm = probe.trigger('controller/rearm')
    assert not rearm.success and 'fault kept' in rearm.message
    # A new plant (upright, so 0 V keeps it there): commands stay 0 V until re-armed.
    start_node('plant', '--ros-args', '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=5.0')
    probe.info.clear()
    assert probe.spin_until(lambda: len(probe.info) > 10, START_TIMEOUT)
    assert all(row[VOLTAGE] == 0.0 for row in probe.info)
    rearm = probe.trigger('controller/rearm')
    assert rearm.success and 're-armed' in rearm.message
    probe.spin_until(lambda: probe.diagnostics[-1]['fault'] == 'none', 5.0)
    assert probe.diagnostics[-1]['fault'] == 'none'


def test_stale_states_hold_off_then_the_watchdog_latches(start_node, ros_node) -> None:
    """Default mode (loop thread, wall clock): states stop -> 0 V; for long -> latched fault."""
    probe = Probe(ros_node)
    # This test's node stands in for the plant: named as the state source, stamping its
    # states on the plant's grid (one period of plant time per state).
    controller = start_node('controller', '--ros-args', '-p', 'stale_timeout:=0.3',
                            '-p', 'watchdog_timeout:=1.5', '-p', 'diagnostics_period:=0.2',
                            '-p', 'publish_command_info:=true',
                            '-p', f'state_source_node:={ros_node.get_name()}')
    publisher = ros_node.create_publisher(JointState, 'joint_states', 10)
    tilted = JointState(name=['cart_joint', 'pendulum_joint'], position=[0.0, 0.01],
                        velocity=[0.0, 0.0])
    plant_ns = [0]

    def publish(msg: JointState) -> None:
        plant_ns[0] += int(1e9 / RATE_HZ)
        msg.header.stamp = Time(sec=plant_ns[0] // 1_000_000_000,
                                nanosec=plant_ns[0] % 1_000_000_000)
        publisher.publish(msg)

    def publish_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            publish(tilted)
            rclpy.spin_once(ros_node, timeout_sec=0.01)

    def last_voltage() -> float:
        return probe.info[-1][VOLTAGE]

    assert probe.spin_until(lambda: probe.diagnostics, START_TIMEOUT)
    publish_for(1.0)
    theta_gain = float(probe.diagnostics[-1]['gain'].strip('[]').split(',')[2])
    # Diagnostics print K to 6 significant digits (5e-6 relative); V = K[2] 0.01 exactly.
    assert probe.info and last_voltage() == pytest.approx(0.01 * theta_gain, rel=1e-3), (
        controller.output()[-2000:])
    # Silence longer than stale_timeout: 0 V, not latched; commands resume with the states.
    assert probe.spin_until(lambda: last_voltage() == 0.0, 5.0)
    assert probe.spin_until(lambda: probe.diagnostics[-1]['stale_holds'] != '0', 5.0)
    assert probe.diagnostics[-1]['fault'] == 'none'
    publish_for(0.5)
    assert last_voltage() != 0.0
    # Silence longer than watchdog_timeout: latched; states coming back do not clear it.
    stopped = time.monotonic()
    assert probe.spin_until(lambda: probe.diagnostics[-1]['fault'] == 'watchdog', 10.0)
    assert time.monotonic() - stopped >= 1.5
    publish_for(0.5)
    assert last_voltage() == 0.0 and 'FAULT watchdog' in controller.output()
    # A malformed and a non-finite state are dropped and counted, never used. (One at a time:
    # the controller keeps only the newest state message.)
    publish(JointState(name=['cart_joint'], position=[0.0], velocity=[0.0]))
    assert probe.spin_until(
        lambda: probe.diagnostics[-1]['states_dropped_malformed'] == '1', 5.0)
    publish(JointState(name=tilted.name, position=[math.nan, 0.0], velocity=[0.0, 0.0]))
    assert probe.spin_until(
        lambda: probe.diagnostics[-1]['states_dropped_non_finite'] == '1', 5.0)
    assert 'non-finite' in probe.diagnostics[-1]['last_drop_reason']


def test_sim_time_loop_follows_clock_and_latches_on_plant_time(start_node, ros_node) -> None:
    """use_sim_time: the timer runs on /clock; states missing for stale_timeout of it latch."""
    probe = Probe(ros_node)
    start_node('controller', '--ros-args', '-p', 'use_sim_time:=true', '-p',
               'publish_command_info:=true', '-p', 'diagnostics_period:=0.2',
               '-p', 'watchdog_timeout:=60.0', '-p', f'state_source_node:={ros_node.get_name()}')
    clock_pub = ros_node.create_publisher(Clock, '/clock', 10)
    state_pub = ros_node.create_publisher(JointState, 'joint_states', 10)
    period_ns = int(1e9 / RATE_HZ)
    sim_ns = 1_000_000_000

    def advance(steps: int, with_states: bool) -> None:
        nonlocal sim_ns
        for _ in range(steps):
            sim_ns += period_ns
            stamp = Time(sec=sim_ns // 1_000_000_000, nanosec=sim_ns % 1_000_000_000)
            clock_pub.publish(Clock(clock=stamp))
            if with_states:
                state_pub.publish(JointState(
                    header=Header(stamp=stamp), name=['cart_joint', 'pendulum_joint'],
                    position=[0.0, 0.01], velocity=[0.0, 0.0]))
            probe.spin_until(lambda: False, 0.003)

    assert probe.spin_until(lambda: probe.diagnostics and
                            probe.diagnostics[-1]['mode'] == 'ros_timer', START_TIMEOUT)
    advance(100, with_states=True)
    assert probe.spin_until(lambda: len(probe.info) > 20, 5.0)
    voltages = [row[VOLTAGE] for row in probe.info]
    assert min(voltages) >= 0.0 and sum(v > 0.0 for v in voltages) > 20
    # A 0 V only where the state went stale on the wall clock between two of this test's states
    # (a loaded machine): the fail-safe counts each one in stale_holds.
    zeros = sum(v == 0.0 for v in voltages)
    assert probe.spin_until(lambda: int(probe.diagnostics[-1]['stale_holds']) >= zeros, 2.0), (
        zeros, probe.diagnostics[-1])
    # The clock stands still: no cycles, no commands.
    probe.spin_until(lambda: False, 0.3)
    count = len(probe.info)
    probe.spin_until(lambda: False, 0.5)
    assert len(probe.info) == count
    # The clock runs on without states: stale in the plant's time, latched.
    advance(40, with_states=False)
    assert probe.spin_until(lambda: probe.diagnostics[-1]['fault'] == 'stale_state', 5.0)
    assert 'stale state' in probe.diagnostics[-1]['fault_reason']
    assert probe.info[-1][VOLTAGE] == 0.0


def test_controller_rejects_bad_gains_on_the_topic(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    # This test's node stands in for the gain service the controller is bound to.
    start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2',
               '-p', f'gain_source_node:={ros_node.get_name()}')
    publisher = ros_node.create_publisher(Float64MultiArray, 'gain', LATCHED)
    assert probe.spin_until(lambda: probe.diagnostics, START_TIMEOUT)
    file_gain = probe.diagnostics[-1]['gain']
    assert probe.spin_until(lambda: publisher.get_subscription_count() > 0, START_TIMEOUT)
    garbage = MultiArrayLayout(dim=[MultiArrayDimension(label='Q', size=7, stride=1)])
    # One at a time: the topic keeps only the newest gain. K_x = 0.0003 is Hurwitz but has no
    # margin (issue 14 item 5); a garbage layout is refused whatever the data.
    bad_gains = ([0.0, 0.0, 0.0, 0.0], [1.0, 2.0], [math.nan, 1.0, 1.0, 1.0],
                 [1e6, 0.0, 0.0, 0.0], [0.0003, 16.5, 64.4, 9.2])
    messages = [Float64MultiArray(data=bad) for bad in bad_gains]
    messages.append(Float64MultiArray(layout=garbage, data=[12.0, 18.0, 68.0, 10.0]))
    for count, message in enumerate(messages, start=1):
        publisher.publish(message)
        assert probe.spin_until(
            lambda: probe.diagnostics[-1]['gains_rejected'] == str(count), SERVICE_TIMEOUT), (
            message)
        assert probe.diagnostics[-1]['gain_version'] == '0'
    assert 'layout' in probe.diagnostics[-1]['last_gain_rejection']
    good = [12.0, 18.0, 68.0, 10.0]
    publisher.publish(Float64MultiArray(data=good))
    assert probe.spin_until(lambda: probe.diagnostics[-1]['gain_version'] == '1',
                            SERVICE_TIMEOUT)
    last = probe.diagnostics[-1]
    assert last['gains_rejected'] == str(len(messages)) and last['gains_accepted'] == '1'
    assert last['gain'] == '[12, 18, 68, 10]' != file_gain
    assert last['gain_source'] == 'gain topic'


def test_a_gain_from_a_foreign_node_is_refused_and_named(start_node, ros_node) -> None:
    """Issue 14 item 5: only the bound gain service's gains are applied."""
    probe = Probe(ros_node)
    start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2')
    publisher = ros_node.create_publisher(Float64MultiArray, 'gain', LATCHED)
    assert probe.spin_until(lambda: publisher.get_subscription_count() > 0, START_TIMEOUT)
    publisher.publish(Float64MultiArray(data=[12.0, 18.0, 68.0, 10.0]))
    assert probe.spin_until(lambda: probe.diagnostics and
                            probe.diagnostics[-1]['gains_rejected'] == '1', 10.0)
    last = probe.diagnostics[-1]
    # Refused for its writer: named another node, or not (yet) named gain_service (issue 21).
    assert last['gain_version'] == '0' and 'gain_service' in last['last_gain_rejection']
    assert int(last['gains_refused_foreign_publisher']) + int(
        last['gains_refused_unidentified_publisher']) == 1, last
    # The graph may not know the new node's name at the first refusal; the next check does.
    assert probe.spin_until(
        lambda: ros_node.get_name() in probe.diagnostics[-1]['foreign_gain_publishers'], 10.0)
    assert probe.diagnostics[-1]['gain_version'] == '0'


def test_restarted_controller_gets_the_latest_gain_not_the_file(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    start_node('gain_service')
    assert probe.spin_until(lambda: probe.gains, START_TIMEOUT)
    result = probe.set_params('gain_service', q=[400.0, 1.0, 2000.0, 1.0])[0]
    assert result.successful, result.reason
    assert probe.spin_until(lambda: len(probe.gains) == 2, 10.0)
    latest = probe.gains[-1]
    first = start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2')
    assert probe.spin_until(lambda: probe.diagnostics and
                            probe.diagnostics[-1]['gain_version'] == '1', START_TIMEOUT)
    assert first.stop() == 0  # SIGINT: a clean exit
    probe.diagnostics.clear()
    second = start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2')
    assert probe.spin_until(lambda: probe.diagnostics and
                            probe.diagnostics[-1]['gain_version'] == '1', START_TIMEOUT)
    diag = probe.diagnostics[-1]
    applied = [float(k) for k in diag['gain'].strip('[]').split(',')]
    # Diagnostics print K to 6 significant digits: within 5e-6 relative of the topic's.
    assert applied == pytest.approx(latest, rel=1e-5)
    assert diag['gain_source'] == 'gain topic'
    # It started from the file's gain (paper: K[0] = 10) and replaced it with the latched one.
    # K[0] = sqrt(q[0] / r) = 20 for the polished plain design (1e-12); the log prints the
    # file's K[0] = 10.0 (stored to 10 digits) to 4 decimals.
    assert latest[0] == pytest.approx(20.0, rel=1e-3)
    assert 'K=[10.0000' in second.output().split('gain version 0 from')[1].splitlines()[0]
    assert 'applied gain version 1' in second.output()


def test_gain_service_reuses_the_problem_and_reports_the_design(start_node, ros_node) -> None:
    probe = Probe(ros_node)
    gain_diagnostics: list[dict[str, str]] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        gain_diagnostics.extend({kv.key: kv.value for kv in status.values}
                                for status in msg.status
                                if status_node(status.name)[1] == GAIN_SERVICE_NODE)

    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
    service = start_node('gain_service', '--ros-args', '-p', 'diagnostics_period:=0.2')
    assert probe.spin_until(lambda: probe.gains and gain_diagnostics, START_TIMEOUT)
    first = gain_diagnostics[-1]
    assert first['status'] == 'optimal' and float(first['gamma']) > 0.0
    assert first['poles'].count('j') == 4 and float(first['solve_time_ms']) > 0.0
    # The gain publisher's own count of matched readers (the probe's), for scripts to wait on.
    assert probe.spin_until(lambda: int(gain_diagnostics[-1]['gain_readers']) >= 1, 10.0)
    assert probe.set_params('gain_service', q=[400.0, 1.0, 2000.0, 1.0])[0].successful
    assert probe.set_params('gain_service', decay_rate=1.5)[0].successful
    # Two parameters in one SetParameters call: each its own design (rclpy's rule), two gains.
    assert all(r.successful for r in probe.set_params('gain_service', v_max_bound=12.0, r=2.0))
    # Designs are counted by the service: the latched gain topic keeps one sample, so a reader
    # that is slow on a loaded machine sees only the newer of two gains published back to back.
    assert probe.spin_until(lambda: gain_diagnostics[-1]['designs_accepted'] == '4', 10.0)
    # The newest gain received is the service's last design (diagnostics print 6 digits).
    assert probe.spin_until(lambda: np.allclose(probe.gains[-1], [
        float(k) for k in gain_diagnostics[-1]['K'].strip('[]').split(',')], rtol=1e-5), 10.0)
    log = service.output()
    assert 'accepted q=[400, 1, 2000, 1] (re-solved' in log
    assert 'accepted decay_rate=1.5 (new problem for changed options' in log
    assert 'accepted v_max_bound=12 (new problem for changed options' in log
    assert 'accepted r=2 (re-solved' in log
    # Decay rate honoured by the published gain's poles, printed to 4 significant digits
    # (+-0.0005 at 1.5): the design asks for 1.5 (1 + 1e-3) + 1e-4 = 1.5016 (lmi.DECAY_MARGIN_*),
    # beyond both the printing and the solver's ~1e-5.
    poles = [complex(p.replace(' ', '')) for p in gain_diagnostics[-1]['poles'].strip('[]')
             .split(',')]
    assert max(p.real for p in poles) < -1.5
    # An atomic call with two parameters: one candidate from both, one new gain.
    assert probe.set_atomically('gain_service', q=[200.0, 1.0, 2000.0, 1.0], r=1.0).successful
    assert probe.spin_until(lambda: gain_diagnostics[-1]['designs_accepted'] == '5', 10.0)
    probe.spin_until(lambda: False, 0.5)
    assert gain_diagnostics[-1]['designs_accepted'] == '5'
    assert 'accepted q=[200, 1, 2000, 1], r=1 (re-solved' in service.output()


def test_signals_end_the_nodes_whatever_their_timer_periods(start_node, ros_node) -> None:
    """SIGINT / SIGTERM end a node long before its next 15-30 s timer would wake it."""
    probe = Probe(ros_node)
    service = start_node('gain_service', '--ros-args', '-p', 'diagnostics_period:=30.0')
    controller = start_node('controller', '--ros-args', '-p', 'diagnostics_period:=30.0',
                            '-p', 'watchdog_timeout:=60.0')
    assert probe.spin_until(lambda: probe.gains, START_TIMEOUT), service.output()[-2000:]
    assert controller.wait_for_output('control loop mode', START_TIMEOUT)
    probe.spin_until(lambda: False, 1.0)  # both executors idle in their waits
    for node, sig in ((service, signal.SIGINT), (controller, signal.SIGTERM)):
        # stop() kills (code -9) if the node is not gone within STOP_TIMEOUT.
        assert node.stop(sig, timeout=STOP_TIMEOUT) == 0, node.name
        assert 'Traceback' not in node.log_path.read_text(errors='replace')


@pytest.mark.parametrize('args, message', [
    (['-p', 'gain_file:=/nonexistent/gain.yaml'], 'cannot read gain file'),
    (['-p', 'v_max:=0.0'], 'v_max must be > 0'),
    (['-p', 'rate_hz:=5000.0'], 'rate_hz'),
    (['-p', 'watchdog_timeout:=0.0'], 'watchdog_timeout out of range'),
    (['-p', 'stale_timeout:=0.0'], 'stale_timeout out of range'),
    (['-p', 'executor:=multi_threaded'],
     "executor: 'multi_threaded' is not one of events, single_threaded"),
])
def test_controller_refuses_a_bad_configuration(args, message, ros_node) -> None:
    volts = []
    ros_node.create_subscription(Float64, 'motor_voltage', volts.append, 10)
    result = run_executable('controller', ['--ros-args', *args], timeout=60.0)
    rclpy.spin_once(ros_node, timeout_sec=0.1)
    output = result.stdout + result.stderr
    assert result.returncode == 1, output
    assert message in output and 'not commanding anything' in output
    assert 'Traceback' not in output
    assert volts == []


def test_controller_refuses_an_unstable_gain_file(tmp_path) -> None:
    path = tmp_path / 'gain.yaml'
    path.write_text('K: [0.0, 0.0, 0.0, 0.0]\n')
    result = run_executable('controller', ['--ros-args', '-p', f'gain_file:={path}'], 60.0)
    output = result.stdout + result.stderr
    assert result.returncode == 1 and 'not Hurwitz' in output and 'Traceback' not in output


def test_gain_service_refuses_an_infeasible_start(tmp_path) -> None:
    result = run_executable('gain_service', ['--ros-args', '-p', 'r:=0.0'], 60.0)
    output = result.stdout + result.stderr
    assert result.returncode == 1 and 'Parameter r out of range' in output
    assert 'no gain published' in output and 'Traceback' not in output
