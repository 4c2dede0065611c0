"""Reading bags written in the test with rosbags' own Writer: values, layouts and bad bags."""
from __future__ import annotations

from pathlib import Path
import shutil

from bag_fixtures import (
    EPOCH_NS, float64_cdr, JAZZY_QOS, joint_state_cdr, PUSH_DELAY_NS, SimulatedRun, STATE_DELAY_NS,
    STORAGE, TYPESTORE, wrench_cdr)
from ipc_control.bag.cdr import decode_float64, decode_joint_states
from ipc_control.bag.reader import read_bag
from ipc_lmi.errors import BagError
import numpy as np
import pytest
from rosbags.rosbag2 import Writer
import yaml


def deserialize(raw: bytes, msgtype: str) -> object:
    return TYPESTORE.deserialize_cdr(raw, msgtype)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_simulated_run_reads_back_exactly(tmp_path: Path, storage: str) -> None:
    run = SimulatedRun(duration_s=2.0, x_ref_changes=[(1.0, 0.05)])
    stamps, states, voltage, x_ref = run.simulate()
    bag = read_bag(run.write(tmp_path / 'bag', storage))
    js = bag.joint_states
    assert js.x.size == stamps.size
    # sec + nanosec * 1e-9 against ns / 1e9: round-off of times up to 10 s (2e-15 s).
    np.testing.assert_allclose(js.t_stamp, stamps / 1e9, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(np.column_stack([js.x, js.xdot, js.theta, js.thetadot]),
                                  states)
    commanded = voltage[~np.isnan(voltage)]
    np.testing.assert_array_equal(bag.voltage.values, commanded)
    assert np.all(np.diff(js.t_recv) > 0) and np.all(np.diff(bag.voltage.t_recv) > 0)
    assert bag.gain is not None and bag.gain.values.shape == (1, 4)
    assert bag.x_ref is not None and set(bag.x_ref.values) == {0.0, 0.05}
    assert bag.storage == storage
    assert bag.topics['/joint_states'] == {'type': 'sensor_msgs/msg/JointState',
                                           'count': stamps.size}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_pushes_are_read_from_the_disturbance_topic(tmp_path: Path, storage: str) -> None:
    run = SimulatedRun(duration_s=3.0, pushes=[(1.0, 1.5), (2.0, -0.75)])
    stamps, _, _, _ = run.simulate()
    bag = read_bag(run.write(tmp_path / 'bag', storage))
    assert bag.topic_names['disturbance'] == '/disturbance'
    assert bag.disturbance is not None
    np.testing.assert_array_equal(bag.disturbance.values, [1.5, -0.75])
    # Receive times count from the first joint_states' receive time, like every series.
    assert bag.recv_origin_ns == EPOCH_NS + stamps[0] + STATE_DELAY_NS
    want = [stamps[run.push_index(t)] + PUSH_DELAY_NS - stamps[0] - STATE_DELAY_NS
            for t in (1.0, 2.0)]
    # Integer-ns differences over 1e9: round-off only.
    np.testing.assert_allclose(bag.disturbance.t_recv, np.asarray(want) / 1e9, rtol=0.0,
                               atol=1e-12)
    assert bag.dropped['disturbance'] == 0


def test_bag_without_pushes_has_no_disturbance_series(tmp_path: Path) -> None:
    bag = read_bag(SimulatedRun(duration_s=1.0).write(tmp_path / 'bag'))
    assert bag.disturbance is None and 'disturbance' not in bag.topic_names
    assert '/disturbance' not in bag.topics


def test_non_finite_push_is_dropped_and_counted(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        v = writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        d = writer.add_connection('/disturbance', 'geometry_msgs/msg/Wrench', typestore=TYPESTORE)
        writer.write(js, EPOCH_NS, joint_state_cdr(0, [0, 0, 0, 0]))
        writer.write(v, EPOCH_NS + 1, float64_cdr(1.0))
        writer.write(d, EPOCH_NS + 2, wrench_cdr(float('nan')))
        writer.write(d, EPOCH_NS + 3, wrench_cdr(2.0))
    bag = read_bag(tmp_path / 'bag')
    assert bag.dropped['disturbance'] == 1
    np.testing.assert_array_equal(bag.disturbance.values, [2.0])
    np.testing.assert_allclose(bag.disturbance.t_recv, [3e-9], rtol=0.0, atol=1e-12)


def test_disturbance_topic_of_the_wrong_type(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        v = writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        d = writer.add_connection('/disturbance', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        writer.write(js, EPOCH_NS, joint_state_cdr(0, [0, 0, 0, 0]))
        writer.write(v, EPOCH_NS + 1, float64_cdr(1.0))
        writer.write(d, EPOCH_NS + 2, float64_cdr(1.0))
    expect_error(tmp_path / 'bag', '/disturbance has type std_msgs/msg/Float64',
                 'geometry_msgs/msg/Wrench')


def test_vectorised_joint_states_agree_with_the_deserializer() -> None:
    rng = np.random.default_rng(5)
    raws, expected = [], []
    variants = [
        {}, {'frame_id': 'base_link'}, {'names': ('pendulum_joint', 'cart_joint')},
        {'names': ('cart_joint', 'wheel', 'pendulum_joint')}, {'little_endian': False},
    ]
    for i in range(400):
        state = rng.normal(size=4)
        stamp = int(rng.integers(0, 2**40))
        raws.append(joint_state_cdr(stamp, state, effort=float(i), **variants[i % 7 % 5]))
        expected.append((stamp / 1e9, *state, float(i)))
    # A message with empty velocity and effort has its own, shorter layout.
    msg = deserialize(raws[0], 'sensor_msgs/msg/JointState')
    msg.velocity = np.array([])
    msg.effort = np.array([])
    raws.append(bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState')))
    expected.append((expected[0][0], expected[0][1], np.nan, expected[0][3], np.nan, np.nan))
    js = decode_joint_states(np.arange(len(raws)), raws, deserialize)
    got = np.column_stack([js.x, js.xdot, js.theta, js.thetadot, js.effort])
    want = np.array(expected)
    np.testing.assert_array_equal(got, want[:, 1:])
    # Stamps up to 2^40 ns = 1100 s: sec + nanosec * 1e-9 and ns / 1e9 differ by round-off
    # (float64 ulp 2.3e-13 s there).
    np.testing.assert_allclose(js.t_stamp, want[:, 0], rtol=0.0, atol=1e-9)


def test_float64_fast_path_and_big_endian_fallback() -> None:
    raws = [float64_cdr(v) for v in (1.5, -2.25, 3e-9)]
    msg = TYPESTORE.types['std_msgs/msg/Float64'](data=7.0)
    raws.append(bytes(TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/Float64', little_endian=False)))
    np.testing.assert_array_equal(decode_float64(raws, deserialize, 'v'), [1.5, -2.25, 3e-9, 7.0])


def test_jazzy_style_bag_is_read(tmp_path: Path) -> None:
    """A bag laid out as Jazzy's ros2 bag writes it: name_0.mcap, Jazzy metadata fields."""
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'jazzy_run', qos=JAZZY_QOS)
    (bag / 'jazzy_run.mcap').rename(bag / 'jazzy_run_0.mcap')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = ['jazzy_run_0.mcap']
    info['files'][0]['path'] = 'jazzy_run_0.mcap'
    info['ros_distro'] = 'jazzy'
    info['custom_data'] = None
    qos = info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0]
    assert qos['history'] == 'unknown' and qos['deadline'] == {'sec': 9223372036,
                                                               'nsec': 854775807}
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    data = read_bag(bag)
    assert data.ros_distro == 'jazzy'
    assert data.joint_states.x.size == 300


def test_single_storage_file_is_read(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'run', 'sqlite3')
    assert read_bag(bag / 'run.db3').joint_states.x.size == 300


def test_progress_bar_on_request(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'run')
    read_bag(bag, progress=True)
    assert 'reading bag' in capsys.readouterr().err


def expect_error(path: Path, *words: str) -> str:
    with pytest.raises(BagError) as info:
        read_bag(path)
    text = str(info.value)
    assert '\n' not in text
    for word in words:
        assert word in text
    return text


def test_missing_path(tmp_path: Path) -> None:
    expect_error(tmp_path / 'nope', 'no such bag')


def test_directory_without_bag(tmp_path: Path) -> None:
    expect_error(tmp_path, 'not a rosbag2 bag')


def test_unfinished_recording_points_to_recover(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'run')
    (bag / 'metadata.yaml').unlink()
    expect_error(bag, 'no metadata.yaml', 'record recover')


def test_corrupt_metadata(tmp_path: Path) -> None:
    bag = tmp_path / 'corrupt'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  version: [\n')
    (bag / 'corrupt_0.mcap').write_bytes(np.random.default_rng(1).bytes(4096))
    expect_error(bag, 'is not valid YAML (line 3)', 'record recover')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_garbage_storage_file(tmp_path: Path, storage: str) -> None:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'run', storage)
    file = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    file.write_bytes(np.random.default_rng(2).bytes(file.stat().st_size))
    expect_error(bag, str(bag))


@pytest.mark.parametrize('keep', [0.3, 0.6, 0.97])
def test_truncated_mcap(tmp_path: Path, keep: float) -> None:
    bag = SimulatedRun(duration_s=20.0).write(tmp_path / 'run')
    file = bag / 'run.mcap'
    data = file.read_bytes()
    file.write_bytes(data[:int(len(data) * keep)])
    expect_error(bag, str(bag))


def test_bag_without_the_needed_topics(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        conn = writer.add_connection('/other', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        writer.write(conn, EPOCH_NS, float64_cdr(1.0))
    expect_error(tmp_path / 'bag', 'no /joint_states topic', '/other (std_msgs/msg/Float64)')


def test_topic_of_the_wrong_type(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        conn = writer.add_connection('/joint_states', 'std_msgs/msg/Float64',
                                     typestore=TYPESTORE)
        writer.write(conn, EPOCH_NS, float64_cdr(1.0))
    expect_error(tmp_path / 'bag', '/joint_states has type std_msgs/msg/Float64')


def test_undecodable_message(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        v = writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        writer.write(js, EPOCH_NS, b'\x00\x01\x00\x00\x07\x00')
        writer.write(v, EPOCH_NS + 1, float64_cdr(1.0))
    expect_error(tmp_path / 'bag', 'cannot decode a joint_states message')


def test_joint_states_without_our_joints(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['mcap']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        v = writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        writer.write(js, EPOCH_NS, joint_state_cdr(0, [0, 0, 0, 0], names=('a', 'b')))
        writer.write(v, EPOCH_NS + 1, float64_cdr(1.0))
    expect_error(tmp_path / 'bag', "lacks the joints 'cart_joint'")


def test_no_commands(tmp_path: Path) -> None:
    with Writer(tmp_path / 'bag', version=9, storage_plugin=STORAGE['sqlite3']) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=TYPESTORE)
        writer.add_connection('/motor_voltage', 'std_msgs/msg/Float64', typestore=TYPESTORE)
        writer.write(js, EPOCH_NS, joint_state_cdr(0, [0, 0, 0, 0]))
    expect_error(tmp_path / 'bag', 'holds no messages', 'never commanded')


def test_metadata_naming_a_missing_file(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / 'run')
    shutil.move(bag / 'run.mcap', tmp_path / 'elsewhere.mcap')
    expect_error(bag, 'names run.mcap, which is not in')


# Texts of the libraries underneath that a user should never see (issue 14 item 9).
LIBRARY_TEXT = ('File end magic', 'codec can', 'KeyError', 'A metadata key is missing',
                'Invalid', 'Traceback', 'ruamel', 'apsw', 'struct.error')


def _bad_metadata(tmp_path: Path, name: str, content: bytes) -> Path:
    bag = SimulatedRun(duration_s=1.0).write(tmp_path / name)
    (bag / 'metadata.yaml').write_bytes(content)
    return bag


def test_bad_bag_messages_are_ours_and_point_to_recover(tmp_path: Path) -> None:
    truncated = SimulatedRun(duration_s=5.0).write(tmp_path / 'cut')
    data = (truncated / 'cut.mcap').read_bytes()
    (truncated / 'cut.mcap').write_bytes(data[:len(data) // 2])
    missing_key = SimulatedRun(duration_s=1.0).write(tmp_path / 'nokey')
    meta = (missing_key / 'metadata.yaml').read_text()
    (missing_key / 'metadata.yaml').write_text(
        '\n'.join(line for line in meta.splitlines() if 'relative_file_paths' not in line
                  and not line.startswith('  - nokey.mcap')))
    cases = {
        truncated: ('truncated or damaged', 'record recover'),
        _bad_metadata(tmp_path, 'binary', b'\xff\xfe\x00garbage\xff'): (
            'is not text', 'record recover'),
        _bad_metadata(tmp_path, 'yaml', b'rosbag2_bagfile_information:\n  version: [\n'): (
            'is not valid YAML', 'record recover'),
        missing_key: ('lacks relative_file_paths', 'record recover'),
    }
    for bag, words in cases.items():
        text = expect_error(bag, *words)
        assert not any(phrase in text for phrase in LIBRARY_TEXT), text
