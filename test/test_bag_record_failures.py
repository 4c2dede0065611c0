"""Recorder failures end cleanly: a full disk, a file-size limit, names the file system refuses."""
from __future__ import annotations

import errno
from pathlib import Path
import resource
import signal
import subprocess
import sys
import time
from typing import Any

from bag_fixtures import float64_cdr, joint_state_cdr
from ipc_control.bag.reader import read_bag
from ipc_control.bag.recovery import recover
from ipc_control.bag.writer import BagRecorder
from ipc_control.demo.processes import executable, ros_env
from ipc_lmi.errors import BagError
from ipc_lmi.ros.wire import PLANT_STATE_QOS
from node_process import wait_until
import pytest
import rclpy
from sensor_msgs.msg import JointState

PERIOD_NS = 5_000_000


def open_recorder(path: Path) -> BagRecorder:
    recorder = BagRecorder(path, 'mcap')
    recorder.create()
    recorder.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [])
    recorder.add_topic('/motor_voltage', 'std_msgs/msg/Float64', [])
    return recorder


def write_messages(recorder: BagRecorder, first: int, count: int) -> None:
    for k in range(first, first + count):
        stamp = k * PERIOD_NS
        recorder.write('/joint_states', stamp + 1000, joint_state_cdr(stamp, [0, 0, 0.01, 0]))
        recorder.write('/motor_voltage', stamp + 2000, float64_cdr(0.5))


class FullDisk:
    """A file object that takes ``room`` more bytes, then fails as a full disk does."""

    def __init__(self, real: Any, room: int) -> None:
        self.real = real
        self.room = room

    def write(self, data: bytes) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, 'No space left on device')
        self.room -= len(data)
        return int(self.real.write(data))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


def test_a_full_disk_is_one_error_and_what_was_flushed_is_recoverable(tmp_path: Path) -> None:
    bag = tmp_path / 'full'
    recorder = open_recorder(bag)
    write_messages(recorder, 0, 200)
    recorder.flush()
    storage: Any = recorder._writer.storage
    storage.bio = FullDisk(storage.bio, room=100)
    write_messages(recorder, 200, 200)
    with pytest.raises(BagError) as info:
        recorder.flush()
    text = str(info.value)
    assert 'No space left on device' in text and f'record recover {bag}' in text, text
    assert '\n' not in text and not recorder.is_open
    # The recorder writes nothing more, and closing is not a second error.
    with pytest.raises(BagError, match='No space left'):
        recorder.write('/joint_states', 0, joint_state_cdr(0, [0, 0, 0, 0]))
    recorder.close()
    result = recover(bag)
    assert result.topics == {'/joint_states': 200, '/motor_voltage': 200}
    assert read_bag(bag).joint_states.t_stamp.size == 200


_LIMITED_WRITER = """
import resource, signal, sys
sys.path.insert(0, sys.argv[2])
from test_bag_record_failures import open_recorder, write_messages
from ipc_lmi.errors import BagError
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
recorder = open_recorder(__import__('pathlib').Path(sys.argv[1]))
write_messages(recorder, 0, 200)
recorder.flush()
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), int(sys.argv[3])))
try:
    for k in range(200, 100000, 200):
        write_messages(recorder, k, 200)
        recorder.flush()
except BagError as err:
    print('ERROR', err)
    recorder.close()
    sys.exit(3)
"""


@pytest.mark.ros   # starts a process
def test_a_real_file_size_limit_fails_cleanly(tmp_path: Path) -> None:
    """RLIMIT_FSIZE with SIGXFSZ ignored: the kernel refuses writes past it (EFBIG)."""
    bag = tmp_path / 'limited'
    limit = 64 * 1024
    result = subprocess.run(
        [sys.executable, '-c', _LIMITED_WRITER, str(bag), str(Path(__file__).parent),
         str(limit)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 3, result.stdout + result.stderr
    assert 'File too large' in result.stdout and 'Traceback' not in result.stderr
    assert (bag / 'limited.mcap').stat().st_size <= limit
    counts = recover(bag).topics
    assert counts['/joint_states'] == counts['/motor_voltage'] >= 200


@pytest.mark.parametrize('name_length', [300, 252])
def test_a_name_too_long_is_refused_before_anything_is_made(tmp_path: Path,
                                                            name_length: int) -> None:
    # 252 characters fit a directory, not its storage file (<name>.mcap).
    name = 'b' * name_length
    with pytest.raises(BagError, match='is too long'):
        BagRecorder(tmp_path / name, 'mcap')
    assert list(tmp_path.iterdir()) == []


def test_names_the_file_system_refuses(tmp_path: Path) -> None:
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    with pytest.raises(BagError, match='cannot create bag .*Not a directory'):
        BagRecorder(blocker / 'bag', 'mcap').create()
    with pytest.raises(BagError, match='NUL byte'):
        BagRecorder(tmp_path / 'a\x00b', 'mcap')
    with pytest.raises(BagError, match='names no new directory'):
        BagRecorder(tmp_path / '..', 'mcap')


def _limit_file_size(limit: int) -> None:
    """In the child: files may not grow past ``limit`` bytes; a write past it fails (EFBIG)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def _run_record(tmp_path: Path, args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(executable('record')), *args], cwd=tmp_path,
                          env=ros_env(None), capture_output=True, text=True, timeout=90)


def _one_fatal_line(result: subprocess.CompletedProcess[str]) -> str:
    text = result.stdout + result.stderr
    assert 'Traceback' not in text, text
    fatal = [line for line in text.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1, text
    return fatal[0]


@pytest.mark.ros
def test_record_with_a_name_too_long_ends_with_one_fatal_line(tmp_path: Path) -> None:
    result = _run_record(tmp_path, ['--output', 'c' * 300])
    assert result.returncode == 1
    assert 'too long' in _one_fatal_line(result)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
def test_record_that_fills_its_file_size_limit_ends_with_one_fatal_line(
        tmp_path: Path, ros_node: Any) -> None:
    """The flush timer's failed write: one FATAL line, exit 1, the bag recoverable."""
    limit = 48 * 1024
    bag = tmp_path / 'limited'
    proc = subprocess.Popen(
        [str(executable('record')), '--output', str(bag), 'joint_states'], cwd=tmp_path,
        env=ros_env(None), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: _limit_file_size(limit), start_new_session=True)
    try:
        pub = ros_node.create_publisher(JointState, 'joint_states', PLANT_STATE_QOS)
        assert wait_until(lambda: pub.get_subscription_count() > 0, 30.0), 'never matched'
        end = time.monotonic() + 60.0
        k = 0
        while proc.poll() is None and time.monotonic() < end:
            msg = JointState(name=['cart_joint', 'pendulum_joint'], position=[float(k), 0.1],
                             velocity=[0.0, 0.0], effort=[0.0, 0.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * PERIOD_NS, 10**9)
            pub.publish(msg)
            k += 1
            rclpy.spin_once(ros_node, timeout_sec=0.002)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    result = subprocess.CompletedProcess(proc.args, proc.returncode, out, '')
    assert result.returncode == 1, out
    line = _one_fatal_line(result)
    assert 'File too large' in line and 'record recover' in line, line
    assert recover(bag).topics['/joint_states'] > 0
