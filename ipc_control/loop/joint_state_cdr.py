"""
Read the fields the controller uses straight from a serialized ``sensor_msgs/JointState``.

Pure (standard library only). The controller takes each state as the bytes DDS delivered
(``ipc_lmi/ros/gid_subscription.py``, for the writer GID); building rclpy's Python message from
them (``rclpy.serialization.deserialize_message``: a ``JointState``, its ``Header`` and
``Time``, three arrays, setters that check every element) was the largest single cost of a
cycle, about 170 us of CPU on this VM (docs/controller.md, "Executors"). This reads the stamp,
the names, the positions and the velocities with ``struct`` and nothing else.

Why not rosbags' deserializer (``Typestore.deserialize_cdr``, which the bag analysis uses): it
refuses valid messages that rmw_fastrtps serialized with more than 3 bytes of trailing padding
("CDR message size mismatch", e.g. rclpy's bytes of a JointState with an empty ``effort``), so a
correct writer's state would be dropped; and it decodes ``effort``, which is not used.

The layout is classic CDR (XCDR1, what rmw_fastrtps writes): a 4-byte encapsulation header
(``00 01`` little-endian, ``00 00`` big-endian, then two option bytes), then each field aligned
to its own size relative to the end of that header: ``stamp.sec`` int32, ``stamp.nanosec``
uint32, ``frame_id`` (uint32 length with its NUL, bytes), ``name`` (uint32 count, each a
string as above), ``position`` and ``velocity`` (uint32 count, float64 each, aligned to 8);
``effort`` is not read. The bytes come from any writer on the topic: every length is checked
against the buffer, and anything that does not fit is refused with a reason, never raised.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

HEADER_SIZE = 4
_STAMP_END = HEADER_SIZE + 8   # the stamp (int32 sec, uint32 nanosec) follows the header
_LITTLE, _BIG = b'\x00\x01', b'\x00\x00'
# The most names a state may list: far beyond the two joints, small enough that a forged count
# cannot make the reader build a huge list.
MAX_NAMES = 64


class JointStateFields(NamedTuple):
    """What the controller reads of one JointState."""

    stamp: float                  # header.stamp in seconds
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]


# Per byte order: (uint32, int32 + uint32 of the stamp).
_STRUCTS = {order: (struct.Struct(order + 'I'), struct.Struct(order + 'iI')) for order in '<>'}


class _Reader:
    """A cursor over one serialized message; ``ValueError`` when a field does not fit."""

    __slots__ = ('_data', '_size', '_at', '_order', '_u32')

    def __init__(self, data: bytes, order: str) -> None:
        self._data = data
        self._size = len(data)
        self._at = 0          # relative to the end of the encapsulation header
        self._order = order
        self._u32 = _STRUCTS[order][0]

    def _take(self, size: int, align: int) -> int:
        """Return the buffer index of the next ``size`` bytes aligned to ``align``."""
        at = self._at + (-self._at % align)
        end = at + size
        if end + HEADER_SIZE > self._size:
            raise ValueError(f'truncated at byte {at + HEADER_SIZE} ({self._size} bytes)')
        self._at = end
        return at + HEADER_SIZE

    def stamp(self) -> float:
        sec, nanosec = _STRUCTS[self._order][1].unpack_from(self._data, self._take(8, 4))
        return sec + nanosec * 1e-9

    def uint32(self) -> int:
        return int(self._u32.unpack_from(self._data, self._take(4, 4))[0])

    def string(self) -> str:
        length = self.uint32()
        if length == 0:
            raise ValueError('a string without its terminating NUL')
        at = self._take(length, 1)
        if self._data[at + length - 1] != 0:
            raise ValueError('a string not terminated by NUL')
        return self._data[at:at + length - 1].decode('utf-8')

    @property
    def at(self) -> int:
        """Return the buffer index the next field starts from (before its alignment)."""
        return self._at + HEADER_SIZE

    def doubles(self) -> tuple[float, ...]:
        count = self.uint32()
        if count == 0:
            return ()
        if count > self._size // 8:
            raise ValueError(f'{count} doubles do not fit in {self._size} bytes')
        return struct.unpack_from(f'{self._order}{count}d', self._data, self._take(8 * count, 8))


def read_joint_state(data: bytes) -> JointStateFields | str:
    """Return the fields of a serialized JointState, or why the bytes are not one."""
    return _read(data)[0]


class _Layout(NamedTuple):
    """What a message shares with the last good one, up to its positions, and what follows."""

    header: bytes                 # the encapsulation header
    middle: bytes                 # from the end of the stamp to the end of the names
    names: tuple[str, ...]        # read from ``middle``
    names_end: int                # buffer index where ``middle`` ends
    stamp: struct.Struct          # the stamp's two fields, in the message's byte order
    tail: struct.Struct           # counts and doubles from ``names_end`` on, padded as CDR
    positions: int
    velocities: int


def _read(data: bytes) -> tuple[JointStateFields | str, _Layout | None]:
    """Return what ``read_joint_state`` returns, and the layout of a message read."""
    if len(data) < HEADER_SIZE:
        return f'{len(data)} bytes: no CDR header', None
    kind = data[:2]
    if kind not in (_LITTLE, _BIG):
        return f'not classic CDR (encapsulation {kind.hex()})', None
    order = '<' if kind == _LITTLE else '>'
    reader = _Reader(data, order)
    try:
        stamp = reader.stamp()
        reader.string()                       # frame_id: not used
        count = reader.uint32()
        if count > MAX_NAMES:
            return f'{count} joint names (at most {MAX_NAMES})', None
        names = tuple(reader.string() for _ in range(count))
        names_end = reader.at
        position = reader.doubles()
        velocity = reader.doubles()
    except (ValueError, UnicodeDecodeError) as err:
        return f'undecodable JointState: {err}', None
    fields = JointStateFields(stamp, names, position, velocity)
    return fields, _Layout(data[:HEADER_SIZE], data[_STAMP_END:names_end], names, names_end,
                           _STRUCTS[order][1],
                           _tail_struct(order, names_end, len(position), len(velocity)),
                           len(position), len(velocity))


def _tail_struct(order: str, at: int, positions: int, velocities: int) -> struct.Struct:
    """Return the struct of the counts and doubles from buffer index ``at`` on (CDR padding)."""
    layout, offset = order, at - HEADER_SIZE
    for count in (positions, velocities):
        pad = -offset % 4
        layout += 'x' * pad + 'I'
        offset += pad + 4
        if count:
            pad = -offset % 8
            layout += 'x' * pad + f'{count}d'
            offset += pad + 8 * count
    return struct.Struct(layout)


class JointStateReader:
    """
    ``read_joint_state`` for a stream whose messages share their layout (one plant's states).

    A message whose bytes up to its positions equal the last good message's (same header,
    frame id and names) and whose counts are the same is read with one precompiled ``struct``;
    any other goes through ``read_joint_state``'s checks and, if good, gives the new layout.
    Both ways give the same result (test_joint_state_cdr.py), at a fraction of the cost.
    """

    def __init__(self) -> None:
        self._layout: _Layout | None = None

    def read(self, data: bytes) -> JointStateFields | str:
        """Return the fields of a serialized JointState, or why the bytes are not one."""
        layout = self._layout
        if (layout is not None and data[:HEADER_SIZE] == layout.header
                and data[_STAMP_END:layout.names_end] == layout.middle):
            try:
                values = layout.tail.unpack_from(data, layout.names_end)
            except struct.error:
                values = ()   # truncated: the full reader below says where
            positions = layout.positions
            if values and values[0] == positions and values[positions + 1] == (
                    layout.velocities):
                sec, nanosec = layout.stamp.unpack_from(data, HEADER_SIZE)
                return JointStateFields(sec + nanosec * 1e-9, layout.names,
                                        values[1:positions + 1], values[positions + 2:])
        fields, found = _read(data)
        if found is not None:
            self._layout = found   # a bad message leaves the last good layout in use
        return fields
