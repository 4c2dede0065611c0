"""The recorder's writer: rosbag2 v9 as Jazzy writes it, flushes, and recovery after a kill."""
from __future__ import annotations

from pathlib import Path
import shutil

from bag_fixtures import float64_cdr, JAZZY_QOS, joint_state_cdr
from ipc_control.bag import writer
from ipc_control.bag.recovery import DAMAGED_SUFFIX, recover
from ipc_control.bag.writer import BagRecorder
from ipc_lmi.errors import BagError
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

TOPICS = {'/joint_states': 'sensor_msgs/msg/JointState', '/motor_voltage': 'std_msgs/msg/Float64'}


def write_messages(recorder: BagRecorder, start: int, count: int) -> list[bytes]:
    raws = []
    for k in range(start, start + count):
        stamp = k * 5_000_000
        raw = joint_state_cdr(stamp, [0.001 * k, 0.0, 0.1, 0.0])
        recorder.write('/joint_states', stamp + 1000, raw)
        recorder.write('/motor_voltage', stamp + 2000, float64_cdr(k))
        raws.append(raw)
    return raws


def open_recorder(path: Path, storage: str) -> BagRecorder:
    recorder = BagRecorder(path, storage)
    recorder.create()
    for topic, msgtype in TOPICS.items():
        recorder.add_topic(topic, msgtype, JAZZY_QOS)
    return recorder


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_is_jazzy_v9_with_hashes_qos_and_unchanged_bytes(tmp_path: Path,
                                                             storage: str) -> None:
    recorder = open_recorder(tmp_path / 'bag', storage)
    raws = write_messages(recorder, 0, 50)
    recorder.close()
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == storage
    assert info['ros_distro'] == 'jazzy'  # as a bag of Jazzy's ros2 bag says
    store = get_typestore(Stores.ROS2_JAZZY)
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert meta['type_description_hash'] == store.hash_rihs01(meta['type'])
        assert meta['offered_qos_profiles'][0]['history'] == 'unknown'
        assert meta['offered_qos_profiles'][0]['reliability'] == 'reliable'
        assert entry['message_count'] == 50
    with AnyReader([tmp_path / 'bag']) as reader:  # checks the hashes against the msgdefs
        conn = next(c for c in reader.connections if c.topic == '/joint_states')
        stored = [raw for _, _, raw in reader.messages(connections=[conn])]
    assert stored == raws
    assert recorder.counts == {'/joint_states': 50, '/motor_voltage': 50}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_kill_after_flush_loses_nothing_flushed(tmp_path: Path, storage: str) -> None:
    recorder = open_recorder(tmp_path / 'live', storage)
    write_messages(recorder, 0, 300)
    recorder.flush()
    write_messages(recorder, 300, 7)  # received after the last flush: may be lost
    # A SIGKILL leaves the files as they are now: copy them while the writer is open.
    shutil.copytree(tmp_path / 'live', tmp_path / 'killed')
    recorder.close()
    killed = tmp_path / 'killed'
    assert not (killed / 'metadata.yaml').exists()
    result = recover(killed)
    assert 300 <= result.topics['/joint_states'] <= 307
    assert result.topics['/joint_states'] == result.topics['/motor_voltage']
    assert (killed / 'metadata.yaml').exists()
    if storage == 'mcap':
        assert (killed / f'killed{DAMAGED_SUFFIX}').exists() is False
        assert (killed / f'live.mcap{DAMAGED_SUFFIX}').exists()
    with AnyReader([killed]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == result.topics
        info = yaml.safe_load((killed / 'metadata.yaml').read_text())
        hashes = {t['topic_metadata']['type_description_hash']
                  for t in info['rosbag2_bagfile_information']['topics_with_message_count']}
        assert all(h.startswith('RIHS01_') for h in hashes)
    again = recover(killed)
    assert again.nothing_to_do and again.topics == result.topics


# Each chunk is followed by its message index records (2 topics x 100 x 16 bytes): cutting
# 50 bytes hits only the index, cutting 6000 bytes hits the second chunk itself.
@pytest.mark.parametrize('cut, kept', [(50, 200), (6000, 100)])
def test_truncated_last_record_is_dropped(tmp_path: Path, cut: int, kept: int) -> None:
    recorder = open_recorder(tmp_path / 'live', 'mcap')
    write_messages(recorder, 0, 100)
    recorder.flush()
    write_messages(recorder, 100, 100)
    recorder.flush()
    shutil.copytree(tmp_path / 'live', tmp_path / 'killed')
    recorder.close()
    file = tmp_path / 'killed' / 'live.mcap'
    data = file.read_bytes()
    file.write_bytes(data[:-cut])  # the kill hit the middle of a write
    result = recover(tmp_path / 'killed')
    assert result.topics == {'/joint_states': kept, '/motor_voltage': kept}
    assert any('truncated record' in action for action in result.actions)


def test_recover_refuses_what_it_cannot_repair(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='no such bag directory'):
        recover(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no .mcap or .db3'):
        recover(tmp_path / 'empty')
    (tmp_path / 'garbage').mkdir()
    (tmp_path / 'garbage' / 'x.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        recover(tmp_path / 'garbage')
    recorder = open_recorder(tmp_path / 'nothing', 'mcap')
    shutil.copytree(tmp_path / 'nothing', tmp_path / 'nothing_killed')
    recorder.close()
    with pytest.raises(BagError, match='no complete message'):
        recover(tmp_path / 'nothing_killed')


def test_recorder_refuses_bad_requests(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='unknown storage'):
        BagRecorder(tmp_path / 'a', 'rosbag1')
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagRecorder(tmp_path / 'exists')
    recorder = BagRecorder(tmp_path / 'b')
    recorder.create()
    with pytest.raises(BagError, match='unknown to the rosbags Jazzy type store'):
        recorder.add_topic('/x', 'no_such_pkg/msg/Thing', [])
    recorder.close()
    with Reader(tmp_path / 'b') as reader:
        assert reader.message_count == 0


def test_split_bag_with_a_killed_last_file(tmp_path: Path) -> None:
    """Like a killed ros2 bag record with splits: run_0 finished, run_1 cut off, no metadata."""
    first = open_recorder(tmp_path / 'first', 'mcap')
    write_messages(first, 0, 100)
    first.close()
    second = open_recorder(tmp_path / 'second', 'mcap')
    write_messages(second, 100, 50)
    second.flush()
    bag = tmp_path / 'run'
    bag.mkdir()
    shutil.copy(tmp_path / 'first' / 'first.mcap', bag / 'run_0.mcap')
    shutil.copy(tmp_path / 'second' / 'second.mcap', bag / 'run_1.mcap')
    second.close()
    result = recover(bag)
    assert result.topics == {'/joint_states': 150, '/motor_voltage': 150}
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['run_0.mcap', 'run_1.mcap']
    assert "run_0.mcap: complete, every chunk's CRC verified, kept" in result.actions
    with AnyReader([bag]) as reader:
        conn = next(c for c in reader.connections if c.topic == '/motor_voltage')
        values = [reader.deserialize(raw, conn.msgtype).data
                  for _, _, raw in reader.messages(connections=[conn])]
    assert values == [float(k) for k in range(150)]


def test_create_refuses_a_rosbags_without_flush(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    # flush() uses attributes of rosbags' storage writers (rosbags 0.11.9): a version without
    # them must not record without crash safety.
    monkeypatch.setitem(writer.FLUSH_NEEDS, 'mcap', ('chunk', 'no_such_attribute'))
    recorder = BagRecorder(tmp_path / 'bag', 'mcap')
    with pytest.raises(BagError, match='does not expose what flush'):
        recorder.create()
    assert not recorder.is_open
