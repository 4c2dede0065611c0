"""Bags that detect their own damage: chunk CRCs written and checked, damage named, dropped."""
from __future__ import annotations

import json
from pathlib import Path
import shutil
import struct

from bag_fixtures import EPOCH_NS, float64_cdr, joint_state_cdr, SimulatedRun, STORAGE, TYPESTORE
from ipc_control.bag.cdr import _joint_state_layout
from ipc_control.bag.mcap_check import (
    check_mcap, CRC_MISMATCH, CRC_OFFSET, NO_CRC, OP_CHUNK, VERIFIED)
from ipc_control.bag.reader import read_bag
from ipc_control.bag.recovery import recover
from ipc_control.bag.writer import BagRecorder
from ipc_control.cli import analyze as analyze_cli
from ipc_lmi.errors import BagError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_USAGE
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
import yaml

FLUSH_EVERY = 400


def crc_bag(src: Path, dst: Path) -> Path:
    """Copy a bag through the recorder's writer (chunks with CRCs), flushing now and then."""
    recorder = BagRecorder(dst)
    recorder.create()
    with AnyReader([src]) as reader:
        for conn in reader.connections:
            recorder.add_topic(conn.topic, conn.msgtype, [])
        for k, (conn, stamp, raw) in enumerate(reader.messages()):
            recorder.write(conn.topic, stamp, raw)
            if k % FLUSH_EVERY == FLUSH_EVERY - 1:
                recorder.flush()
    recorder.close()
    return dst


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp('damage')
    return crc_bag(SimulatedRun(duration_s=8.0).write(tmp / 'src'), tmp / 'good')


def copy(bag: Path, dst: Path) -> Path:
    shutil.copytree(bag, dst)
    return dst


def messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([bag]) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def mcap_of(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def change_theta(bag: Path, index: int, theta: float) -> None:
    """Overwrite the pendulum angle of the index-th joint state in the file: 8 bytes."""
    raws = [raw for topic, _, raw in messages(bag) if topic == '/joint_states']
    raw = raws[index]
    offset, _ = _joint_state_layout(raw).position  # type: ignore[union-attr]
    file = mcap_of(bag)
    data = bytearray(file.read_bytes())
    at = data.find(raw)
    assert at > 0 and data.find(raw, at + 1) < 0
    data[at + offset + 8:at + offset + 16] = struct.pack('<d', theta)
    file.write_bytes(bytes(data))


def test_chunks_carry_their_crc(good_bag: Path) -> None:
    check = check_mcap(mcap_of(good_bag))
    assert len(check.chunks) > 5 and check.finished and not check.problems()
    assert all(c.status == VERIFIED and c.crc for c in check.chunks)
    # rosbags' reader checks a non-zero CRC itself: the layout is the one MCAP specifies.
    assert set(messages(good_bag)) == set(messages(good_bag.parent / 'src'))
    zeroed = bytearray(mcap_of(good_bag).read_bytes())
    at = check.chunks[1].offset + CRC_OFFSET
    zeroed[at] ^= 0xFF
    copy(good_bag, good_bag.parent / 'crc_changed')
    mcap_of(good_bag.parent / 'crc_changed').write_bytes(bytes(zeroed))
    with pytest.raises(Exception, match='checksum mismatch'):
        messages(good_bag.parent / 'crc_changed')


def test_eight_changed_bytes_are_flagged_with_where(good_bag: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    bag = copy(good_bag, tmp_path / 'edited')
    change_theta(bag, 900, 0.3)
    with pytest.raises(BagError) as info:
        read_bag(bag)
    text = str(info.value)
    for words in ('CRC mismatch', 'chunk ', 'receive times', '/joint_states',
                  f'record recover {bag}'):
        assert words in text, text
    assert analyze_cli.main([str(bag), '--out', str(tmp_path / 'out')]) == EXIT_USAGE
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('analyze: bad input: ') and 'CRC' in lines[0]


def test_recover_drops_the_chunk_no_crc_verifies_and_says_how_many(good_bag: Path,
                                                                   tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'edited')
    change_theta(bag, 900, 0.3)
    bad = check_mcap(mcap_of(bag)).bad_chunks
    assert [c.status for c in bad] == [CRC_MISMATCH]
    result = recover(bag)
    assert result.dropped_messages == bad[0].message_count > 0
    assert any(f'dropped {bad[0].message_count} messages' in a for a in result.actions)
    original = set(messages(good_bag))
    kept = messages(bag)
    assert set(kept) <= original and len(kept) == len(original) - bad[0].message_count
    assert result.message_count == len(kept)
    data = read_bag(bag)
    assert np.max(np.abs(data.joint_states.theta)) < 0.3
    assert check_mcap(mcap_of(bag)).problems() == []


@pytest.mark.parametrize('seed', range(6))
def test_random_byte_flips_never_let_an_altered_message_through(
        good_bag: Path, tmp_path: Path, seed: int) -> None:
    bag = copy(good_bag, tmp_path / f'flipped{seed}')
    file = mcap_of(bag)
    data = bytearray(file.read_bytes())
    rng = np.random.default_rng(seed)
    for at in rng.integers(0, len(data), 12):
        data[at] ^= 1 << int(rng.integers(8))
    file.write_bytes(bytes(data))
    with pytest.raises(BagError):
        read_bag(bag)
    try:
        recover(bag)
    except BagError:
        return  # nothing verifiable was left: refused in words
    assert set(messages(bag)) <= set(messages(good_bag))


def test_a_damaged_chunk_length_is_skipped_and_the_walk_goes_on(good_bag: Path,
                                                                tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'length')
    file = mcap_of(bag)
    check = check_mcap(file)
    victim = check.chunks[3]
    data = bytearray(file.read_bytes())
    data[victim.offset + 1:victim.offset + 9] = struct.pack('<Q', 2**40)
    file.write_bytes(bytes(data))
    damaged = check_mcap(file)
    assert damaged.damage and len(damaged.chunks) == len(check.chunks) - 1
    result = recover(bag)
    assert set(messages(bag)) <= set(messages(good_bag))
    assert result.message_count == len(messages(good_bag)) - victim.message_count


def test_a_changed_summary_is_flagged(good_bag: Path, tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'summary')
    file = mcap_of(bag)
    data = bytearray(file.read_bytes())
    # The first chunk index record of the summary: its message start time.
    at = data.rfind(b'\x08', 0, data.rfind(b'\x0b'))
    index_at = next(i for i in range(len(data) - 1, 0, -1)
                    if data[i] == 0x08 and i < at + 1 and data[i + 9:i + 17] == struct.pack(
                        '<Q', check_mcap(file).chunks[0].start_ns))
    data[index_at + 9] ^= 0x01
    file.write_bytes(bytes(data))
    text = check_mcap(file).summary()
    assert 'chunk index' in text, text
    recover(bag)
    assert set(messages(bag)) == set(messages(good_bag))


def test_a_chunk_without_crc_among_chunks_with_one_is_not_trusted(good_bag: Path,
                                                                  tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'zeroed')
    file = mcap_of(bag)
    victim = check_mcap(file).chunks[2]
    data = bytearray(file.read_bytes())
    assert data[victim.offset] == OP_CHUNK
    data[victim.offset + CRC_OFFSET:victim.offset + CRC_OFFSET + 4] = bytes(4)
    file.write_bytes(bytes(data))
    assert [c.status for c in check_mcap(file).bad_chunks] == [NO_CRC]
    with pytest.raises(BagError, match='no CRC'):
        read_bag(bag)


def test_a_bag_of_a_writer_without_crcs_is_read_and_left_alone(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=2.0).write(tmp_path / 'legacy')
    check = check_mcap(mcap_of(bag))
    assert {c.status for c in check.chunks} == {NO_CRC} and not check.problems()
    assert recover(bag).nothing_to_do
    read_bag(bag)


def _bag_with_garbage_states(path: Path, garbage: set[int]) -> Path:
    with Writer(path, version=9, storage_plugin=STORAGE['mcap']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        v = writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        for k in range(400):
            stamp = EPOCH_NS + k * 5_000_000
            raw = (b'\x00\x01\x00\x00\x07\x00' if k in garbage
                   else joint_state_cdr(k * 5_000_000, [0.0, 0.0, 0.01, 0.0]))
            writer.write(js, stamp, raw)
            writer.write(v, stamp + 1000, float64_cdr(0.1))
    return path


def test_a_few_undecodable_messages_are_reported_and_the_rest_analysed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _bag_with_garbage_states(tmp_path / 'few', {10, 200, 201})
    data = read_bag(bag)
    assert data.joint_states.t_stamp.size == 397
    assert data.undecodable == {'/joint_states': pytest.approx([0.05, 1.0, 1.005])}
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out), '--no-progress']) == EXIT_DONE
    err = capsys.readouterr().err
    assert '3 message(s) whose bytes do not fit their type were left out' in err
    assert '/joint_states 3 (receive times 0.050, 1.000, 1.005 s)' in err
    report = json.loads((out / 'report.json').read_text())
    assert report['undecodable_messages']['/joint_states']['count'] == 3


def test_a_stream_of_nothing_but_undecodable_messages_is_an_error(tmp_path: Path) -> None:
    bag = _bag_with_garbage_states(tmp_path / 'all', set(range(400)))
    with pytest.raises(BagError, match='cannot decode a joint_states message'):
        read_bag(bag)


def test_too_short_for_mcap_is_not_called_empty(tmp_path: Path) -> None:
    bag = tmp_path / 'short'
    bag.mkdir()
    (bag / 'short.mcap').write_bytes(b'\x89MC')
    with pytest.raises(BagError, match='3 bytes long: too short to be an MCAP file'):
        recover(bag)
    with pytest.raises(BagError, match='too short to be an MCAP file'):
        read_bag(bag / 'short.mcap')
    (bag / 'short.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='is empty'):
        recover(bag)


def test_an_unsupported_metadata_version_is_said_so(good_bag: Path, tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'v99')
    meta = bag / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('version: 9', 'version: 99', 1))
    with pytest.raises(BagError) as info:
        read_bag(bag)
    text = str(info.value)
    assert 'metadata version 99' in text and 'not supported' in text, text
    assert 'truncated' not in text and 'damaged' not in text.split(';')[0]
    result = recover(bag)
    assert any('metadata version 99' in action for action in result.actions), result.actions


def test_a_plain_file_is_not_a_bag_directory(tmp_path: Path) -> None:
    plain = tmp_path / 'notes.txt'
    plain.write_text('not a bag')
    with pytest.raises(BagError, match='is a file, not a bag directory'):
        read_bag(plain)
    with pytest.raises(BagError, match='is a file, not a bag directory'):
        recover(plain)
    fake = tmp_path / 'fake.db3'
    fake.write_text('not sqlite')
    with pytest.raises(BagError, match='not an sqlite3 database'):
        read_bag(fake)


def test_recover_reports_what_the_files_hold_not_metadata(good_bag: Path,
                                                          tmp_path: Path) -> None:
    bag = copy(good_bag, tmp_path / 'counts')
    meta = bag / 'metadata.yaml'
    info = yaml.safe_load(meta.read_text())
    body = info['rosbag2_bagfile_information']
    for entry in body['topics_with_message_count']:
        entry['message_count'] = 99_999_999
    body['message_count'] = 99_999_999 * len(body['topics_with_message_count'])
    meta.write_text(yaml.safe_dump(info, sort_keys=False))
    actual = len(messages(good_bag))
    result = recover(bag)
    assert result.message_count == actual
    assert any(f'the storage files hold {actual}' in action for action in result.actions)
    assert read_bag(bag).topics['/joint_states']['count'] == read_bag(
        good_bag).topics['/joint_states']['count']
