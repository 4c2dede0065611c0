"""
Write received CDR messages into a rosbag2 bag with rosbags' Writer (the recorder's storage).

Pure (no ROS). The bag is what Jazzy's ``ros2 bag record`` writes: metadata version 9, MCAP
(default) or sqlite3, each topic with its message definition, RIHS01 type hash and the
publishers' offered QoS profiles, and ``ros_distro: jazzy``.

Crash safety: ``flush()`` (the recorder calls it every 0.5 s) closes the MCAP chunk in
progress and hands it to the operating system, or commits the sqlite3 transaction. A recorder
killed with SIGKILL leaves everything up to its last flush in the storage file, but no
``metadata.yaml`` (and an MCAP file without summary and footer); ``ipc_control.bag.recovery``
makes such a bag readable again.

Integrity: every MCAP chunk carries the CRC-32 of its records (rosbags' writer has no option
for it and writes 0; ``_add_chunk_crcs`` sets it), so ``ipc_control.bag.mcap_check`` can tell
a chunk whose bytes changed after recording.

Failures: an output name the file system cannot take is refused before anything is created;
a write, flush or close that fails (a full disk, a file-size limit, a folder gone) raises one
BagError saying what failed and that ``record recover`` salvages what was flushed, and the
recorder writes nothing more (it never half-writes over a failed write).
"""
from __future__ import annotations

from binascii import crc32
import os
from pathlib import Path
import sqlite3
from typing import Any, Callable, Literal, Sequence

from ipc_control.bag.mcap_check import CRC_OFFSET, OP_CHUNK
from ipc_lmi.bounded_log import clip
from ipc_lmi.errors import BagError
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import get_typestore, Stores, TypesysError
import yaml

METADATA_VERSION: Literal[9] = 9
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}
FLUSH_PERIOD_S = 0.5
NS_PER_S = 1_000_000_000
# What metadata.yaml says, as in a bag of Jazzy's ros2 bag.
ROS_DISTRO = 'jazzy'
# The attributes of rosbags' storage writers flush() uses (not public API; see flush()).
FLUSH_NEEDS = {'mcap': ('chunk', 'close_chunk', 'bio'), 'sqlite3': ('conn',)}
# What a name component and a whole path may hold where pathconf cannot say (Linux).
NAME_MAX = 255
PATH_MAX = 4096


def check_output_name(path: Path, storage: str) -> None:
    """
    Refuse a bag directory the file system cannot take, before anything is created.

    The directory and its storage file ``<name><suffix>`` must each fit NAME_MAX bytes, the
    storage file's path PATH_MAX, and no part may hold a NUL byte.
    """
    text = str(path)
    if '\x00' in text:
        raise BagError(f'the output name {clip(repr(text), 80)} holds a NUL byte')
    if not path.name or path.name in ('.', '..'):
        raise BagError(f'the output name {clip(text, 80)} names no new directory')
    parent = next((p for p in path.absolute().parents if _is_dir(p)), Path('/'))
    name_max = _pathconf(parent, 'PC_NAME_MAX', NAME_MAX)
    path_max = _pathconf(parent, 'PC_PATH_MAX', PATH_MAX)
    storage_file = path.name + SUFFIX[storage]
    for part in (*path.parts, storage_file):
        if len(os.fsencode(part)) > name_max:
            raise BagError(f'the output name {clip(part, 60)!r} is too long: '
                           f'{len(os.fsencode(part))} bytes (with the storage file suffix), '
                           f'the file system takes {name_max}')
    if len(os.fsencode(path.absolute() / storage_file)) >= path_max:
        raise BagError(f'the output path {clip(text, 60)} is too long for the file system '
                       f'({path_max} bytes at most)')


def _is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except OSError:
        return False


def _pathconf(path: Path, name: str, default: int) -> int:
    try:
        return int(os.pathconf(path, name))
    except (OSError, ValueError):
        return default


class _Staging:
    """Where rosbags' ``close_chunk`` writes one chunk: memory, at the file's own offsets."""

    def __init__(self, base: int) -> None:
        self.base = base
        self.buffer = bytearray()

    def write(self, data: bytes | bytearray | memoryview) -> int:
        self.buffer += data
        return len(data)

    def tell(self) -> int:
        return self.base + len(self.buffer)


def _add_chunk_crcs(storage: Any) -> None:
    """
    Make rosbags' MCAP writer store each chunk's CRC-32 (it writes 0, and has no option).

    ``close_chunk`` (rosbags 0.11.9: the chunk record, then its message indexes) writes into
    a ``_Staging`` at the file's offsets instead of the file; the CRC of the chunk's
    uncompressed records goes into the header and the whole goes to the file in one write.
    ``test_chunks_carry_their_crc`` fails if a rosbags version lays chunks out differently.
    """
    close_chunk: Callable[[], None] = storage.close_chunk

    def close_chunk_with_crc() -> None:
        with storage.chunk.bio.getbuffer() as records:
            crc = crc32(records)
        real = storage.bio
        staging = _Staging(real.tell())
        storage.bio = staging
        try:
            close_chunk()
        finally:
            storage.bio = real
        record = staging.buffer
        if not record or record[0] != OP_CHUNK:
            raise BagError('this rosbags version writes MCAP chunks differently; cannot add '
                           'their CRCs')
        record[CRC_OFFSET:CRC_OFFSET + 4] = crc.to_bytes(4, 'little')
        real.write(record)

    storage.close_chunk = close_chunk_with_crc


def qos_from_values(history: int, depth: int, reliability: int, durability: int,
                    deadline_ns: int, lifespan_ns: int, liveliness: int,
                    liveliness_lease_ns: int, avoid_ros_namespace_conventions: bool) -> Qos:
    """Build a rosbags Qos from rmw's numbers (rclpy's policy enums use the same values)."""
    def duration(ns: int) -> QosTime:
        sec, nsec = divmod(int(ns), NS_PER_S)
        return QosTime(sec, nsec)

    return Qos(QosHistory(history), int(depth), QosReliability(reliability),
               QosDurability(durability), duration(deadline_ns), duration(lifespan_ns),
               QosLiveliness(liveliness), duration(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))


class BagRecorder:
    """A rosbag2 bag being written: topics added on first use, raw CDR bytes stored as given."""

    def __init__(self, path: str | Path, storage: str = 'mcap',
                 custom_data: dict[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r}; use one of {", ".join(STORAGES)}')
        self.path = Path(path)
        self.storage = storage
        check_output_name(self.path, storage)
        try:
            exists = self.path.exists()
        except OSError as err:
            raise BagError(f'cannot use {clip(str(self.path), 80)} as the output: '
                           f'{err.strerror or err}') from err
        if exists:
            raise BagError(f'{self.path} exists already; choose a new output directory')
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=METADATA_VERSION,
                              storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._open = False
        self.failure: BagError | None = None

    @property
    def is_open(self) -> bool:
        return self._open

    def set_custom_data(self, key: str, value: str) -> None:
        """Add a key to the metadata's custom_data (before create)."""
        self._writer.set_custom_data(key, value)

    def create(self) -> None:
        """Create the bag directory and its storage file."""
        try:
            self._writer.open()
        except WriterError as err:
            raise BagError(f'cannot create bag {self.path}: {err}') from err
        except OSError as err:
            raise BagError(f'cannot create bag {clip(str(self.path), 120)}: '
                           f'{err.strerror or err}') from err
        storage = self._writer.storage
        needed = FLUSH_NEEDS[self.storage]
        if not all(hasattr(storage, name) for name in needed):
            self._writer.abort()
            raise BagError('this rosbags version does not expose what flush() needs; '
                           'crash safety would be lost')
        if self.storage == 'mcap':
            _add_chunk_crcs(storage)
        self._open = True
        self.flush()

    def _failed(self, what: str, err: OSError | sqlite3.Error) -> BagError:
        """Stop writing after a failed write: close the file as it is, say what to do."""
        self._open = False
        try:
            self._writer.abort()
        except (OSError, sqlite3.Error, WriterError):
            pass  # the file is closed as far as the failure lets it be
        reason = getattr(err, 'strerror', None) or str(err) or type(err).__name__
        self.failure = BagError(
            f'cannot {what} bag {clip(str(self.path), 120)}: {reason}; what was flushed '
            f'before is kept: run "record recover {clip(str(self.path), 120)}" to read it')
        return self.failure

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def type_hash(self, msgtype: str) -> str:
        """Return the RIHS01 hash of a message type from the Jazzy type store."""
        try:
            return self._typestore.hash_rihs01(msgtype)
        except (TypesysError, KeyError) as err:
            raise BagError(f'message type {msgtype} is unknown to the rosbags Jazzy type '
                           f'store; cannot record it') from err

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos]) -> None:
        """Add a topic with its message definition, type hash and offered QoS profiles."""
        rihs01 = self.type_hash(msgtype)
        msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
        self._check_open()
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                offered_qos_profiles=list(offered_qos))
        except WriterError as err:
            raise BagError(f'cannot add topic {topic}: {err}') from err
        except (OSError, sqlite3.Error) as err:
            raise self._failed('write to', err) from err
        self.counts[topic] = 0

    def _check_open(self) -> None:
        if self.failure is not None:
            raise self.failure
        if not self._open:
            raise BagError(f'bag {self.path} is not open for writing')

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Store one message's CDR bytes unchanged, stamped with the receive time (ns)."""
        self._check_open()
        try:
            self._writer.write(self._connections[topic], timestamp_ns, data)
        except (OSError, sqlite3.Error) as err:
            raise self._failed('write to', err) from err
        self.counts[topic] += 1

    def flush(self) -> None:
        """
        Make every message written so far survive a SIGKILL of this process.

        rosbags' public Writer API has no flush: it writes the MCAP chunk and commits the
        sqlite3 transaction only on close, so a killed recorder would lose the whole run. This
        reaches into the storage object it holds (``Writer.storage``: the MCAP writer's
        ``chunk``, ``close_chunk()`` and ``bio``, the sqlite3 writer's ``conn``), checked
        against rosbags 0.11.9 (requirements.txt). ``create()`` refuses to record when a
        rosbags version lacks them, and ``test/test_bag_recorder.py`` fails when a version
        changes what they do (``test_a_kill_after_flush_loses_nothing_flushed``,
        ``test_create_refuses_a_rosbags_without_flush``).
        """
        if not self._open:
            return
        # The plugins' own attributes (above), which the StorageWriter protocol does not name.
        storage: Any = self._writer.storage
        try:
            if self.storage == 'mcap':
                if storage.chunk.msgs:
                    storage.close_chunk()
                storage.bio.flush()
            else:
                storage.conn.commit()
        except (OSError, sqlite3.Error) as err:
            raise self._failed('write to', err) from err

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._open:
            try:
                self._writer.close()
                self._open = False
                set_ros_distro(self.path / 'metadata.yaml')
            except (OSError, sqlite3.Error) as err:
                raise self._failed('finish', err) from err
            except (WriterError, yaml.YAMLError) as err:
                self._open = False
                raise BagError(f'cannot finish bag {self.path}: {err}') from err


def set_ros_distro(metadata: Path, distro: str = ROS_DISTRO) -> None:
    """
    Say ``distro`` in a bag's metadata.yaml, as Jazzy's ``ros2 bag`` does.

    rosbags' Writer writes ``ros_distro: rosbags`` and has no option for it; the file is
    rewritten (atomically) with only that key changed.
    """
    info = yaml.safe_load(metadata.read_text())
    info['rosbag2_bagfile_information']['ros_distro'] = distro
    tmp = metadata.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(info, default_flow_style=False, sort_keys=False))
    tmp.replace(metadata)
