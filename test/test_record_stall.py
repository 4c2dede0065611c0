"""
A recorder stopped (SIGSTOP, then SIGCONT) loses nothing: 1.5 s in lockstep, 2 s in real time.

The recorded streams are published and recorded with a history of ``RECORDED_DEPTH`` (10000)
samples (docs/recording.md, "How much a stall may last"): 50 s at 200 Hz in real time, about
5 s at the fastest lockstep pace seen here (a stalled recorder frees the CPU, and the loop then
runs at up to about 1900 states a second). The test stops the recorder process mid-run, checks
that the plant went on meanwhile (so the stall was real), and that the analysis finds no gap in the
bag after the first recorded state. (What happens before the first recorded state is DDS
matching, not the stall.)
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.analysis.report import analyse
from ipc_control.bag.reader import read_bag
from ipc_lmi.contract import (
    DIAG_COMMAND_READERS, DIAG_INFO_READERS, DIAG_STATE_READERS, DIAGNOSTICS_TOPIC, RECORD_NODE)
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, RECORD_STREAM_QOS
from node_process import wait_until
import pytest
import rclpy
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# Wall s the recorder is stopped (the issue asks for at least 1 s). Lockstep runs at about
# 800-1900 states a second here: 10000 / 1900 = 5 s is what its history covers.
STALL_S = {True: 1.5, False: 2.0}
START_TIMEOUT_S = 60.0
# Plant time that must pass during the stall, so that it stopped the recorder for at least 1 s
# of the run (real time: the plant's pace, less what this test's own subscriber lags behind
# on a loaded machine; lockstep runs faster than real time when it can).
MIN_PLANT_ADVANCE_S = {True: 1.0, False: 1.0}
# Wall s the stall may last in all: 4 s of lockstep at 1900 states/s is 7600 samples, within
# the 10000 of history.
STALL_CAP_S = 4.0


# Wall s for the last samples a stopped plant's final state caused to reach the recorder before
# the controller goes (a writer destroyed with samples in flight loses them: not a stall).
DRAIN_S = 1.0
# The stall must fall inside the recording: the test waits until the recorder's node reads
# joint_states in the graph and the plant counts every reader the graph has.


class Latest:
    """The newest plant stamp on joint_states, and the controller's matched readers."""

    def __init__(self, node: Any) -> None:
        self.stamp: float | None = None
        self.controller_readers: dict[str, int] = {}
        self.state_readers = 0
        node.create_subscription(JointState, 'joint_states', self._on_state, RECORD_STREAM_QOS)
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)

    def _on_state(self, msg: JointState) -> None:
        self.stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if DIAG_STATE_READERS in values:
                self.state_readers = int(values[DIAG_STATE_READERS])
            if DIAG_COMMAND_READERS in values:
                self.controller_readers = {key: int(values[key]) for key in (
                    DIAG_COMMAND_READERS, DIAG_INFO_READERS) if key in values}

    def recorder_matched(self) -> bool:
        """Return True once the controller reports a reader on motor_voltage and command_info."""
        return (self.controller_readers.get(DIAG_COMMAND_READERS, 0) >= 1
                and self.controller_readers.get(DIAG_INFO_READERS, 0) >= 1)


def spin_for(node: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)


@pytest.mark.parametrize('lockstep', [True, False], ids=['lockstep', 'real_time'])
def test_a_stopped_recorder_loses_nothing(
        tmp_path: Path, start_node: Any, ros_node: Any, lockstep: bool) -> None:
    latest = Latest(ros_node)
    mode = f'lockstep:={str(lockstep).lower()}'
    record = start_node('record', '--output', str(tmp_path / 'bag'))
    assert record.wait_for_output('record: recording', START_TIMEOUT_S), record.output()
    controller = start_node('controller', '--ros-args', '-p', mode,
                            '-p', 'publish_command_info:=true', '-p', 'diagnostics_period:=0.2')
    # The first command answers the first state: the recorder must already read both of the
    # controller's streams, or one of them starts a sample later (DDS matching, not a stall).
    assert wait_until(lambda: (spin_for(ros_node, 0.05), latest.recorder_matched())[1],
                      START_TIMEOUT_S), controller.output()
    plant = start_node('plant', '--ros-args', '-p', mode,
                       '-p', 'initial_state:=[0.0, 0.0, 0.05, 0.0]')

    def recording_states() -> bool:
        spin_for(ros_node, 0.05)
        readers = ros_node.get_subscriptions_info_by_topic('/joint_states')
        return (latest.stamp is not None and latest.stamp > 2.0
                and any(info.node_name == RECORD_NODE for info in readers)
                and latest.state_readers >= len(readers))

    assert wait_until(recording_states, START_TIMEOUT_S), plant.output()
    before = latest.stamp
    os.kill(record.pid, signal.SIGSTOP)
    try:
        spin_for(ros_node, STALL_S[lockstep])
        # A loaded machine runs the plant slower: stay stopped until it advanced enough, within
        # the history the recorder's readers keep (at most STALL_CAP_S of the fastest rate).
        wait_until(lambda: (spin_for(ros_node, 0.05),
                            latest.stamp - before >= MIN_PLANT_ADVANCE_S[lockstep])[1],
                   STALL_CAP_S - STALL_S[lockstep])
        during = latest.stamp - before
    finally:
        os.kill(record.pid, signal.SIGCONT)
    spin_for(ros_node, 2.0)
    assert during >= MIN_PLANT_ADVANCE_S[lockstep], during
    assert plant.stop() == 0
    spin_for(ros_node, DRAIN_S)
    controller.stop()
    assert record.stop() == 0, record.output()
    bag = read_bag(tmp_path / 'bag', progress=False)
    recording = analyse(bag).recording
    after_start = [g for g in recording.gaps if g.end_s > 0.0]
    counts = {c.stream: c.samples for c in recording.streams}
    print(f'plant time during the {STALL_S[lockstep]} s stall: {during:.2f} s; samples {counts}; '
          f'gaps: {after_start}')
    if lockstep:
        assert not after_start, after_start
    else:
        # A timed controller skips states on a loaded machine (its command_info then has gaps
        # of its own making, several states long); the plant's stream is on a fixed grid and
        # must be complete.
        assert not [g for g in after_start if g.stream == '/joint_states'], after_start


# Short recorder stops in a row: each one must leave the lockstep loop running. Over shared
# memory a writer waits for a stopped reader's port lock; the loop froze in 7 of 200 stops of
# 0.25 s that way (config/fastdds.xml): 40 stops catch that with a chance of 3 in 4.
SHORT_STOPS = 40
SHORT_STOP_S = 0.25
# Plant time a short stop must see pass: two states (frozen, it saw none in 0.25 s of wall).
MIN_SHORT_ADVANCE_S = 0.01


def test_short_recorder_stops_never_freeze_the_loop(
        tmp_path: Path, start_node: Any, ros_node: Any) -> None:
    latest = Latest(ros_node)
    record = start_node('record', '--output', str(tmp_path / 'bag'))
    assert record.wait_for_output('record: recording', START_TIMEOUT_S), record.output()
    controller = start_node('controller', '--ros-args', '-p', 'lockstep:=true',
                            '-p', 'publish_command_info:=true')
    plant = start_node('plant', '--ros-args', '-p', 'lockstep:=true',
                       '-p', 'initial_state:=[0.0, 0.0, 0.05, 0.0]')
    assert wait_until(lambda: (spin_for(ros_node, 0.05), latest.stamp is not None
                               and latest.stamp > 1.0)[1], START_TIMEOUT_S), plant.output()
    advances = []
    for _ in range(SHORT_STOPS):
        before = latest.stamp
        os.kill(record.pid, signal.SIGSTOP)
        try:
            spin_for(ros_node, SHORT_STOP_S)
            advances.append(latest.stamp - before)
        finally:
            os.kill(record.pid, signal.SIGCONT)
        spin_for(ros_node, 0.3)
    print(f'plant time per {SHORT_STOP_S} s stop: min {min(advances):.3f} s, '
          f'max {max(advances):.3f} s')
    assert min(advances) >= MIN_SHORT_ADVANCE_S, advances
    assert plant.stop() == 0
    controller.stop()
    assert record.stop() == 0, record.output()
