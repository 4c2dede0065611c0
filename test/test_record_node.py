"""The record executable as a process: every message on SIGINT/SIGTERM, bounded loss on SIGKILL."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import shutil
import signal
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ipc_lmi.ros.wire import LATCHED_QOS, PLANT_STATE_QOS
from node_process import run_executable, wait_until
import pytest
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
import yaml

pytestmark = pytest.mark.ros

RATE_HZ = 200.0
PERIOD_NS = 5_000_000
DIAGNOSTICS_EVERY = 100
# Delivery of what was published before the stop signal, on a loaded 2-core machine.
SETTLE_S = 1.5
MATCH_TIMEOUT_S = 20.0
START_TIMEOUT_S = 30.0
# The bound on what a SIGKILL may lose.
MAX_LOSS_S = 1.0
# Publish as the plant and the gain service do.
STREAM_QOS = PLANT_STATE_QOS


@dataclass
class Publishers:
    """The default topics, published from the test's own node like plant + controller."""

    node: Any
    sent: dict[str, int] = field(default_factory=dict)
    sent_at: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.state = self.node.create_publisher(JointState, 'joint_states', STREAM_QOS)
        self.voltage = self.node.create_publisher(Float64, 'motor_voltage', STREAM_QOS)
        self.gain = self.node.create_publisher(Float64MultiArray, 'gain', LATCHED_QOS)
        self.diagnostics = self.node.create_publisher(DiagnosticArray, '/diagnostics',
                                                      STREAM_QOS)
        self.gain.publish(Float64MultiArray(data=[10.0, 16.56, 64.57, 9.28]))
        self.sent = {'/joint_states': 0, '/motor_voltage': 0, '/gain': 1, '/diagnostics': 0}

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0
                   for p in (self.state, self.voltage, self.gain, self.diagnostics))

    def publish(self, seconds: float, stop_after: float | None = None,
                on_stop: Any = None) -> None:
        """Publish at 200 Hz; after ``stop_after`` s call ``on_stop`` and stop."""
        start = time.monotonic()
        for _ in range(int(seconds * RATE_HZ)):
            k = self.sent['/joint_states']
            msg = JointState(name=['cart_joint', 'pendulum_joint'], position=[float(k), 0.1],
                             velocity=[0.0, 0.0], effort=[0.0, 0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, 10**9)
            self.state.publish(msg)
            self.voltage.publish(Float64(data=float(k)))
            self.sent_at.append(time.monotonic())
            self.sent['/joint_states'] += 1
            self.sent['/motor_voltage'] += 1
            if k % DIAGNOSTICS_EVERY == 0:
                status = DiagnosticStatus(name='test', values=[KeyValue(key='k', value=str(k))])
                self.diagnostics.publish(DiagnosticArray(status=[status]))
                self.sent['/diagnostics'] += 1
            if stop_after is not None and self.sent_at[-1] - start >= stop_after:
                on_stop()
                return
            time.sleep(max(0.0, start + (k + 1) / RATE_HZ - time.monotonic()))


def start_recorder(start_node: Any, ros_node: Any, bag: Path, *args: str) -> tuple[Any, Any]:
    pubs = Publishers(ros_node)
    proc = start_node('record', '--output', str(bag), *args)
    assert proc.wait_for_output('record: recording', START_TIMEOUT_S), proc.output()
    assert wait_until(pubs.matched, MATCH_TIMEOUT_S), 'record never subscribed'
    time.sleep(0.5)  # the recorder's side of the match completes a little later
    return proc, pubs


def bag_counts(bag: Path) -> tuple[dict[str, int], list[int]]:
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        conn = next(c for c in reader.connections if c.topic == '/joint_states')
        indices = [int(reader.deserialize(raw, conn.msgtype).position[0])
                   for _, _, raw in reader.messages(connections=[conn])]
    return counts, indices


@pytest.mark.parametrize('storage, sig', [('mcap', signal.SIGINT),
                                          ('sqlite3', signal.SIGTERM)])
def test_every_message_is_in_the_bag_after_a_clean_stop(
        tmp_path: Path, start_node: Any, ros_node: Any, storage: str, sig: int) -> None:
    bag = tmp_path / 'bag'
    proc, pubs = start_recorder(start_node, ros_node, bag, '--storage', storage)
    pubs.publish(3.0)
    time.sleep(SETTLE_S)
    code = proc.stop(sig)
    output = proc.log_path.read_text()
    assert code == 0, output
    counts, indices = bag_counts(bag)
    assert counts == pubs.sent, output
    assert indices == list(range(pubs.sent['/joint_states']))
    assert 'Traceback' not in output
    assert f'/joint_states {pubs.sent["/joint_states"]}' in output
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == storage
    topics = {t['topic_metadata']['name']: t['topic_metadata']
              for t in info['topics_with_message_count']}
    assert topics['/gain']['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert topics['/joint_states']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert topics['/joint_states']['type_description_hash'].startswith('RIHS01_')
    assert info['custom_data']['receive_clock'] == 'wall time (middleware arrival stamp)'


# Serial: a wall-clock bound (flush every 0.5 s, loss <= 1 s); beside the parallel tests and two
# busy loops the recorder's flush timer was once late enough to lose 1.02 s.
@pytest.mark.serial
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_loses_at_most_one_second(tmp_path: Path, start_node: Any, ros_node: Any,
                                          storage: str) -> None:
    bag = tmp_path / 'bag'
    proc, pubs = start_recorder(start_node, ros_node, bag, '--storage', storage)
    killed_at: list[float] = []

    def kill() -> None:
        proc.popen.send_signal(signal.SIGKILL)
        killed_at.append(time.monotonic())

    pubs.publish(5.0, stop_after=3.3, on_stop=kill)
    proc.popen.wait(timeout=10)
    result = run_executable('record', ['recover', str(bag)], timeout=60)
    assert result.returncode == 0, result.stderr
    counts, indices = bag_counts(bag)
    assert indices == list(range(len(indices))), 'a message in the middle is missing'
    last = indices[-1]
    loss_s = killed_at[0] - pubs.sent_at[last]
    lost = pubs.sent['/joint_states'] - len(indices)
    print(f'SIGKILL loss ({storage}): {loss_s:.3f} s, {lost} of '
          f'{pubs.sent["/joint_states"]} joint_states')
    assert loss_s <= MAX_LOSS_S
    assert counts['/gain'] == 1


def test_recover_of_a_missing_bag_is_refused(tmp_path: Path) -> None:
    result = run_executable('record', ['recover', str(tmp_path / 'missing')], timeout=60)
    assert result.returncode == 1 and 'Traceback' not in result.stderr
    assert result.stderr.startswith('record recover: error:')


def test_existing_output_is_refused(tmp_path: Path, start_node: Any) -> None:
    (tmp_path / 'bag').mkdir()
    proc = start_node('record', '--output', str(tmp_path / 'bag'))
    assert wait_until(lambda: not proc.alive(), START_TIMEOUT_S)
    assert proc.stop() == 1
    output = proc.log_path.read_text()
    assert 'exists already' in output and 'Traceback' not in output


def test_a_bag_that_cannot_be_finished_exits_non_zero(tmp_path: Path, start_node: Any) -> None:
    """The failed-close path: the bag's folder vanished under the recorder, so SIGINT -> 1."""
    bag = tmp_path / 'bag'
    proc = start_node('record', '--output', str(bag))
    assert proc.wait_for_output('record: recording', START_TIMEOUT_S), proc.output()
    shutil.rmtree(bag)
    assert proc.stop() == 1
    output = proc.log_path.read_text()
    assert 'cannot finish bag' in output and 'Traceback' not in output, output
