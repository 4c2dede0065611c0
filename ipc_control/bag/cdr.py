"""
Decode the CDR bytes of the run's messages into numpy arrays, vectorised where the layout allows.

Pure (no ROS). A JointState with a fixed set of joint names has a fixed CDR layout, so all
messages of one length are decoded at once with numpy after checking that their structural
bytes (name strings, sequence lengths) equal those of a template message that was also
decoded by rosbags' deserializer. Messages that differ fall back to the deserializer, one by
one; so do Float64 messages that are not 12 little-endian bytes.
"""
from __future__ import annotations

from dataclasses import dataclass
import struct
from typing import Any, Callable, Iterable, Sequence

import apsw
from backports.zstd import ZstdError
from ipc_lmi.cdr import FLOAT64_SIZE, HEADER_SIZE, LITTLE_ENDIAN
from ipc_lmi.contract import (
    basename, CART_JOINT, FLOAT64_TYPE, JOINT_STATE_TYPE, JOINT_STATES_TOPIC, PENDULUM_JOINT)
from ipc_lmi.errors import BagError
import numpy as np
from rosbags.highlevel import AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

# The label of the state stream in messages (the topic's last component).
JOINT_STATES = basename(JOINT_STATES_TOPIC)
NS_PER_S = 1.0e9
# rosbags parses untrusted files and signals bad content with these (its own errors, plus
# what its parsers raise on truncated records: struct/EOF/type errors, zstd/lz4/sqlite errors,
# and assert statements in the MCAP reader).
READ_ERRORS = (ReaderError, AnyReaderError, SerdeError, TypesysError, ZstdError, apsw.Error,
               OSError, EOFError, ValueError, KeyError, IndexError, TypeError, struct.error,
               AssertionError, RuntimeError)


class UndecodableMessage(BagError):
    """A message whose bytes do not fit its type; ``stream`` names its topic's last part."""

    def __init__(self, text: str, stream: str) -> None:
        super().__init__(text)
        self.stream = basename(stream)


@dataclass(frozen=True)
class JointStates:
    """
    The plant's state: header stamps (sim time) and the recorder's receive times, in s.

    Receive times of every series count from ``BagData.recv_origin_ns`` (bag clock, ns): the
    receive time of the first joint_states.
    """

    t_stamp: np.ndarray
    t_recv: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    theta: np.ndarray
    thetadot: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class _JointStateLayout:
    """Byte offsets of one JointState CDR layout and the mask of its structural bytes."""

    mask: np.ndarray
    structure: np.ndarray
    names: tuple[str, ...]
    position: tuple[int, int]
    velocity: tuple[int, int]
    effort: tuple[int, int]


def _align(offset: int, size: int) -> int:
    body = offset - HEADER_SIZE
    return HEADER_SIZE + (body + size - 1) // size * size


def _joint_state_layout(raw: bytes) -> _JointStateLayout | None:
    """Parse a little-endian JointState CDR message; None if it is not one we can vectorise."""
    if raw[:2] != LITTLE_ENDIAN:
        return None
    structural = np.zeros(len(raw), dtype=bool)
    structural[:2] = True
    try:
        pos = 12  # after the header and stamp.sec, stamp.nanosec

        def read_string(pos: int) -> tuple[str, int]:
            pos = _align(pos, 4)
            (length,) = struct.unpack_from('<I', raw, pos)
            end = pos + 4 + length
            if length == 0 or end > len(raw) or raw[end - 1] != 0:
                raise ValueError('bad string')
            structural[pos:end] = True
            return raw[pos + 4:end - 1].decode(), end

        def read_count(pos: int) -> tuple[int, int]:
            pos = _align(pos, 4)
            (count,) = struct.unpack_from('<I', raw, pos)
            structural[pos:pos + 4] = True
            return count, pos + 4

        _, pos = read_string(pos)  # frame_id
        n_names, pos = read_count(pos)
        names = []
        for _ in range(n_names):
            name, pos = read_string(pos)
            names.append(name)
        arrays = []
        for _ in range(3):
            count, pos = read_count(pos)
            if count:
                pos = _align(pos, 8)
            arrays.append((pos, count))
            pos += 8 * count
        if pos > len(raw) or len(raw) - pos >= 8:
            return None
    except (struct.error, ValueError, UnicodeDecodeError):
        return None
    data = np.frombuffer(raw, dtype=np.uint8)
    return _JointStateLayout(structural, data[structural], tuple(names), *arrays)


def _doubles(block: np.ndarray, span: tuple[int, int]) -> np.ndarray:
    offset, count = span
    return np.ascontiguousarray(block[:, offset:offset + 8 * count]).view('<f8')


class _JointStateColumns:
    """Output arrays of the joint states, filled by the fast path and the fallback."""

    def __init__(self, size: int) -> None:
        self.t_stamp = np.full(size, np.nan)
        self.columns = {name: np.full(size, np.nan)
                        for name in ('x', 'xdot', 'theta', 'thetadot', 'effort')}

    def fill(self, idx: np.ndarray | int, names: Sequence[str], stamp: Any,
             position: Any, velocity: Any, effort: Any) -> None:
        try:
            i_cart, i_pend = names.index(CART_JOINT), names.index(PENDULUM_JOINT)
        except ValueError:
            raise UndecodableMessage(f'joint_states lacks the joints {CART_JOINT!r} and '
                                     f'{PENDULUM_JOINT!r} (it has {list(names)[:4]})',
                                     JOINT_STATES) from None
        n = len(names)
        if np.shape(position)[-1] != n:
            raise UndecodableMessage(f'joint_states has {np.shape(position)[-1]} positions for '
                                     f'{n} names', JOINT_STATES)
        self.t_stamp[idx] = stamp
        self.columns['x'][idx] = np.asarray(position)[..., i_cart]
        self.columns['theta'][idx] = np.asarray(position)[..., i_pend]
        if np.shape(velocity)[-1] == n:
            self.columns['xdot'][idx] = np.asarray(velocity)[..., i_cart]
            self.columns['thetadot'][idx] = np.asarray(velocity)[..., i_pend]
        if np.shape(effort)[-1] == n:
            self.columns['effort'][idx] = np.asarray(effort)[..., i_cart]


def _length_groups(raws: Sequence[bytes]) -> Iterable[tuple[int, np.ndarray]]:
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
    for length in np.unique(lengths):
        yield int(length), np.flatnonzero(lengths == length)


def _stack(raws: Sequence[bytes], idx: np.ndarray, length: int) -> np.ndarray:
    joined = b''.join([raws[i] for i in idx])
    return np.frombuffer(joined, dtype=np.uint8).reshape(idx.size, length)


def decode_joint_states(t_recv_ns: np.ndarray, raws: Sequence[bytes],
                        deserialize: Callable[[bytes, str], Any]) -> JointStates:
    """Decode JointState CDR messages (vectorised where the layout allows) into arrays."""
    out = _JointStateColumns(len(raws))
    slow: list[int] = []
    for length, idx in _length_groups(raws):
        layout = _joint_state_layout(raws[idx[0]])
        if layout is None or not _template_agrees(layout, raws[idx[0]], deserialize):
            slow.extend(idx.tolist())
            continue
        block = _stack(raws, idx, length)
        same = np.all(block[:, layout.mask] == layout.structure, axis=1)
        if not same.all():
            slow.extend(idx[~same].tolist())
            block, idx = block[same], idx[same]
        sec = np.ascontiguousarray(block[:, 4:8]).view('<i4')[:, 0]
        nsec = np.ascontiguousarray(block[:, 8:12]).view('<u4')[:, 0]
        out.fill(idx, layout.names, sec + nsec / NS_PER_S, _doubles(block, layout.position),
                 _doubles(block, layout.velocity), _doubles(block, layout.effort))
    for i in slow:
        msg = deserialize_checked(deserialize, raws[i], JOINT_STATE_TYPE, JOINT_STATES)
        out.fill(i, list(msg.name), msg.header.stamp.sec + msg.header.stamp.nanosec / NS_PER_S,
                 msg.position, msg.velocity, msg.effort)
    return JointStates(t_stamp=out.t_stamp, t_recv=t_recv_ns / NS_PER_S, **out.columns)


def _template_agrees(layout: _JointStateLayout, raw: bytes,
                     deserialize: Callable[[bytes, str], Any]) -> bool:
    """Check the layout's reading of one message against rosbags' deserializer."""
    msg = deserialize_checked(deserialize, raw, JOINT_STATE_TYPE, JOINT_STATES)
    block = np.frombuffer(raw, dtype=np.uint8)[None, :]
    stamp = struct.unpack_from('<iI', raw, 4)
    return (tuple(msg.name) == layout.names
            and (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp
            and np.array_equal(_doubles(block, layout.position)[0], msg.position)
            and np.array_equal(_doubles(block, layout.velocity)[0], msg.velocity)
            and np.array_equal(_doubles(block, layout.effort)[0], msg.effort))


def decode_float64(raws: Sequence[bytes], deserialize: Callable[[bytes, str], Any],
                   label: str) -> np.ndarray:
    """Decode std_msgs/Float64 CDR messages: 12 little-endian bytes at once, others singly."""
    values = np.full(len(raws), np.nan)
    for length, idx in _length_groups(raws):
        block = _stack(raws, idx, length)
        fast = np.zeros(idx.size, dtype=bool)
        if length == FLOAT64_SIZE:
            fast = np.all(block[:, :2] == np.frombuffer(LITTLE_ENDIAN, np.uint8), axis=1)
            values[idx[fast]] = np.ascontiguousarray(block[fast, 4:12]).view('<f8')[:, 0]
            first = int(np.argmax(fast))
            if fast.any() and deserialize_checked(
                    deserialize, raws[idx[first]], FLOAT64_TYPE, label).data != values[idx[first]]:
                fast[:] = False
        for i in idx[~fast]:
            values[i] = deserialize_checked(deserialize, raws[i], FLOAT64_TYPE, label).data
    return values


def deserialize_checked(deserialize: Callable[[bytes, str], Any], raw: bytes, msgtype: str,
                        label: str) -> Any:
    """Deserialize one message with rosbags; BagError in our words if its bytes do not fit."""
    try:
        return deserialize(raw, msgtype)
    except READ_ERRORS as err:
        raise UndecodableMessage(
            f'cannot decode a {label} message as {msgtype}: its bytes do not fit the type (a '
            'damaged message, or another definition of the type)', label) from err


def joint_state_usable(msg: Any) -> bool:
    """Whether a decoded JointState has the cart and pendulum joints and a position each."""
    names = list(msg.name)
    return (CART_JOINT in names and PENDULUM_JOINT in names
            and len(msg.position) == len(names))
