"""
plant + controller + record as processes (lockstep, tilted 0.1 rad), then analyze the bag.

The settling time in the report must match the one computed from the plant's state as this
test's own subscriber saw it, within one sample (5 ms). The test finds the start of control
in the plant's own stream, without timestamps: the plant holds its initial state until the
first command, so control starts at the last state equal to the first one.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ipc_control.analysis import metrics
from ipc_lmi.contract import DIAG_COMMAND_READERS, DIAG_STATE_READERS
from ipc_lmi.ros.wire import RECORD_STREAM_QOS
from node_process import ReaderCounts, run_executable, set_pause_at, spin_until, wait_until
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros

SAMPLE_S = 0.005
THETA0 = 0.1
CONTROLLED_SIM_S = 8.0
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 90.0
QOS = RECORD_STREAM_QOS  # a deep reader, like the recorder
# Readers each writer must have matched before the run: the recorder, this test and the
# controller read joint_states; the recorder, this test and the plant read motor_voltage.
MATCH_KEYS = {DIAG_STATE_READERS: 3, DIAG_COMMAND_READERS: 3}


class Observer:
    """The test's own view of the plant: states (stamp, x, theta), and how many commands."""

    def __init__(self, node: Any) -> None:
        self.states: list[tuple[float, float, float]] = []
        self.commands = 0
        node.create_subscription(JointState, 'joint_states', self._on_state, QOS)
        node.create_subscription(Float64, 'motor_voltage', self._on_command, QOS)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        names = list(msg.name)
        self.states.append((stamp, msg.position[names.index('cart_joint')],
                            msg.position[names.index('pendulum_joint')]))

    def _on_command(self, msg: Float64) -> None:
        self.commands += 1

    def control_start(self) -> int | None:
        """Index of the last held state: the state the first command answered."""
        held = self.states[0][1:] if self.states else None
        for i, state in enumerate(self.states):
            if state[1:] != held:
                return i - 1
        return None

    def controlled_for(self) -> float:
        start = self.control_start()
        return 0.0 if start is None else self.states[-1][0] - self.states[start][0]


def test_settling_time_from_the_bag_matches_the_plant(tmp_path: Path, start_node: Any,
                                                      ros_node: Any) -> None:
    observer = Observer(ros_node)
    bag = tmp_path / 'bag'
    record = start_node('record', '--output', str(bag))
    assert record.wait_for_output('record: recording', START_TIMEOUT_S)
    # The plant starts paused before its first state, and the run starts only once every
    # writer has matched its readers: in lockstep the 8 s run takes well under a second of
    # wall time, less than discovery may take under load (a bag without motor_voltage once).
    readers = ReaderCounts(ros_node, MATCH_KEYS)
    plant = start_node('plant', '--ros-args', '-p', 'lockstep:=true', '-p', 'pause_at:=0.0',
                       '-p', f'initial_state:=[0.0, 0.0, {THETA0}, 0.0]')
    controller = start_node('controller', '--ros-args', '-p', 'lockstep:=true',
                            '-p', 'diagnostics_period:=0.2')
    assert spin_until(ros_node, readers.matched, START_TIMEOUT_S), (
        f'readers {readers.counts}: ' + controller.output()[-2000:] + plant.output()[-2000:])
    set_pause_at(ros_node, -1.0, START_TIMEOUT_S)
    assert spin_until(ros_node, lambda: observer.controlled_for() >= CONTROLLED_SIM_S,
                      RUN_TIMEOUT_S), controller.output()
    # The plant stops first, so no state comes after the last command.
    assert plant.stop() == 0
    spin_until(ros_node, lambda: False, 1.0)
    controller.stop()
    assert record.stop() == 0
    assert wait_until(lambda: (bag / 'metadata.yaml').exists(), 5.0)

    result = run_executable('analyze', [str(bag), '--out', str(tmp_path / 'report')],
                            timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / 'report' / 'report.json').read_text())
    seg = report['segments'][0]
    assert seg['kind'] == 'tilt_recovery'
    m = seg['metrics']

    # The plant's own states from the start of control on, as this test received them.
    states = np.array(observer.states)[observer.control_start():]
    t = states[:, 0] - states[0, 0]
    keep = np.concatenate([[True], np.diff(t) > 0])
    own = metrics.tilt_recovery(t[keep], states[keep, 1], states[keep, 2], 0.0)
    assert own.settling_time_s is not None
    print(f'settling time: bag {m["settling_time_s"]:.4f} s, own subscriber '
          f'{own.settling_time_s:.4f} s')
    # The two may place the start of control one 5 ms sample apart: the settling time moves
    # by that sample, the initial tilt by the first period's change (0.74 mrad = 0.042 deg
    # from 0.1 rad), hence 0.05 deg; the overshoot peak is the same sample in both.
    assert m['settling_time_s'] == pytest.approx(own.settling_time_s, abs=SAMPLE_S)
    assert m['initial_theta_deg'] == pytest.approx(own.initial_theta_deg, abs=0.05)
    assert m['overshoot_deg'] == pytest.approx(own.overshoot_deg, abs=0.05)
    assert [row['result'] for row in seg['spec_table']] == ['pass', 'pass', 'pass']
