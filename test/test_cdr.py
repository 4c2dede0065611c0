"""The live topics' CDR reader and writer (ipc_lmi/cdr.py) against rclpy's and rosbags' bytes."""
from __future__ import annotations

import math
import random
import struct

from ipc_lmi import cdr
from ipc_lmi.cdr import (
    FLOAT64_SIZE, JointStateFields, JointStateReader, JointStateWriter, MAX_NAMES,
    read_float64, read_joint_state)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


def message(names: list[str], position: list[float], velocity: list[float],
            sec: int = 12, nanosec: int = 345_000_000, frame: str = '') -> JointState:
    msg = JointState(name=names, position=position, velocity=velocity,
                     effort=[1.0] * len(names))
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame
    return msg


def test_every_field_read_equals_what_rclpy_serialized() -> None:
    rng = random.Random(3)
    for case in range(300):
        count = rng.randrange(0, 5)
        # Names and frame ids of every length mod 4 and 8: each alignment rule is exercised.
        names = [''.join(rng.choice('abcdé_') for _ in range(rng.randrange(0, 9)))
                 for _ in range(count)]
        position = [rng.uniform(-1e3, 1e3) for _ in range(rng.choice([count, 0, 3]))]
        velocity = [rng.uniform(-1e3, 1e3) for _ in range(rng.choice([count, 1]))]
        frame = 'f' * rng.randrange(0, 7)
        sec, nanosec = rng.randrange(-5, 10**6), rng.randrange(0, 10**9)
        data = serialize_message(message(names, position, velocity, sec, nanosec, frame))
        fields = read_joint_state(data)
        assert fields == JointStateFields(sec + nanosec * 1e-9, tuple(names),
                                          tuple(position), tuple(velocity)), case


def test_bytes_that_are_no_joint_state_are_refused_with_a_reason() -> None:
    good = serialize_message(message(['cart_joint', 'pendulum_joint'], [0.1, 0.2], [0.0, 0.3]))
    assert isinstance(read_joint_state(good), JointStateFields)
    velocities_end = good.rfind(struct.pack('<d', 0.3)) + 8
    for cut in range(velocities_end):   # every truncation before the velocities end
        assert isinstance(read_joint_state(good[:cut]), str), cut
    assert isinstance(read_joint_state(good[:velocities_end]), JointStateFields)
    assert 'CDR' in str(read_joint_state(b'\x07\x07' + good[2:]))
    many = serialize_message(message(['j'] * (MAX_NAMES + 1), [], []))
    assert 'joint names' in str(read_joint_state(many))
    # A forged count of doubles far beyond the buffer, and random bytes, never raise.
    rng = random.Random(5)
    for _ in range(2000):
        forged = bytearray(good)
        for _ in range(rng.randrange(1, 6)):
            forged[rng.randrange(4, len(forged))] = rng.randrange(256)
        result = read_joint_state(bytes(forged))
        assert isinstance(result, (str, JointStateFields))


def test_the_layout_reader_reads_every_message_as_the_full_reader_does(monkeypatch) -> None:
    """Runs of one layout (its fast path), layout changes, and damaged messages between."""
    full_reads = []
    full_read = cdr._read
    monkeypatch.setattr(cdr, '_read', lambda data: full_reads.append(1) or (
        full_read(data)))
    rng = random.Random(11)
    reader = JointStateReader()
    layouts = [(['cart_joint', 'pendulum_joint'], 2, 2, ''), (['a', 'bc', 'def'], 3, 3, 'f'),
               (['cart_joint', 'pendulum_joint'], 2, 0, ''), (['x'], 0, 1, 'frame'),
               (['cart_joint', 'pendulum_joint'], 3, 2, '')]
    checked = fast = 0
    for case in range(3000):
        names, positions, velocities, frame = layouts[case // 100 % len(layouts)]
        data = serialize_message(message(
            names, [rng.uniform(-9, 9) for _ in range(positions)],
            [rng.uniform(-9, 9) for _ in range(velocities)], rng.randrange(0, 10**6),
            rng.randrange(0, 10**9), frame))
        if rng.random() < 0.1:   # damaged: truncated, or one byte changed
            damaged = bytearray(data[:rng.randrange(len(data) + 1)])
            if damaged and rng.random() < 0.5:
                damaged[rng.randrange(len(damaged))] = rng.randrange(256)
            data = bytes(damaged)
        expected = full_read(data)[0]   # read_joint_state, not counted
        assert reader.read(data) == expected, case
        checked += 1
        fast += isinstance(expected, JointStateFields)
    assert checked == 3000 and fast > 2000
    # The full reader ran for the damaged and the first of each run only.
    assert len(full_reads) < 3000 - 2000


def test_the_writer_writes_what_rosbags_serializes_and_rclpy_reads_back() -> None:
    """An independent serializer gives the same bytes; rclpy's deserializer the same values."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    rng = random.Random(17)
    for case in range(300):
        # Names and frame ids of every length mod 4 and 8, and none: each alignment is met.
        names = [''.join(rng.choice('abcdé_') for _ in range(rng.randrange(0, 10)))
                 for _ in range(rng.randrange(0, 5))]
        frame = ''.join(rng.choice('fé') for _ in range(rng.randrange(0, 7)))
        rows = [[rng.uniform(-1e6, 1e6) for _ in names] for _ in range(3)]
        stamp_ns = rng.randrange(0, 2**31 * 10**9)
        data = JointStateWriter(names, frame).write(stamp_ns, *rows)
        sec, nanosec = divmod(stamp_ns, 10**9)
        expected = store.serialize_cdr(types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                frame_id=frame),
            name=names, position=np.array(rows[0], float), velocity=np.array(rows[1], float),
            effort=np.array(rows[2], float)), 'sensor_msgs/msg/JointState')
        assert data == bytes(expected), case
        msg = deserialize_message(data, JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
            sec, nanosec, frame)
        assert (list(msg.name), list(msg.position), list(msg.velocity), list(msg.effort)) == (
            names, *rows), case
        assert read_joint_state(data) == JointStateFields(
            sec + nanosec * 1e-9, tuple(names), tuple(rows[0]), tuple(rows[1]))


def test_the_writer_refuses_arrays_that_do_not_match_its_names() -> None:
    writer = JointStateWriter(['cart_joint', 'pendulum_joint'])
    assert len(writer.write(5, [0.0, 1.0], [2.0, 3.0], [4.0, 0.0])) == writer.size
    for rows in (([0.0], [2.0, 3.0], [4.0, 0.0]), ([0.0, 1.0], [2.0, 3.0, 1.0], [4.0, 0.0]),
                 ([0.0, 1.0], [2.0, 3.0], [])):
        with pytest.raises(ValueError, match='2 joints'):
            writer.write(5, *rows)


def test_float64_is_read_as_rclpy_serialized_it_and_anything_else_is_refused() -> None:
    rng = random.Random(19)
    values = [0.0, -0.0, 12.0, -12.0, 1e308, 5e-324, math.inf, -math.inf] + [
        rng.uniform(-1e3, 1e3) for _ in range(200)]
    for value in values:
        data = serialize_message(Float64(data=value))
        assert len(data) == FLOAT64_SIZE
        assert read_float64(data) == value
        assert read_float64(b'\x00\x00' + data[2:4] + struct.pack('>d', value)) == value
    assert math.isnan(read_float64(serialize_message(Float64(data=math.nan))))
    good = serialize_message(Float64(data=1.5))
    assert read_float64(good + b'\x00\x00\x00') == 1.5   # trailing padding that XCDR1 allows
    for bad in (b'', good[:2], good[:-1], good + bytes(4), b'\x00\x03' + good[2:],
                b'\x01\x01' + good[2:], bytes(FLOAT64_SIZE * 3)):
        assert read_float64(bad) is None, bad
