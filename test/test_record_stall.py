"""
A recorder stopped (SIGSTOP, then SIGCONT) loses nothing: 1.5 s in lockstep, 2 s in real time.

The recorded streams are published and recorded with a history of ``RECORDED_DEPTH`` (2000)
samples (docs/recording.md, "How much a stall may last"): 10 s at 200 Hz in real time, about
2.5 s at a lockstep run's pace here. The test stops the recorder process mid-run, checks that the
plant went on meanwhile (so the stall was real), and that the analysis finds no gap in the
bag after the first recorded state. (What happens before the first recorded state is DDS
matching, not the stall.)
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import time
from typing import Any

from ipc_control.analysis import segments
from ipc_control.bag.reader import read_bag
from ipc_lmi.ros_common import RECORD_STREAM_QOS
from node_process import wait_until
import pytest
import rclpy
from sensor_msgs.msg import JointState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# Wall s the recorder is stopped (the issue asks for at least 1 s). Lockstep runs at about
# 800 states a second here: 2000 / 800 = 2.5 s is what its history covers.
STALL_S = {True: 1.5, False: 2.0}
START_TIMEOUT_S = 60.0
# Plant time that must pass during the stall, so that it stopped the recorder for at least 1 s
# of the run (real time: the plant's pace, less what this test's own subscriber lags behind
# on a loaded machine; lockstep runs faster than real time when it can).
MIN_PLANT_ADVANCE_S = {True: 1.0, False: 1.0}


class Latest:
    """The newest plant stamp this test has seen on joint_states."""

    def __init__(self, node: Any) -> None:
        self.stamp: float | None = None
        node.create_subscription(JointState, 'joint_states', self._on_state, RECORD_STREAM_QOS)

    def _on_state(self, msg: JointState) -> None:
        self.stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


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
                            '-p', 'publish_command_info:=true')
    plant = start_node('plant', '--ros-args', '-p', mode,
                       '-p', 'initial_state:=[0.0, 0.0, 0.05, 0.0]')
    assert wait_until(lambda: (spin_for(ros_node, 0.05), latest.stamp is not None
                               and latest.stamp > 2.0)[1], START_TIMEOUT_S), plant.output()
    before = latest.stamp
    os.kill(record.pid, signal.SIGSTOP)
    try:
        spin_for(ros_node, STALL_S[lockstep])
        during = latest.stamp - before
    finally:
        os.kill(record.pid, signal.SIGCONT)
    spin_for(ros_node, 2.0)
    assert during >= MIN_PLANT_ADVANCE_S[lockstep], during
    assert plant.stop() == 0
    controller.stop()
    assert record.stop() == 0, record.output()
    bag = read_bag(tmp_path / 'bag', progress=False)
    report = segments.analyse(bag)
    after_start = [g for g in report['recording']['gaps'] if g['end_s'] > 0.0]
    counts = {c['stream']: c['samples'] for c in report['recording']['streams']}
    print(f'plant time during the {STALL_S[lockstep]} s stall: {during:.2f} s; samples {counts}; '
          f'gaps: {after_start}')
    if lockstep:
        assert not after_start, after_start
    else:
        # A timed controller skips states on a loaded machine (its command_info then has gaps
        # of its own making, several states long); the plant's stream is on a fixed grid and
        # must be complete.
        assert not [g for g in after_start if g['stream'] == '/joint_states'], after_start
