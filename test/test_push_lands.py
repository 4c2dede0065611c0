"""
The README's push lands every time while the recorder runs: 10 of 10.

``ros2 topic pub --once`` publishes once the number of readers ``-w`` names has matched; with
the recorder beside the plant, ``disturbance`` has two, and with ``-w 1`` the plant missed
pushes the recorder took. The test runs the README's own line (``source env.sh; ros2 ...``,
the stand-in, which waits as the real CLI does) ten times against plant, controller, gain
service and recorder, with a small force, and reads the plant's own count on /diagnostics.
"""
from __future__ import annotations

from pathlib import Path
import re
import subprocess
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from ipc_lmi.contract import DIAG_DISTURBANCES, DIAGNOSTICS_TOPIC
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS
from node_process import ros_env, spin_until
import pytest

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
PUSHES = 10
FORCE = 0.5              # N: the robot stays up (the README's 30 N knocks it over)
START_TIMEOUT = 60.0     # wall s for a node to come up on a loaded machine
COMMAND_TIMEOUT = 120.0  # wall s for one ros2 command
COUNT_TIMEOUT = 30.0     # wall s for the plant's next /diagnostics to show the count


def readme_push() -> str:
    """Return the README's push line, without its comment."""
    text = (ROOT / 'README.md').read_text()
    line = next(line for line in text.splitlines()
                if line.startswith('ros2 topic pub --once') and '/disturbance' in line)
    return line.split('  #')[0].strip()


def test_the_readme_push_waits_for_plant_and_recorder() -> None:
    assert ' -w 2 ' in readme_push()


def test_readme_push_lands_ten_of_ten_with_the_recorder_running(
        start_node, ros_node, tmp_path: Path) -> None:
    config = ROOT / 'config'
    policy = ('--params-file', str(config / 'gain_policy.yaml'))
    record = start_node('record', '--output', str(tmp_path / 'bag'))
    plant = start_node('plant', '--ros-args', '--params-file', str(config / 'plant.yaml'))
    gain = start_node('gain_service', '--ros-args', *policy, '--params-file',
                      str(config / 'gain_service.yaml'), '-p', "persist_file:=''")
    controller = start_node('controller', '--ros-args', *policy, '--params-file',
                            str(config / 'controller.yaml'))
    for proc, text in ((record, 'recording'), (plant, 'plant ready'),
                       (gain, 'initial design'), (controller, 'applied gain version 1')):
        assert proc.wait_for_output(text, START_TIMEOUT), proc.output()[-2000:]
    counts: list[int] = []

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith('plant: simulation'):
                values = {kv.key: kv.value for kv in status.values}
                counts.append(int(values[DIAG_DISTURBANCES]))
    ros_node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                                 DIAGNOSTICS_QOS)
    assert spin_until(ros_node, lambda: counts, START_TIMEOUT)
    assert counts[-1] == 0

    command = re.sub(r'x: [-0-9.]+', f'x: {FORCE}', readme_push())
    env = ros_env()
    for push in range(PUSHES):
        done = subprocess.run(['bash', '-c', f'source ./env.sh >/dev/null && {command}'],
                              cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=COMMAND_TIMEOUT)
        assert done.returncode == 0, (push, done.stdout, done.stderr)
        assert 'publishing #1: geometry_msgs.msg.Wrench' in done.stdout
    assert spin_until(ros_node, lambda: counts[-1] >= PUSHES, COUNT_TIMEOUT), counts[-5:]
    spin_until(ros_node, lambda: False, 1.5)   # one more report: no late extra push either
    assert counts[-1] == PUSHES, counts[-5:]
    assert plant.alive() and record.alive()
