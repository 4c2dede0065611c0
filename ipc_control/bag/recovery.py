"""
Recover the bag of a killed recorder: MCAP rewritten, sqlite3 repaired, metadata rebuilt.

Pure (no ROS). ``recover()`` makes a bag that ``ipc_control.bag.writer`` (or a killed Jazzy
``ros2 bag record``) left without ``metadata.yaml`` readable again: it rewrites each incomplete
MCAP file from its complete records (the original is kept as ``<file>.damaged``), rolls back /
checkpoints sqlite3 journals, and rebuilds ``metadata.yaml`` from the storage files. The MCAP
records are parsed here from the public specification (https://mcap.dev/spec).

Damage: a chunk whose CRC fails (``ipc_control.bag.mcap_check``) is dropped, with its messages,
and said so; so is a chunk without a CRC in a file whose other chunks have one. A bag is left
alone only when it opens, every chunk verifies and metadata.yaml's counts are the files' own;
the counts reported are those of the messages in the storage files, not metadata's sums.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import shutil
import sqlite3
import struct
from typing import Any, Sequence

from backports.zstd import ZstdError
from ipc_control.bag.mcap_check import (
    channel_topic, check_mcap, chunk_records, MCAP_MAGIC, McapCheck, McapWalk, MESSAGE_HEAD,
    NAMED_DAMAGE, OP_CHANNEL, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_SCHEMA, open_mcap,
    RECORD_HEAD)
from ipc_control.bag.reader import check_metadata
from ipc_control.bag.writer import METADATA_VERSION, ROS_DISTRO, SUFFIX
from ipc_lmi.errors import BagError
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import get_types_from_msg, get_typestore, Stores, TypesysError
import yaml

DAMAGED_SUFFIX = '.damaged'
RECOVERED_BY = 'ipc_lmi record recover'


@dataclass
class RecoveryResult:
    """What recover() did: files kept, rebuilt or repaired, and the messages now readable."""

    path: Path
    actions: list[str] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    nothing_to_do: bool = False
    # Messages left out because no CRC verifies their chunk (as the message indexes count).
    dropped_messages: int = 0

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
    Make a killed recorder's or a damaged bag readable; a sound bag is left alone.

    Raises BagError when there is no storage file or nothing can be salvaged.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'no such bag directory: {path}')
    if not path.is_dir():
        raise BagError(f'{path} is a file, not a bag directory: give the folder that holds '
                       'metadata.yaml and the .mcap or .db3 files')
    result = RecoveryResult(path)
    storage, files = _storage_files(path)
    checks = {file: check_mcap(file) for file in files} if storage == 'mcap' else {}
    broken = _metadata_problem(path)
    damaged = {file for file, check in checks.items() if not check.finished or check.problems()}
    if broken is None and not damaged:
        counts = _counts(storage, files, checks)
        broken = _count_problem(path, counts)
        if broken is None:
            result.nothing_to_do = True
            result.topics = counts
            return result
    for file in files:
        if file in damaged:
            count, reason = _rewrite_mcap(file, checks[file], result)
            result.actions.append(f'{file.name}: rebuilt from {count} complete, verified '
                                  f'messages ({reason}); original kept as {file.name}'
                                  f'{DAMAGED_SUFFIX}')
        elif storage == 'mcap':
            result.actions.append(f'{file.name}: complete, ' + (
                "every chunk's CRC verified, kept" if checks[file].has_crcs else
                'kept (its chunks carry no CRC: not verifiable)'))
        else:
            result.actions.append(f'{file.name}: {_repair_sqlite(file)}')
    metadata = _rebuild_metadata(path, storage, files)
    old = path / 'metadata.yaml'
    if old.exists():
        old.replace(path / 'metadata.yaml.broken')
        result.actions.append(f'old metadata.yaml {broken or "named the damaged files"}; kept '
                              'as metadata.yaml.broken')
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(metadata, sort_keys=False), encoding='utf8')
    tmp.replace(path / 'metadata.yaml')
    result.actions.append('metadata.yaml rebuilt')
    if not _bag_opens(path):
        raise BagError(f'{path}: the rebuilt bag still does not open')
    result.topics = _counts(storage, files, {f: check_mcap(f) for f in checks})
    return result


def _metadata_problem(path: Path) -> str | None:
    """Say what is wrong with metadata.yaml, in words (None: it is sound and the bag opens)."""
    if not (path / 'metadata.yaml').exists():
        return 'is missing'
    try:
        check_metadata(path)
    except BagError as err:
        return f'did not do: {str(err).split(";")[0]}'
    if not _bag_opens(path):
        return 'did not open with the storage files'
    return None


def _count_problem(path: Path, counts: dict[str, int]) -> str | None:
    """Say how metadata.yaml's message counts differ from the storage files' (None: agree)."""
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        said = {entry['topic_metadata']['name']: int(entry['message_count'])
                for entry in info['topics_with_message_count']}
        total = int(info.get('message_count', sum(said.values())))
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return 'has unreadable message counts'
    if ({t: n for t, n in said.items() if n} != {t: n for t, n in counts.items() if n}
            or total != sum(counts.values())):
        return (f'says {total} messages, the storage files hold {sum(counts.values())}')
    return None


def _counts(storage: str, files: Sequence[Path], checks: dict[Path, McapCheck]) -> dict[str, int]:
    """Count the messages the storage files hold per topic (MCAP: in verified chunks)."""
    counts: dict[str, int] = {}
    for file in files:
        if storage == 'mcap':
            found = _mcap_counts(file, checks[file])
        else:
            found = _sqlite_counts(file)
        for topic, count in found.items():
            counts[topic] = counts.get(topic, 0) + count
    return counts


def _mcap_counts(file: Path, check: McapCheck) -> dict[str, int]:
    by_channel: dict[int, int] = {}
    topics: dict[int, str] = dict(check.topics)
    view, _ = open_mcap(file)
    try:
        for record in McapWalk(file, view):
            if record.chunk is not None:
                if record.data is None or not check.trusted(record.chunk):
                    continue
                for inner, body in chunk_records(record.data):
                    if inner == OP_MESSAGE and len(body) >= 2:
                        cid = struct.unpack_from('<H', body, 0)[0]
                        by_channel[cid] = by_channel.get(cid, 0) + 1
            elif record.opcode == OP_MESSAGE and len(record.body) >= 2:
                cid = struct.unpack_from('<H', record.body, 0)[0]
                by_channel[cid] = by_channel.get(cid, 0) + 1
            elif record.opcode == OP_CHANNEL:
                cid, topic = channel_topic(record.body)
                topics.setdefault(cid, topic)
    finally:
        view.close()
    return {topic: by_channel.get(cid, 0) for cid, topic in topics.items()}


def _sqlite_counts(file: Path) -> dict[str, int]:
    try:
        conn = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
        try:
            rows = conn.execute('SELECT topics.name, COUNT(messages.id) FROM topics LEFT JOIN '
                                'messages ON messages.topic_id = topics.id GROUP BY topics.id')
            return {str(name): int(count) for name, count in rows}
        finally:
            conn.close()
    except sqlite3.Error as err:
        raise BagError(f'{file}: cannot count its messages: {err}') from err


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from('<I', body, pos)
    return body[pos + 4:pos + 4 + length].decode(), pos + 4 + length


class _Salvage:
    """Copy the verified records of a damaged MCAP file into a new rosbags Writer."""

    def __init__(self, writer: Writer, summary: dict[int, dict[int, bytes]]) -> None:
        self.writer = writer
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, Any] = {}
        self.count = 0
        # Schemas and channels of the summary, for messages whose definitions were in a
        # dropped chunk (the summary was compared with every verified definition).
        self.summary = summary

    def record(self, opcode: int, body: bytes) -> None:
        if opcode == OP_SCHEMA:
            (schema_id,) = struct.unpack_from('<H', body, 0)
            name, pos = _string(body, 2)
            _, pos = _string(body, pos)  # encoding: ros2msg
            msgdef, _ = _string(body, pos)
            self.schemas.setdefault(schema_id, (name, msgdef))
        elif opcode == OP_CHANNEL:
            self._channel(body)
        elif opcode == OP_MESSAGE:
            channel_id, _, log_time, _ = MESSAGE_HEAD.unpack_from(body, 0)
            if channel_id not in self.channels and channel_id in self.summary[OP_CHANNEL]:
                self._channel(self.summary[OP_CHANNEL][channel_id])
            if channel_id in self.channels:
                self.writer.write(self.channels[channel_id], log_time,
                                  body[MESSAGE_HEAD.size:])
                self.count += 1

    def _channel(self, body: bytes) -> None:
        channel_id, schema_id = struct.unpack_from('<HH', body, 0)
        if channel_id in self.channels:
            return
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
        if schema_id not in self.schemas and schema_id in self.summary[OP_SCHEMA]:
            self.record(OP_SCHEMA, self.summary[OP_SCHEMA][schema_id])
        msgtype, msgdef = self.schemas[schema_id]
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(msgdef, msgtype))
        self.channels[channel_id] = self.writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=store.hash_rihs01(msgtype),
            serialization_format=encoding, offered_qos_profiles=qos)


def _summary_definitions(view: Any, walk: McapWalk,
                         check: McapCheck) -> dict[int, dict[int, bytes]]:
    """Return the schemas and channels of a finished file's summary, by id (empty if none)."""
    found: dict[int, dict[int, bytes]] = {OP_SCHEMA: {}, OP_CHANNEL: {}}
    if not check.finished or not walk.summary_start:
        return found
    pos, end = walk.summary_start, len(view) - len(MCAP_MAGIC)
    while pos + RECORD_HEAD.size <= end:
        opcode, length = RECORD_HEAD.unpack_from(view, pos)
        body = bytes(view[pos + RECORD_HEAD.size:pos + RECORD_HEAD.size + length])
        if pos + RECORD_HEAD.size + length > end or opcode == OP_FOOTER:
            break
        if opcode in found and len(body) >= 2:
            found[opcode].setdefault(struct.unpack_from('<H', body, 0)[0], body)
        pos += RECORD_HEAD.size + length
    return found


def _rewrite_mcap(file: Path, check: McapCheck, result: RecoveryResult) -> tuple[int, str]:
    """Rewrite ``file`` from its verified records; keep the original as ``.damaged``."""
    work = file.parent / f'.recover-{file.stem}'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    out_dir = work / file.stem
    writer = Writer(out_dir, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    view, _ = open_mcap(file)
    walk = McapWalk(file, view)
    dropped: list[str] = []
    lost = 0
    try:
        # Definitions from the summary are read after the walk found where it starts.
        records = list(walk)
        salvage = _Salvage(writer, _summary_definitions(view, walk, check))
        try:
            for record in records:
                chunk = record.chunk
                if chunk is not None:
                    if record.data is not None and check.trusted(chunk):
                        for inner in chunk_records(record.data):
                            salvage.record(*inner)
                    else:
                        dropped.append(check.describe(chunk))
                        lost += chunk.message_count
                elif record.opcode != OP_HEADER:
                    salvage.record(record.opcode, record.body)
            reason = walk.end
        except (ValueError, KeyError, struct.error, ZstdError, RuntimeError,
                TypesysError, WriterError) as err:
            reason = f'stopped at a damaged record: {err}'
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work, ignore_errors=True)
        raise
    finally:
        view.close()
    if dropped:
        result.dropped_messages += lost
        result.actions.append(
            f'{file.name}: dropped {lost} messages in {len(dropped)} chunk(s) no CRC verifies: '
            + '; '.join(dropped[:NAMED_DAMAGE]) + (f'; and {len(dropped) - NAMED_DAMAGE} more'
                                                   if len(dropped) > NAMED_DAMAGE else ''))
    for damage in walk.check.damage:
        result.actions.append(f'{file.name}: skipped {damage.what} at byte {damage.offset}')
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
