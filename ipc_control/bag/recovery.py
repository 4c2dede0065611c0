"""
Recover the bag of a killed recorder: MCAP rewritten, sqlite3 repaired, metadata rebuilt.

Pure (no ROS). ``recover()`` makes a bag that ``ipc_control.bag.writer`` (or a killed Jazzy
``ros2 bag record``) left without ``metadata.yaml`` readable again: it rewrites each incomplete
MCAP file from its complete records (the original is kept as ``<file>.damaged``), rolls back /
checkpoints sqlite3 journals, and rebuilds ``metadata.yaml`` from the storage files. The MCAP
records are parsed here from the public specification (https://mcap.dev/spec).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from io import BytesIO
import os
from pathlib import Path
import shutil
import sqlite3
import struct
from typing import Any, BinaryIO, Iterator, Sequence

from backports.zstd import decompress as zstd_decompress, ZstdError
from ipc_control.bag.writer import METADATA_VERSION, ROS_DISTRO, SUFFIX
from ipc_lmi.errors import BagError
from lz4.frame import decompress as lz4_decompress
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import get_types_from_msg, get_typestore, Stores, TypesysError
import yaml

MCAP_MAGIC = b'\x89MCAP0\r\n'
DAMAGED_SUFFIX = '.damaged'
RECOVERED_BY = 'ipc_lmi record recover'

# MCAP record opcodes (https://mcap.dev/spec).
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
RECORD_HEAD = struct.Struct('<BQ')
MESSAGE_HEAD = struct.Struct('<HIQQ')
CHUNK_HEAD = struct.Struct('<QQQI')


@dataclass
class RecoveryResult:
    """What recover() did: files kept, rebuilt or repaired, and the messages now readable."""

    path: Path
    actions: list[str] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    nothing_to_do: bool = False

    @property
    def message_count(self) -> int:
        return sum(self.topics.values())


def _bag_opens(path: Path) -> bool:
    try:
        with Reader(path) as reader:
            _ = reader.message_count
        return True
    except (ReaderError, FileNotFoundError, OSError, ValueError, KeyError, TypeError,
            AssertionError, struct.error):
        return False


def _storage_files(path: Path) -> tuple[str, list[Path]]:
    files = sorted((p for p in path.iterdir() if p.suffix in SUFFIX.values() and p.is_file()),
                   key=_split_order)
    kinds = {p.suffix for p in files}
    if not files:
        raise BagError(f'{path} holds no .mcap or .db3 storage file: nothing to recover')
    if len(kinds) > 1:
        raise BagError(f'{path} mixes .mcap and .db3 files; recover them separately')
    return ('mcap' if kinds == {'.mcap'} else 'sqlite3'), files


def _split_order(path: Path) -> tuple[int, str]:
    """Order split files like rosbag2 numbers them: name_0, name_1, ..., name_10."""
    stem = path.stem
    tail = stem.rsplit('_', 1)[-1]
    return (int(tail) if tail.isdigit() else -1, stem)


def recover(path: str | Path) -> RecoveryResult:
    """
    Make the bag of a killed recorder readable; a bag that opens already is left alone.

    Raises BagError when there is no storage file or nothing can be salvaged.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'no such bag directory: {path}')
    result = RecoveryResult(path)
    if (path / 'metadata.yaml').exists() and _bag_opens(path):
        result.nothing_to_do = True
        with Reader(path) as reader:
            result.topics = {c.topic: c.msgcount for c in reader.connections}
        return result
    storage, files = _storage_files(path)
    for file in files:
        if storage == 'mcap':
            if _bag_opens(file):
                result.actions.append(f'{file.name}: complete, kept')
            else:
                count, reason = _rewrite_mcap(file)
                result.actions.append(f'{file.name}: rebuilt from {count} complete messages '
                                      f'({reason}); original kept as {file.name}'
                                      f'{DAMAGED_SUFFIX}')
        else:
            result.actions.append(f'{file.name}: {_repair_sqlite(file)}')
    metadata = _rebuild_metadata(path, storage, files)
    old = path / 'metadata.yaml'
    if old.exists():
        old.replace(path / 'metadata.yaml.broken')
        result.actions.append('old metadata.yaml did not open; kept as metadata.yaml.broken')
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(metadata, sort_keys=False), encoding='utf8')
    tmp.replace(path / 'metadata.yaml')
    result.actions.append('metadata.yaml rebuilt')
    if not _bag_opens(path):
        raise BagError(f'{path}: the rebuilt bag still does not open')
    with Reader(path) as reader:
        result.topics = {c.topic: c.msgcount for c in reader.connections}
    return result


def _read_records(bio: BinaryIO, end: int) -> Iterator[tuple[int, bytes]]:
    """Yield (opcode, body) of complete MCAP records; stop at the first truncated one."""
    while bio.tell() + RECORD_HEAD.size <= end:
        opcode, length = RECORD_HEAD.unpack(bio.read(RECORD_HEAD.size))
        if bio.tell() + length > end:
            return
        yield opcode, bio.read(length)


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from('<I', body, pos)
    return body[pos + 4:pos + 4 + length].decode(), pos + 4 + length


def _chunk_records(body: bytes) -> Iterator[tuple[int, bytes]]:
    _, _, size, _ = CHUNK_HEAD.unpack_from(body, 0)
    compression, pos = _string(body, CHUNK_HEAD.size)
    (compressed_size,) = struct.unpack_from('<Q', body, pos)
    data = body[pos + 8:pos + 8 + compressed_size]
    if compression == 'zstd':
        data = zstd_decompress(data)
    elif compression == 'lz4':
        data = lz4_decompress(data)
    elif compression:
        raise ValueError(f'unknown chunk compression {compression!r}')
    if len(data) != size:
        raise ValueError('chunk size mismatch')
    yield from _read_records(BytesIO(data), size)


class _Salvage:
    """Copy the complete records of a damaged MCAP file into a new rosbags Writer."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, Any] = {}
        self.count = 0

    def record(self, opcode: int, body: bytes) -> None:
        if opcode == OP_SCHEMA:
            (schema_id,) = struct.unpack_from('<H', body, 0)
            name, pos = _string(body, 2)
            _, pos = _string(body, pos)  # encoding: ros2msg
            msgdef, _ = _string(body, pos)
            self.schemas[schema_id] = (name, msgdef)
        elif opcode == OP_CHANNEL:
            self._channel(body)
        elif opcode == OP_MESSAGE:
            channel_id, _, log_time, _ = MESSAGE_HEAD.unpack_from(body, 0)
            if channel_id in self.channels:
                self.writer.write(self.channels[channel_id], log_time,
                                  body[MESSAGE_HEAD.size:])
                self.count += 1
        elif opcode == OP_CHUNK:
            for inner in _chunk_records(body):
                self.record(*inner)

    def _channel(self, body: bytes) -> None:
        channel_id, schema_id = struct.unpack_from('<HH', body, 0)
        topic, pos = _string(body, 4)
        encoding, pos = _string(body, pos)
        (meta_len,) = struct.unpack_from('<I', body, pos)
        meta, end, qos = {}, pos + 4 + meta_len, []
        pos += 4
        while pos < end:
            key, pos = _string(body, pos)
            meta[key], pos = _string(body, pos)
        if meta.get('offered_qos_profiles'):
            qos = parse_qos(meta['offered_qos_profiles'])
        msgtype, msgdef = self.schemas[schema_id]
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(msgdef, msgtype))
        self.channels[channel_id] = self.writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=store.hash_rihs01(msgtype),
            serialization_format=encoding, offered_qos_profiles=qos)


def _rewrite_mcap(file: Path) -> tuple[int, str]:
    """Rewrite ``file`` from its complete records; keep the original as ``.damaged``."""
    work = file.parent / f'.recover-{file.stem}'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    out_dir = work / file.stem
    reason = 'end of file'
    writer = Writer(out_dir, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    salvage = _Salvage(writer)
    try:
        with file.open('rb') as bio:
            size = os.fstat(bio.fileno()).st_size
            if size < len(MCAP_MAGIC):
                raise BagError(f'{file} is empty: the recorder stopped before its first flush')
            if bio.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{file} is not an MCAP file (bad magic)')
            try:
                for opcode, body in _read_records(bio, size):
                    if opcode in (OP_DATA_END, OP_FOOTER):
                        reason = 'data end'
                        break
                    if opcode != OP_HEADER:
                        salvage.record(opcode, body)
                else:
                    reason = ('truncated record at the end' if bio.tell() < size
                              else 'file ends after a complete record')
            except (ValueError, KeyError, struct.error, ZstdError, RuntimeError,
                    TypesysError, WriterError) as err:
                reason = f'stopped at a damaged record: {err}'
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work, ignore_errors=True)
        raise
    if not salvage.count:
        shutil.rmtree(work, ignore_errors=True)
        raise BagError(f'{file}: no complete message could be salvaged ({reason})')
    file.replace(file.with_name(file.name + DAMAGED_SUFFIX))
    (out_dir / f'{file.stem}.mcap').replace(file)
    shutil.rmtree(work)
    return salvage.count, reason


def _repair_sqlite(file: Path) -> str:
    """Roll back an interrupted transaction, fold a WAL back in, and check the database."""
    journal = file.with_name(file.name + '-journal').exists()
    wal = file.with_name(file.name + '-wal').exists()
    try:
        conn = sqlite3.connect(file)
        try:
            conn.execute('PRAGMA wal_checkpoint(TRUNCATE)')
            (check,) = conn.execute('PRAGMA integrity_check').fetchone()
            tables = {row[0] for row in conn.execute(
                "SELECT name FROM sqlite_master WHERE type='table'")}
        finally:
            conn.close()
    except sqlite3.Error as err:
        raise BagError(f'{file}: cannot repair the sqlite3 database: {err}') from err
    if check != 'ok':
        raise BagError(f'{file}: sqlite3 integrity check failed: {check}')
    if not {'messages', 'topics'} <= tables:
        raise BagError(f'{file}: not a rosbag2 database (tables {sorted(tables)})')
    done = []
    if journal:
        done.append('interrupted transaction rolled back')
    if wal:
        done.append('write-ahead log checkpointed')
    return ', '.join(done) or 'database consistent'


def _rebuild_metadata(path: Path, storage: str, files: Sequence[Path]) -> dict[str, Any]:
    """Build a version 9 metadata.yaml dict from the storage files themselves."""
    topics: dict[tuple[str, str], dict[str, Any]] = {}
    file_entries = []
    starts, ends = [], []
    for file in files:
        with Reader(file) as reader:
            for conn in reader.connections:
                ext = conn.ext
                if not isinstance(ext, ConnectionExtRosbag2):  # a rosbag2 reader's always are
                    raise BagError(f'{file}: topic {conn.topic} is not a rosbag2 connection')
                entry = topics.setdefault((conn.topic, conn.msgtype), {
                    'topic_metadata': {
                        'name': conn.topic, 'type': conn.msgtype,
                        'serialization_format': ext.serialization_format,
                        'offered_qos_profiles': dump_qos_v9(ext.offered_qos_profiles),
                        'type_description_hash': conn.digest or _hash_from_msgdef(conn),
                    },
                    'message_count': 0,
                })
                entry['message_count'] += conn.msgcount
            count = reader.message_count
            start = reader.start_time if count else 0
            duration = reader.end_time - 1 - start if count else 0
            file_entries.append({'path': file.name,
                                 'starting_time': {'nanoseconds_since_epoch': start},
                                 'duration': {'nanoseconds': duration},
                                 'message_count': count})
            if count:
                starts.append(start)
                ends.append(start + duration)
    start = min(starts) if starts else 0
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': storage,
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(entry['message_count'] for entry in topics.values()),
        'topics_with_message_count': list(topics.values()),
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file.name for file in files],
        'files': file_entries,
        'custom_data': {'recovered_by': RECOVERED_BY},
        'ros_distro': ROS_DISTRO,
    }}


def _hash_from_msgdef(conn: Any) -> str:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store.hash_rihs01(conn.msgtype)
