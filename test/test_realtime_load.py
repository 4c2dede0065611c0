"""
Real time under load: plant and controller on the wall clock keep the robot up.

Two CPU-bound processes run beside them (`python3 -c 'while True: pass'` twice, normal
priority).

The plant slips instead of integrating a backlog when it falls behind (docs/plant.md), so a
busy machine costs sim time, not balance. The test asserts behaviour with honest margins (no
fault, bounded tilt, the plant kept answering); the timing figures belong to the benchmark
(`python -m bench.bench_controller`).
"""
from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable, Iterator

from diagnostic_msgs.msg import DiagnosticArray
from ipc_lmi.contract import CONTROLLER_NODE, status_node
from node_process import NodeProcess
import pytest
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]

THETA0 = 0.1
RUN_S = 20.0              # wall s of balancing under load (issue 11 asks for at least 20 s)
START_TIMEOUT = 60.0      # wall s for the processes to come up on a loaded machine
# After the recovery from 0.1 rad (settling about 2.4 s on the nominal loop), a balanced robot
# stays within a few hundredths of a radian; 0.2 rad is far from that and far from the
# controller's 0.5 rad fault limit, so it separates "balanced" from "falling" with margin.
SETTLE_S = 5.0
MAX_TILT_AFTER_SETTLE = 0.2


@pytest.fixture
def busy_loops() -> Iterator[list[subprocess.Popen]]:
    """Two CPU-bound processes at normal priority, ended by PID when the test ends."""
    loops = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    try:
        yield loops
    finally:
        for proc in loops:
            proc.kill()
            proc.wait(timeout=10)


def test_real_time_balance_holds_beside_two_busy_loops(
        start_node: Callable[..., NodeProcess], ros_node: Node,
        busy_loops: list[subprocess.Popen]) -> None:
    states: list[tuple[float, float]] = []      # (plant stamp, theta)
    faults: list[str] = []

    def on_state(msg: JointState) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        states.append((stamp, msg.position[1]))

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            controller = status_node(status.name)[1] == CONTROLLER_NODE
            if controller and values.get('fault', 'none') != 'none':
                faults.append(values.get('fault_reason', values['fault']))

    ros_node.create_subscription(JointState, 'joint_states', on_state, 100)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
    start_node('controller', '--ros-args', '-p', 'diagnostics_period:=0.5')
    plant = start_node('plant', '--ros-args', '-p', 'real_time_factor:=1.0',
                       '-p', f'initial_state:=[0.0, 0.0, {THETA0}, 0.0]')
    end = time.monotonic() + START_TIMEOUT
    while not states and time.monotonic() < end:
        rclpy.spin_once(ros_node, timeout_sec=0.05)
    assert states, f'no joint_states within {START_TIMEOUT} s:\n{plant.output()[-2000:]}'
    end = time.monotonic() + RUN_S
    while time.monotonic() < end:
        rclpy.spin_once(ros_node, timeout_sec=0.05)
    assert all(proc.poll() is None for proc in busy_loops), 'a busy loop ended early'
    assert not faults, f'controller faulted under load: {faults[0]}'
    start = states[0][0]
    settled = [abs(theta) for stamp, theta in states if stamp - start > SETTLE_S]
    assert settled, 'the plant did not get past the settling time: no sim time advanced'
    assert max(settled) < MAX_TILT_AFTER_SETTLE, (
        f'tilt {max(settled):.3f} rad after {SETTLE_S} s under load: not balanced')
