"""
Check an MCAP storage file record by record: chunk CRCs, record structure, the summary.

Pure (no ROS). MCAP (https://mcap.dev/spec) keeps a CRC-32 of each chunk's uncompressed
records in the chunk's header (0 means none). ``ipc_control.bag.writer`` writes it (rosbags'
own writer writes 0); rosbags' reader checks a non-zero one, but only for the chunks it reads,
and says only "Chunk checksum mismatch". This module checks every chunk and the parts of the
file no CRC covers (record lengths, the summary's chunk index, channels and schemas, the
footer), and says where the damage is: which chunk, the receive times and topics of its
messages, how many. ``McapWalk`` yields the records of the data section with every chunk
checked (``recover`` copies the verified ones only); ``check_mcap`` sums a file up.

After a record whose length cannot be right, the walk looks for the next chunk whose structure
and CRC (or, in a file without CRCs, structure) hold and goes on from there.
"""
from __future__ import annotations

from binascii import crc32
from dataclasses import dataclass, field
import mmap
from pathlib import Path
import struct
from typing import Iterator

from backports.zstd import ZstdDecompressor, ZstdError
from ipc_lmi.errors import BagError
from lz4.frame import decompress as lz4_decompress

MCAP_MAGIC = b'\x89MCAP0\r\n'
RECORD_HEAD = struct.Struct('<BQ')
# Chunk body: message start time, end time, uncompressed size, CRC; then the compression
# name (string) and the compressed size (uint64).
CHUNK_HEAD = struct.Struct('<QQQI')
CRC_OFFSET = RECORD_HEAD.size + 24  # of the CRC in a chunk record, from the opcode
MESSAGE_HEAD = struct.Struct('<HIQQ')
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL = 0x01, 0x02, 0x03, 0x04
OP_MESSAGE, OP_CHUNK = 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET = 0x0B, 0x0C, 0x0D, 0x0E
OP_DATA_END = 0x0F
DATA_OPS = frozenset({OP_HEADER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX,
                      OP_ATTACHMENT, OP_METADATA, OP_DATA_END})
COMPRESSIONS = ('', 'zstd', 'lz4')
# Larger chunks are taken for damage (rosbags closes a chunk at 1 MiB, rosbag2 at 768 KiB).
MAX_CHUNK_BYTES = 1 << 28
MAX_NAME_BYTES = 16
# How many damaged places an error message names before "and N more".
NAMED_DAMAGE = 3

VERIFIED, NO_CRC, CRC_MISMATCH, UNDECODABLE = 'verified', 'no CRC', 'CRC mismatch', 'undecodable'


@dataclass
class Chunk:
    """One chunk of the data section, as its header says, with what checking it found."""

    index: int
    offset: int
    length: int
    start_ns: int
    end_ns: int
    crc: int
    status: str
    compression: str = ''
    compressed_size: int = 0
    uncompressed_size: int = 0
    # Message index records after the chunk: channel id -> (record offset, message count).
    indexes: dict[int, tuple[int, int]] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(count for _, count in self.indexes.values())


@dataclass(frozen=True)
class Damage:
    """A place of the file that cannot be trusted, in words."""

    offset: int
    what: str


@dataclass
class McapCheck:
    """What ``check_mcap`` found in one file."""

    path: Path
    size: int
    chunks: list[Chunk] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    topics: dict[int, str] = field(default_factory=dict)
    finished: bool = False

    @property
    def has_crcs(self) -> bool:
        return any(chunk.crc for chunk in self.chunks)

    def trusted(self, chunk: Chunk) -> bool:
        """Whether a chunk's messages can be kept: CRC verified, or a file without CRCs."""
        return chunk.status == VERIFIED or (chunk.status == NO_CRC and not self.has_crcs)

    @property
    def bad_chunks(self) -> list[Chunk]:
        return [chunk for chunk in self.chunks if not self.trusted(chunk)]

    @property
    def origin_ns(self) -> int:
        """Return the first receive time of the chunks (trusted ones if any; 0 without any)."""
        starts = [c.start_ns for c in self.chunks if c.message_count and c.start_ns <= c.end_ns]
        trusted = [c.start_ns for c in self.chunks if self.trusted(c) and c.message_count]
        return min(trusted or starts or [0])

    def describe(self, chunk: Chunk) -> str:
        """Say where a chunk is: its number, receive times, topics and message count."""
        origin = self.origin_ns
        times = ''
        if origin and chunk.end_ns >= chunk.start_ns >= origin:
            times = (f', receive times {(chunk.start_ns - origin) / 1e9:.3f}-'
                     f'{(chunk.end_ns - origin) / 1e9:.3f} s into the file')
        names = sorted({self.topics.get(cid, f'channel {cid}') for cid in chunk.indexes})
        topics = f', {", ".join(names)}' if names else ''
        count = chunk.message_count
        count_text = (f', {count} message{"" if count == 1 else "s"}' if chunk.indexes else '')
        return (f'chunk {chunk.index + 1} of {len(self.chunks)} '
                f'({chunk.status}{times}{topics}{count_text})')

    def problems(self) -> list[str]:
        """Every damaged place in words, chunks first."""
        return ([self.describe(c) for c in self.bad_chunks]
                + [f'{d.what} at byte {d.offset}' for d in self.damage])

    def summary(self) -> str:
        """One sentence naming the damage (the first few places), or '' when there is none."""
        problems = self.problems()
        if not problems:
            return ''
        more = len(problems) - NAMED_DAMAGE
        named = '; '.join(problems[:NAMED_DAMAGE]) + (f'; and {more} more' if more > 0 else '')
        return f'{self.path.name} is damaged (its bytes changed after recording): {named}'


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    """Decompress a chunk, never to more than one byte beyond its stated size."""
    if compression == 'zstd':
        return bytes(ZstdDecompressor().decompress(data, max_length=size + 1))
    if compression == 'lz4':
        return bytes(lz4_decompress(data))
    return bytes(data)


def chunk_records(data: bytes) -> Iterator[tuple[int, bytes]]:
    """Yield (opcode, body) of the records in a chunk's uncompressed data; stop at a bad one."""
    pos, size = 0, len(data)
    while pos + RECORD_HEAD.size <= size:
        opcode, length = RECORD_HEAD.unpack_from(data, pos)
        pos += RECORD_HEAD.size
        if pos + length > size:
            return
        yield opcode, data[pos:pos + length]
        pos += length


@dataclass(frozen=True)
class Record:
    """A top-level record of the data section; a chunk comes checked, with its records."""

    offset: int
    opcode: int
    body: bytes = b''
    chunk: Chunk | None = None
    # The chunk's uncompressed records (None when they could not be decompressed).
    data: bytes | None = None


class McapWalk:
    """
    The records of an MCAP file's data section, every chunk checked (iterate once).

    Yields a ``Record`` for each top-level record but message indexes (which go into their
    chunk's ``indexes``). After the walk, ``check`` holds what was found and ``end`` how the
    data section ended.
    """

    def __init__(self, path: Path, view: mmap.mmap | bytes) -> None:
        self.view = view
        self.check = McapCheck(path, len(view))
        self.end = 'end of file'
        self.summary_start = 0

    def __iter__(self) -> Iterator[Record]:
        view, size, pos = self.view, len(self.view), len(MCAP_MAGIC)
        last: Chunk | None = None
        while pos + RECORD_HEAD.size <= size:
            opcode, length = RECORD_HEAD.unpack_from(view, pos)
            body_at = pos + RECORD_HEAD.size
            if opcode not in DATA_OPS or body_at + length > size:
                if opcode in DATA_OPS and not self.check.finished:
                    self.end = 'truncated record at the end'
                    found = self._resync(pos + 1)
                    if found is None:
                        return
                    self.check.damage.append(Damage(pos, f'a record with a damaged length '
                                                         f'({found - pos} bytes skipped)'))
                else:
                    found = self._resync(pos + 1)
                    self.check.damage.append(Damage(pos, f'a damaged record (opcode {opcode:#04x})'
                                                         + ('' if found is None else
                                                            f', {found - pos} bytes skipped')))
                    if found is None:
                        self.end = 'stopped at a damaged record'
                        return
                pos = found
                continue
            if opcode == OP_CHUNK:
                parsed = self._chunk(pos, length)
                if parsed is None:
                    found = self._resync(pos + 1)
                    self.check.damage.append(Damage(pos, 'a chunk whose lengths do not agree'))
                    if found is None:
                        self.end = 'stopped at a damaged chunk'
                        return
                    pos = found
                    continue
                last, data = parsed
                self.check.chunks.append(last)
                yield Record(pos, opcode, chunk=last, data=data)
            elif opcode == OP_MESSAGE_INDEX:
                self._message_index(pos, view[body_at:body_at + length], last)
            elif opcode == OP_DATA_END:
                self.end = 'data end'
                self.summary_start = body_at + length
                return
            else:
                yield Record(pos, opcode, bytes(view[body_at:body_at + length]))
            pos = body_at + length

    def _message_index(self, pos: int, body: bytes, chunk: Chunk | None) -> None:
        if len(body) < 6 or chunk is None:
            self.check.damage.append(Damage(pos, 'a message index without its chunk'))
            return
        channel, records = struct.unpack_from('<HI', body, 0)
        if len(body) != 6 + records or records % 16:
            self.check.damage.append(Damage(pos, 'a message index whose lengths do not agree'))
            return
        chunk.indexes[channel] = (pos, records // 16)

    def chunk_at(self, pos: int, length: int) -> tuple[Chunk, bytes | None] | None:
        """Parse and check the chunk record at ``pos`` again (its records, decompressed)."""
        return self._chunk(pos, length)

    def _chunk(self, pos: int, length: int) -> tuple[Chunk, bytes | None] | None:
        """Parse and check the chunk record at ``pos``; None if its lengths do not agree."""
        view, body_at = self.view, pos + RECORD_HEAD.size
        if length < CHUNK_HEAD.size + 12:
            return None
        start, end, usize, crc = CHUNK_HEAD.unpack_from(view, body_at)
        (name_len,) = struct.unpack_from('<I', view, body_at + CHUNK_HEAD.size)
        if name_len > MAX_NAME_BYTES or usize > MAX_CHUNK_BYTES:
            return None
        at = body_at + CHUNK_HEAD.size + 4
        compression = bytes(view[at:at + name_len]).decode('ascii', 'replace')
        if compression not in COMPRESSIONS:
            return None
        (csize,) = struct.unpack_from('<Q', view, at + name_len)
        data_at = at + name_len + 8
        if data_at + csize != body_at + length or (not compression and csize != usize):
            return None
        chunk = Chunk(len(self.check.chunks), pos, length, start, end, crc, UNDECODABLE,
                      compression, csize, usize)
        try:
            data: bytes | None = _decompress(view[data_at:data_at + csize], compression, usize)
        except (ZstdError, RuntimeError, ValueError):
            data = None
        if data is not None and len(data) == usize:
            chunk.status = (NO_CRC if not crc else VERIFIED if crc32(data) == crc
                            else CRC_MISMATCH)
        else:
            data = None
        return chunk, data

    def _resync(self, start: int) -> int | None:
        """Return the offset of the next chunk whose structure (and CRC, if any) holds."""
        view, size = self.view, len(self.view)
        pos = view.find(bytes([OP_CHUNK]), start)
        while 0 <= pos and pos + RECORD_HEAD.size + CHUNK_HEAD.size + 12 <= size:
            (length,) = struct.unpack_from('<Q', view, pos + 1)
            if pos + RECORD_HEAD.size + length <= size:
                parsed = self._chunk(pos, length)
                if parsed is not None and parsed[0].status in (VERIFIED, NO_CRC):
                    return pos
            pos = view.find(bytes([OP_CHUNK]), pos + 1)
        return None


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from('<I', body, pos)
    return bytes(body[pos + 4:pos + 4 + length]).decode('utf-8', 'replace'), pos + 4 + length


def channel_topic(body: bytes) -> tuple[int, str]:
    """Return (channel id, topic) of a Channel record's body."""
    (channel_id,) = struct.unpack_from('<H', body, 0)
    topic, _ = _string(body, 4)
    return channel_id, topic


def open_mcap(path: Path) -> tuple[mmap.mmap, int]:
    """Map an MCAP file for reading after checking its magic; BagError in our words if not."""
    with path.open('rb') as bio:
        size = path.stat().st_size
        if size == 0:
            raise BagError(f'{path} is empty (0 bytes): the recorder stopped before its first '
                           'flush')
        head = bio.read(len(MCAP_MAGIC))
        if len(head) < len(MCAP_MAGIC):
            raise BagError(f'{path} is {size} bytes long: too short to be an MCAP file (a '
                           f'truncated header; an MCAP file starts with {len(MCAP_MAGIC)} '
                           'bytes of magic)')
        if head != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file (it does not start with the MCAP '
                           'magic bytes)')
        return mmap.mmap(bio.fileno(), 0, access=mmap.ACCESS_READ), size


def check_mcap(path: str | Path) -> McapCheck:
    """
    Check every chunk's CRC and the structure and summary of an MCAP file.

    A file cut short (what a killed recorder leaves) is not damage: ``finished`` is False
    then. Raises BagError when the file is empty, too short or not MCAP, or cannot be read.
    """
    path = Path(path)
    try:
        view, size = open_mcap(path)
    except OSError as err:
        raise BagError(f'cannot read {path}: {err.strerror or "unreadable"}') from err
    try:
        finished = size >= 2 * len(MCAP_MAGIC) and view[size - len(MCAP_MAGIC):] == MCAP_MAGIC
        walk = McapWalk(path, view)
        walk.check.finished = finished
        channel_bodies: dict[int, bytes] = {}
        schema_bodies: dict[int, bytes] = {}
        for record in walk:
            if record.chunk is None and record.opcode in (OP_CHANNEL, OP_SCHEMA):
                _definitions(RECORD_HEAD.pack(record.opcode, len(record.body)) + record.body,
                             channel_bodies, schema_bodies)
        # Definitions inside chunks: only the chunks with messages of a channel not yet
        # defined are read again (walking every message record would double the time).
        for chunk in walk.check.chunks:
            if walk.check.trusted(chunk) and not set(chunk.indexes) <= set(channel_bodies):
                parsed = walk.chunk_at(chunk.offset, chunk.length)
                if parsed is not None and parsed[1] is not None:
                    _definitions(parsed[1], channel_bodies, schema_bodies)
        walk.check.topics = {cid: channel_topic(body)[1] for cid, body in channel_bodies.items()}
        if finished:
            for cid, body in _check_summary(walk, channel_bodies, schema_bodies).items():
                walk.check.topics.setdefault(cid, channel_topic(body)[1])
        return walk.check
    finally:
        view.close()


def _definitions(data: bytes, channels: dict[int, bytes], schemas: dict[int, bytes]) -> None:
    for opcode, body in chunk_records(data):
        if opcode == OP_CHANNEL and len(body) >= 2:
            channels.setdefault(struct.unpack_from('<H', body, 0)[0], body)
        elif opcode == OP_SCHEMA and len(body) >= 2:
            schemas.setdefault(struct.unpack_from('<H', body, 0)[0], body)


def _check_summary(walk: McapWalk, channels: dict[int, bytes],
                   schemas: dict[int, bytes]) -> dict[int, bytes]:
    """
    Compare the summary (what readers trust) with the data section (what the CRCs cover).

    Returns the summary's channel records by id.
    """
    check, view = walk.check, walk.view
    size = len(view)
    footer_at = size - len(MCAP_MAGIC) - RECORD_HEAD.size - 20
    summary_channels: dict[int, bytes] = {}
    if walk.end != 'data end' or footer_at < walk.summary_start:
        check.damage.append(Damage(walk.summary_start, 'no readable data end record'))
        return summary_channels
    opcode, length = RECORD_HEAD.unpack_from(view, footer_at)
    summary_at, _, _ = struct.unpack_from('<QQI', view, footer_at + RECORD_HEAD.size)
    if (opcode, length) != (OP_FOOTER, 20) or summary_at not in (0, walk.summary_start):
        check.damage.append(Damage(footer_at, 'a damaged footer'))
        return summary_channels
    by_offset = {chunk.offset: chunk for chunk in check.chunks}
    indexed: set[int] = set()
    pos = walk.summary_start
    while pos + RECORD_HEAD.size <= footer_at:
        opcode, length = RECORD_HEAD.unpack_from(view, pos)
        body = bytes(view[pos + RECORD_HEAD.size:pos + RECORD_HEAD.size + length])
        if pos + RECORD_HEAD.size + length > footer_at:
            check.damage.append(Damage(pos, 'a summary record with a damaged length'))
            return summary_channels
        problem = ''
        if opcode == OP_CHUNK_INDEX:
            problem = _chunk_index_problem(body, by_offset, indexed)
        elif opcode == OP_CHANNEL and len(body) >= 2:
            known = channels.get(struct.unpack_from('<H', body, 0)[0])
            summary_channels.setdefault(struct.unpack_from('<H', body, 0)[0], body)
            problem = 'a summary channel that differs from the recorded one' if (
                known is not None and known != body) else ''
        elif opcode == OP_SCHEMA and len(body) >= 2:
            known = schemas.get(struct.unpack_from('<H', body, 0)[0])
            problem = 'a summary schema that differs from the recorded one' if (
                known is not None and known != body) else ''
        if problem:
            check.damage.append(Damage(pos, problem))
        pos += RECORD_HEAD.size + length
    if any(offset not in indexed for offset in by_offset):
        check.damage.append(Damage(walk.summary_start, 'a summary that misses chunks'))
    return summary_channels


def _chunk_index_problem(body: bytes, chunks: dict[int, Chunk], indexed: set[int]) -> str:
    """Say what is wrong with a Chunk Index record, against the chunk it points to ('' if fine)."""
    try:
        start, end, offset, length, map_len = struct.unpack_from('<QQQQI', body, 0)
        entries = dict(struct.iter_unpack('<HQ', body[36:36 + map_len]))
        pos = 36 + map_len
        (index_len,) = struct.unpack_from('<Q', body, pos)
        compression, pos = _string(body, pos + 8)
        csize, usize = struct.unpack_from('<QQ', body, pos)
    except (struct.error, ValueError):
        return 'a damaged chunk index'
    chunk = chunks.get(offset)
    if chunk is None:
        return 'a chunk index that points to no chunk'
    indexed.add(offset)
    mine = {cid: at for cid, (at, _) in chunk.indexes.items()}
    if ((start, end, length, compression, csize, usize) != (
            chunk.start_ns, chunk.end_ns, chunk.length + RECORD_HEAD.size, chunk.compression,
            chunk.compressed_size, chunk.uncompressed_size)
            or (chunk.indexes and (entries != mine or index_len != sum(
                RECORD_HEAD.size + 6 + 16 * count for _, count in chunk.indexes.values())))):
        return f'a chunk index that does not match chunk {chunk.index + 1}'
    return ''
