"""
Issue 21 items 3-6 on real processes: foreign writers, forged stamps, huge gains.

Gains and states come from writers that are not the bound nodes, with forged stamps, and a
flood of huge gains.

Every command's record (``~/command_info``) names the gain version and the state it used; a
test fails on one command answering a foreign gain or a forged state.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from typing import Callable

from bench.common import record_probe as record
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.design.gain_check import check_gain
from ipc_control.design.model import linearise
from ipc_lmi.contract import (
    CART_JOINT, COMMAND_INFO_GAIN_VERSION, COMMAND_INFO_INDEX, COMMAND_INFO_RESOLVED,
    COMMAND_INFO_STAMP, CONTROLLER_NODE, DIAG_STATES_DROPPED, DIAGNOSTICS_TOPIC, GAIN_TOPIC,
    JOINT_NAMES, JOINT_STATES_TOPIC, PENDULUM_JOINT, status_node)
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.wire import LATCHED_QOS
from node_process import NodeProcess, ros_env, spin_until
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0
EVENT_TIMEOUT = 30.0
PERIOD = 0.005           # the plant's and the controller's period (200 Hz)
# Issue 21 item 3: the gain that toppled the robot on a 1.2 N push; it passes the margins.
ROGUE_K = [0.591, 14.78, 446.6, 18.74]
ROGUE_RUNS = 6
# A node named rogue_gain that publishes one gain once the controller's reader matched it and
# destroys itself 10 ms later (within the 20 ms).
ROGUE_GAIN_SCRIPT = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from ipc_lmi.ros.wire import LATCHED_QOS
rclpy.init()
node = rclpy.create_node('rogue_gain')
pub = node.create_publisher(Float64MultiArray, 'gain', LATCHED_QOS)
end = time.monotonic() + 30.0
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.001)
pub.publish(Float64MultiArray(data=[float(v) for v in sys.argv[1:]]))
time.sleep(0.01)
node.destroy_node()
rclpy.shutdown()
"""
# The rates: a plausible-state publisher already running at controller start, and one
# far above the plant's rate.
EARLY_HZ, FAST_HZ = 1000.0, 4400.0
PHASE_S = 3.0
HUGE_GAIN = 1_000_000
HUGE_GAIN_HZ, HUGE_GAIN_S = 5.0, 5.0


class Probe:
    """The controller's reports and command records, and the plant's newest state."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.diagnostics: list[dict[str, str]] = []
        self.records: list[list[float]] = []
        self.plant: list[JointState] = []
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diag, 50)
        node.create_subscription(Float64MultiArray, COMMAND_INFO_RESOLVED,
                                 lambda msg: self.records.append(list(msg.data)), 10000)
        node.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, 10)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status_node(status.name)[1] == CONTROLLER_NODE:
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def _on_state(self, msg: JointState) -> None:
        if len(msg.effort):  # the plant's (this test's own states carry no effort)
            self.plant.append(msg)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        return spin_until(self.node, predicate, timeout)

    def last(self) -> dict[str, str]:
        return self.diagnostics[-1] if self.diagnostics else {}


def stamp_of(msg: JointState) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def stamped(seconds: float) -> Time:
    whole = math.floor(seconds)
    return Time(sec=int(whole), nanosec=int(round((seconds - whole) * 1e9)) % 1_000_000_000)


def test_a_gain_whose_publisher_leaves_at_once_is_never_applied(
        start_node: Callable[..., NodeProcess], ros_node: Node) -> None:
    """Item 3: rogue_gain publishes one margin-passing gain and is gone 10 ms later, 6 times."""
    a, b = linearise(load_physical_params(default_config_dir() / 'physical.yaml'))
    check_gain(ROGUE_K, a, b, 1.0 / PERIOD)  # margin-passing: only its publisher is wrong
    probe = Probe(ros_node)
    start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2',
               '-p', 'publish_command_info:=true')
    plant = start_node('plant', '--ros-args', '-p', 'initial_state:=[0.0, 0.0, 0.02, 0.0]')
    assert probe.spin_until(lambda: len(probe.records) > 50, START_TIMEOUT), plant.output()
    for _ in range(ROGUE_RUNS):
        subprocess.run([sys.executable, '-c', ROGUE_GAIN_SCRIPT, *map(str, ROGUE_K)],
                       env=ros_env(), check=True, timeout=120)
        probe.spin_until(lambda: False, 0.1)
    # Every deferred gain is judged within the grace (1 s) at a graph check (0.25 s).
    probe.spin_until(lambda: False, 2.0)
    diag = probe.last()
    versions = {row[COMMAND_INFO_GAIN_VERSION] for row in probe.records}
    print(f'{diag["gains_rejected"]} of {ROGUE_RUNS} rogue gains reached the controller')
    record('rogue gain, publisher gone within 20 ms', tried=ROGUE_RUNS,
           arrived=int(diag['gains_rejected']), applied=int(diag['gains_accepted']),
           foreign_commands=sum(row[COMMAND_INFO_GAIN_VERSION] != 0.0 for row in probe.records),
           commands=len(probe.records), fault=diag['fault'])
    assert diag['gains_accepted'] == '0' and diag['gain_version'] == '0', diag
    assert versions == {0.0}, versions
    assert int(diag['gains_rejected']) >= 1, diag  # else the test has shown nothing
    assert diag['fault'] == 'none', diag['fault_reason']


# Serial: balancing beside a 2 kHz flood needs the CPU (it fell once in the parallel part,
# load 6, the plant's states crowded out); what it asserts is not timing but it needs time.
@pytest.mark.serial
def test_states_of_other_writers_and_forged_stamps_are_never_answered(
        start_node: Callable[..., NodeProcess], ros_node: Node) -> None:
    """Items 4 and 5: a 1 kHz publisher running at controller start, 4.4 kHz, forged stamps."""
    probe = Probe(ros_node)
    rogue = ros_node.create_publisher(JointState, JOINT_STATES_TOPIC, 10)
    sent: set[tuple[float, float]] = set()   # (stamp, theta) of every state this test sent

    def send(msg: JointState, theta: float) -> None:
        sent.add((round(stamp_of(msg), 9), theta))
        rogue.publish(msg)

    def plausible() -> None:
        """Return the plant's newest state, 0.01 rad off, stamped one period later: on its grid."""
        msg = probe.plant[-1]
        theta = msg.position[1] + 0.01
        send(JointState(header=msg.header.__class__(stamp=stamped(stamp_of(msg) + PERIOD)),
                        name=list(msg.name), position=[msg.position[0], theta],
                        velocity=list(msg.velocity)), theta)

    def publish_at(rate_hz: float, seconds: float, make: Callable[[], None]) -> float:
        began, count = time.monotonic(), 0
        while time.monotonic() - began < seconds:
            due = int((time.monotonic() - began) * rate_hz) - count
            for _ in range(max(due, 0)):
                make()
            count += max(due, 0)
            probe.spin_until(lambda: False, 0.002)
        return count / (time.monotonic() - began)

    start_node('plant', '--ros-args', '-p', 'initial_state:=[0.0, 0.0, 0.02, 0.0]')
    assert probe.spin_until(lambda: len(probe.plant) > 10, START_TIMEOUT)
    publish_at(EARLY_HZ, 1.0, plausible)  # already running when the controller starts
    controller = start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2',
                            '-p', 'publish_command_info:=true')
    started = time.monotonic()
    while not probe.records and time.monotonic() - started < START_TIMEOUT:
        publish_at(EARLY_HZ, 0.1, plausible)
    early = publish_at(EARLY_HZ, PHASE_S, plausible)
    fast = publish_at(FAST_HZ, PHASE_S, plausible)

    def forged() -> list[JointState]:
        """Issue 21 item 4's forged states, 0.3 rad, from the plant's newest one."""
        msg = probe.plant[-1]
        now = stamp_of(msg)
        x = msg.position[0]
        names = list(JOINT_NAMES)
        by_stamp = [JointState(header=msg.header.__class__(stamp=stamped(stamp)), name=names,
                               position=[x, 0.3], velocity=[0.0, 0.0])
                    for stamp in (0.0, now - 5.0, now - 0.2, 1e9, now + PERIOD)]
        by_stamp.append(JointState(header=msg.header.__class__(stamp=Time(sec=-1)),
                                   name=names, position=[x, 0.3], velocity=[0.0, 0.0]))
        jump = JointState(header=msg.header.__class__(stamp=stamped(now + 6 * PERIOD)),
                          name=names, position=[x, 0.45], velocity=[0.0, 0.0])
        duplicate = JointState(header=msg.header.__class__(stamp=stamped(now + PERIOD)),
                               name=[CART_JOINT, PENDULUM_JOINT, PENDULUM_JOINT],
                               position=[x, 0.3, msg.position[1]], velocity=[0.0] * 3)
        return [*by_stamp, jump, duplicate]

    for _ in range(40):
        for msg in forged():
            send(msg, msg.position[1])
        probe.spin_until(lambda: False, 0.02)
    probe.spin_until(lambda: False, 1.0)  # records of states still on their way
    theta = COMMAND_INFO_INDEX['theta']
    answered = [row for row in probe.records
                if (round(row[COMMAND_INFO_STAMP], 9), row[theta]) in sent]
    diag = probe.last()
    dropped = {cause: diag[key] for cause, key in DIAG_STATES_DROPPED.items()}
    print(f'{len(sent)} states sent (at {early:.0f} and {fast:.0f} msg/s), '
          f'{len(probe.records)} commands; dropped {dropped}')
    record('other writers and forged stamps', sent=len(sent), early_hz=round(early),
           fast_hz=round(fast), answered=len(answered), commands=len(probe.records),
           dropped=dropped, fault=diag['fault'])
    assert answered == [], answered[:5]
    assert len(probe.records) > 500, (len(probe.records), controller.output()[-2000:])
    # Whether the robot stays up beside a 4.4 kHz flood is a matter of CPU, not of the checks:
    # each message costs the executor ~0.15 ms, so the flood takes most of a core, and on 2
    # cores the plant's states are crowded out of the controller's queue now and then
    # (docs/security.md, Floods; it fell in 2 of 4 runs at load 2). The fault is recorded for
    # make reliability; what must hold is that no forged state was ever answered.
    assert int(dropped['foreign_publisher']) + int(dropped['unidentified_publisher']) > 1000
    assert diag['foreign_state_publishers'] != 'none'


@pytest.mark.serial
def test_huge_gains_at_5_hz_neither_grow_the_log_nor_starve_the_loop(
        start_node: Callable[..., NodeProcess], ros_node: Node) -> None:
    """Item 6: a 1e6-element gain at 5 Hz: one bounded log line per cause per 5 s."""
    probe = Probe(ros_node)
    controller = start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.2')
    start_node('plant', '--ros-args', '-p', 'initial_state:=[0.0, 0.0, 0.02, 0.0]')
    assert probe.spin_until(
        lambda: int(probe.last().get('states_received', '0')) > 200, START_TIMEOUT)
    publisher = ros_node.create_publisher(Float64MultiArray, GAIN_TOPIC, LATCHED_QOS)
    assert probe.spin_until(lambda: publisher.get_subscription_count() > 0, EVENT_TIMEOUT)
    huge = Float64MultiArray(data=[0.5] * HUGE_GAIN)
    log_before = len(controller.output())
    received_before = int(probe.last()['states_received'])
    plant_before = len(probe.plant)
    began = time.monotonic()
    for _ in range(int(HUGE_GAIN_HZ * HUGE_GAIN_S)):
        publisher.publish(huge)
        probe.spin_until(lambda: False, 1.0 / HUGE_GAIN_HZ)
    elapsed = time.monotonic() - began
    assert probe.spin_until(lambda: int(probe.last()['gains_rejected']) > 0, EVENT_TIMEOUT)
    diag = probe.last()
    grown = len(controller.output()) - log_before
    rate = (int(diag['states_received']) - received_before) / elapsed
    plant_rate = (len(probe.plant) - plant_before) / elapsed  # what this loaded machine gave
    lines = [line for line in controller.output().splitlines() if 'refused gain' in line]
    print(f'{diag["gains_rejected"]} huge gains refused; log +{grown} bytes; '
          f'{rate:.0f} states/s taken meanwhile ({plant_rate:.0f}/s reached this test)')
    record('huge gains at 5 Hz', tried=int(HUGE_GAIN_HZ * HUGE_GAIN_S),
           refused=int(diag['gains_rejected']), log_bytes=grown, log_lines=len(lines),
           states_per_s=round(rate), plant_states_per_s=round(plant_rate), fault=diag['fault'])
    assert grown < 10_000 and len(lines) <= 3 and all(len(line) < 400 for line in lines), (
        grown, lines[:3])
    # Not starved (the issue: 584 states in 13 s, a fifth of the plant's): the controller
    # takes at least half as many states as reach this test's own subscription meanwhile.
    assert rate > 0.5 * plant_rate, (rate, plant_rate)
    assert diag['fault'] == 'none', diag['fault_reason']
