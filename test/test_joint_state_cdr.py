"""The controller's JointState reader against rclpy's own serialization (joint_state_cdr.py)."""
from __future__ import annotations

import random
import struct

from ipc_control.loop import joint_state_cdr
from ipc_control.loop.joint_state_cdr import (
    JointStateFields, JointStateReader, MAX_NAMES, read_joint_state)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState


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
    full_read = joint_state_cdr._read
    monkeypatch.setattr(joint_state_cdr, '_read', lambda data: full_reads.append(1) or (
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
