"""
The CDR bytes of the live topics, read and written with ``struct`` alone (standard library only).

- ``JointStateReader`` / ``read_joint_state``: the fields the controller uses of a serialized
  ``sensor_msgs/JointState``. The controller takes each state as the bytes DDS delivered
  (``ipc_lmi/ros/gid_subscription.py``, for the writer GID); building rclpy's Python message
  from them (``rclpy.serialization.deserialize_message``: a ``JointState``, its ``Header`` and
  ``Time``, three arrays, setters that check every element) was the largest single cost of a
  cycle, about 170 us of CPU on this VM (docs/controller.md, "Executors").
- ``JointStateWriter``: the plant's states, serialized once per period from a precompiled
  ``struct`` and published as bytes (docs/plant.md, "CPU at real time").
- ``read_float64``: the plant's ``motor_voltage`` commands, taken as bytes.

Why not rosbags' deserializer (``Typestore.deserialize_cdr``, which the bag analysis uses): it
refuses valid messages that rmw_fastrtps serialized with more than 3 bytes of trailing padding
("CDR message size mismatch", e.g. rclpy's bytes of a JointState with an empty ``effort``), so a
correct writer's state would be dropped; and it decodes ``effort``, which is not used.

The layout is classic CDR (XCDR1, what rmw_fastrtps writes): a 4-byte encapsulation header
(``00 01`` little-endian, ``00 00`` big-endian, then two option bytes), then each field aligned
to its own size relative to the end of that header: ``stamp.sec`` int32, ``stamp.nanosec``
uint32, ``frame_id`` (uint32 length with its NUL, bytes), ``name`` (uint32 count, each a
string as above), ``position``, ``velocity`` and ``effort`` (uint32 count, float64 each,
aligned to 8); the reader stops before ``effort``. The bytes come from any writer on the
topic: every length is checked against the buffer, and anything that does not fit is refused
with a reason, never raised.
"""
from __future__ import annotations

import struct
from typing import NamedTuple, Sequence

HEADER_SIZE = 4
_STAMP_END = HEADER_SIZE + 8   # the stamp (int32 sec, uint32 nanosec) follows the header
LITTLE_ENDIAN = b'\x00\x01'   # the first two header bytes: classic CDR, little-endian
BIG_ENDIAN = b'\x00\x00'
# A Float64: the header, then its 8 bytes; a writer may pad the message to a multiple of 4
# (XCDR1 says how many bytes in the header's options), which 12 already is.
FLOAT64_SIZE = HEADER_SIZE + 8
NS_PER_S = 1_000_000_000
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
    if kind not in (LITTLE_ENDIAN, BIG_ENDIAN):
        return f'not classic CDR (encapsulation {kind.hex()})', None
    order = '<' if kind == LITTLE_ENDIAN else '>'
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


def _arrays_layout(offset: int, counts: Sequence[int]) -> str:
    """
    Return the ``struct`` format of float64 arrays from ``offset`` on, past the header.

    Each is a uint32 count aligned to 4, then its doubles aligned to 8.
    """
    layout = ''
    for count in counts:
        pad = -offset % 4
        layout += 'x' * pad + 'I'
        offset += pad + 4
        if count:
            pad = -offset % 8
            layout += 'x' * pad + f'{count}d'
            offset += pad + 8 * count
    return layout


def _tail_struct(order: str, at: int, positions: int, velocities: int) -> struct.Struct:
    """Return the struct of the counts and doubles from buffer index ``at`` on (CDR padding)."""
    return struct.Struct(order + _arrays_layout(at - HEADER_SIZE, (positions, velocities)))


class JointStateReader:
    """
    ``read_joint_state`` for a stream whose messages share their layout (one plant's states).

    A message whose bytes up to its positions equal the last good message's (same header,
    frame id and names) and whose counts are the same is read with one precompiled ``struct``;
    any other goes through ``read_joint_state``'s checks and, if good, gives the new layout.
    Both ways give the same result (test_cdr.py), at a fraction of the cost.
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


class JointStateWriter:
    """
    Serialize JointStates of fixed joint names and frame id, as rmw_fastrtps does, from values.

    What the plant publishes each period (``Publisher.publish`` takes serialized bytes). The
    rclpy way, a ``JointState`` whose three arrays go through setters that check every element
    and a conversion of the whole message to C before serializing, cost the plant 80-100 us
    more per state than these bytes at real time (docs/plant.md, "Performance"). Everything
    but the stamp and the values is the same in every message, so a message is one
    precompiled ``struct``: little-endian classic CDR, padding zeroed. test_cdr.py checks the
    bytes against rosbags' serializer and rclpy's deserializer.
    """

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        body = bytearray(8)            # after the header: the stamp, written per message

        def pad(align: int) -> None:
            body.extend(bytes(-len(body) % align))

        def string(text: str) -> None:
            encoded = text.encode('utf-8') + b'\x00'
            pad(4)
            body.extend(struct.pack('<I', len(encoded)) + encoded)

        string(frame_id)
        pad(4)
        body.extend(struct.pack('<I', len(names)))
        for name in names:
            string(name)
        self._middle = bytes(body[8:])
        self._count = len(names)
        # The header, the stamp, the fixed middle, then position, velocity and effort.
        self._struct = struct.Struct(f'<4siI{len(self._middle)}s'
                                     + _arrays_layout(len(body), [len(names)] * 3))

    @property
    def size(self) -> int:
        """Bytes per message."""
        return self._struct.size

    def write(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
              effort: Sequence[float]) -> bytes:
        """Return the bytes of one state; each array has one value per joint name."""
        count = self._count
        if not len(position) == len(velocity) == len(effort) == count:
            raise ValueError(f'{count} joints, got {len(position)} positions, '
                             f'{len(velocity)} velocities and {len(effort)} efforts')
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return self._struct.pack(LITTLE_ENDIAN + b'\x00\x00', sec, nanosec, self._middle,
                                 count, *position, count, *velocity, count, *effort)


_FLOAT64 = {LITTLE_ENDIAN: struct.Struct('<d'), BIG_ENDIAN: struct.Struct('>d')}


def read_float64(data: bytes) -> float | None:
    """Return the value of a serialized ``std_msgs/Float64``, or None if the bytes are not one."""
    value = _FLOAT64.get(data[:2])
    if value is None or not FLOAT64_SIZE <= len(data) <= FLOAT64_SIZE + 3:
        return None
    return float(value.unpack_from(data, HEADER_SIZE)[0])
