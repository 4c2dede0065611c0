"""
Read a rosbag2 recording of a run into numpy arrays per topic, with rosbags' AnyReader.

Pure (no ROS): works on bags from our ``record`` and from Jazzy's ``ros2 bag record``, MCAP or
sqlite3. Topics: ``joint_states`` and ``motor_voltage`` are required; ``gain``,
``/diagnostics`` (set-point under the key ``x_ref``), the controller's
``/controller/command_info`` (set-point of every command) and the plant's ``disturbance``
(pushes, ``force.x`` N) are optional. Every expected
problem (missing path, unfinished or corrupt bag, missing topic, wrong or undecodable type)
raises ``BagError`` with one clear sentence.

Speed: the messages are decoded vectorised where their CDR layout allows
(``ipc_control.bag.cdr``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Callable, Sequence

from ipc_control.bag.cdr import (
    decode_float64, decode_joint_states, deserialize_checked, joint_state_usable, JointStates,
    NS_PER_S, READ_ERRORS, UndecodableMessage)
from ipc_control.bag.damage import check_storage_files, SQLITE_MAGIC
from ipc_control.bag.diagnostics import (
    ControllerReport, DiagnosticEvent, read_diagnostics, topic_namespace)
from ipc_lmi.contract import (
    basename, COMMAND_INFO_FIELDS, COMMAND_INFO_STAMP, COMMAND_INFO_TOPIC, COMMAND_INFO_X_REF,
    CONTROLLER_NODE, DIAG_X_REF, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC, GAIN_SIZE, GAIN_TOPIC,
    JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, resolved_name, TOPIC_TYPES)
from ipc_lmi.errors import BagError
import numpy as np
from rosbags.highlevel import AnyReader
from tqdm import tqdm
import yaml

# Keys of the streams in BagData.dropped and the reader's buffers: the topics' last components.
JOINT_STATES = basename(JOINT_STATES_TOPIC)
MOTOR_VOLTAGE = basename(MOTOR_VOLTAGE_TOPIC)
GAIN = basename(GAIN_TOPIC)
DIAGNOSTICS = basename(DIAGNOSTICS_TOPIC)
COMMAND_INFO = basename(COMMAND_INFO_TOPIC)
DISTURBANCE = basename(DISTURBANCE_TOPIC)
COMMAND_INFO_SIZE = len(COMMAND_INFO_FIELDS)
# How x_ref_source ends when the set-point came with every command.
X_REF_EVERY_COMMAND = '(every command)'

# Show a progress bar from this many messages on; update it in batches of this size.
PROGRESS_MIN_MESSAGES = 100_000
PROGRESS_BATCH = 16_384
STORAGE_SUFFIXES = ('.mcap', '.db3')
# What metadata.yaml of a rosbag2 bag holds (checked before rosbags reads it).
METADATA_ROOT = 'rosbag2_bagfile_information'
METADATA_KEYS = ('version', 'storage_identifier', 'relative_file_paths',
                 'topics_with_message_count')
# The metadata versions rosbags (and so this reader) reads: rosbag2 up to Jazzy's 9.
METADATA_VERSIONS = range(1, 10)


@dataclass(frozen=True)
class TopicSpec:
    """A topic the analysis reads: the name it looks for and the type it needs."""

    key: str
    name: str
    msgtype: str
    required: bool

    @classmethod
    def of(cls, topic: str, required: bool) -> TopicSpec:
        """Return the spec of a contract topic: its name in a root-namespace bag, its type."""
        return cls(basename(topic), resolved_name(topic, CONTROLLER_NODE), TOPIC_TYPES[topic],
                   required)


# The types are the contract's (TOPIC_TYPES): a bag whose topic has another type is refused.
DEFAULT_TOPICS = (
    TopicSpec.of(JOINT_STATES_TOPIC, True),
    TopicSpec.of(MOTOR_VOLTAGE_TOPIC, True),
    TopicSpec.of(GAIN_TOPIC, False),
    TopicSpec.of(DIAGNOSTICS_TOPIC, False),
    TopicSpec.of(COMMAND_INFO_TOPIC, False),
    TopicSpec.of(DISTURBANCE_TOPIC, False),
)


@dataclass(frozen=True)
class Series:
    """Receive times (s) and values of a topic; values has one row per message."""

    t_recv: np.ndarray
    values: np.ndarray


@dataclass
class BagData:
    """Everything the analysis needs from one bag."""

    path: Path
    storage: str
    ros_distro: str | None
    topics: dict[str, dict[str, Any]]
    topic_names: dict[str, str]
    joint_states: JointStates
    voltage: Series
    gain: Series | None
    x_ref: Series | None
    x_ref_source: str
    recv_origin_ns: int
    custom_data: dict[str, str] = field(default_factory=dict)
    diagnostics_count: int = 0
    diagnostic_events: list[DiagnosticEvent] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)
    # Pushes sent to the plant: receive times and force.x (N), one value per message.
    disturbance: Series | None = None
    # Pushes as the plant took them (its /diagnostics): (stamp s of the state each acts
    # after, force N), in plant time order; empty when the bag has no such report.
    pushes_taken: list[tuple[float, float]] = field(default_factory=list)
    # The controller's ~/command_info records, one row per command in receive order (fields
    # COMMAND_INFO_FIELDS); None when the topic is not in the bag.
    command_info: np.ndarray | None = None
    # Whether /diagnostics reported a lockstep loop (None: no loop mode in the bag).
    lockstep: bool | None = None
    # The robot's namespace (its joint_states'), the namespaces of every status in
    # /diagnostics, and how many statuses of other robots were left out.
    robot_namespace: str = '/'
    status_namespaces: tuple[str, ...] = ()
    statuses_skipped: int = 0
    # The controller's statuses: latched fault and missed cycles, in receive order.
    controller_reports: tuple[ControllerReport, ...] = ()
    # Messages whose bytes do not fit their type, left out: topic -> their receive times (s).
    undecodable: dict[str, list[float]] = field(default_factory=dict)

    @property
    def command_info_stamps(self) -> np.ndarray | None:
        """Return the plant stamps (s) of the states the recorded commands answered."""
        if self.command_info is None:
            return None
        return self.command_info[:, COMMAND_INFO_STAMP]

    @property
    def command_records(self) -> np.ndarray | None:
        """Return the command_info rows ordered by the stamp of the state they answered."""
        info = self.command_info
        if info is None:
            return None
        return info[np.argsort(info[:, COMMAND_INFO_STAMP], kind='stable')]


def _check_path(path: Path) -> None:
    if not path.exists():
        raise BagError(f'no such bag: {path}')
    if not path.is_dir() and path.suffix not in STORAGE_SUFFIXES:
        raise BagError(f'{path} is a file, not a bag directory (nor a .mcap or .db3 storage '
                       'file): give the folder that holds metadata.yaml')
    if path.suffix == '.db3' and not path.is_dir():
        with path.open('rb') as bio:
            if bio.read(len(SQLITE_MAGIC)) != SQLITE_MAGIC:
                raise BagError(f'{path} is not an sqlite3 database (it does not start with '
                               'the sqlite3 header)')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        storage = [p.name for p in sorted(path.iterdir()) if p.suffix in STORAGE_SUFFIXES]
        if storage:
            raise BagError(f'{path} has {", ".join(storage)} but no metadata.yaml: an unfinished '
                           f'recording; run "record recover {path}" (or analyze --recover)')
        raise BagError(f'{path} is not a rosbag2 bag (no metadata.yaml, no .mcap/.db3 file)')


def check_metadata(path: Path) -> None:
    """Check a bag folder's metadata.yaml before rosbags reads it; BagError in our words."""
    if not path.is_dir():
        return
    meta = path / 'metadata.yaml'
    advice = (f'if its storage files are intact, move metadata.yaml away and run '
              f'"record recover {path}" to rebuild it')
    try:
        info = yaml.safe_load(meta.read_bytes().decode('utf-8'))
    except UnicodeDecodeError:
        raise BagError(f'{meta} is not text (binary data): not a rosbag2 bag, or a damaged one; '
                       f'{advice}') from None
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        raise BagError(f'{meta} is not valid YAML{where}: a damaged bag; {advice}') from err
    except OSError as err:
        raise BagError(f'cannot read {meta}: {err.strerror or "unreadable"}') from err
    body = info.get(METADATA_ROOT) if isinstance(info, dict) else None
    if not isinstance(body, dict):
        raise BagError(f'{meta} has no {METADATA_ROOT} section: not rosbag2 metadata; {advice}')
    missing = [key for key in METADATA_KEYS if key not in body]
    if missing:
        raise BagError(f'{meta} lacks {", ".join(missing)}, which rosbag2 metadata has: a '
                       f'damaged or hand-written file; {advice}')
    version = body['version']
    if not isinstance(version, int) or isinstance(version, bool) or (
            version not in METADATA_VERSIONS):
        raise BagError(f'{meta} says metadata version {str(version)[:20]}, which is not '
                       f'supported (versions {METADATA_VERSIONS[0]} to {METADATA_VERSIONS[-1]}: '
                       f'rosbag2 up to Jazzy); the storage files were not read; {advice}')
    files = body.get('relative_file_paths') or []
    absent = [name for name in files if not (path / str(name)).exists()]
    if absent:
        raise BagError(f'{meta} names {", ".join(map(str, absent))}, which is not in {path}: '
                       'copy the whole bag folder')


def _storage_problem(path: Path) -> str:
    """Say in our words that a bag's storage file cannot be read, and what to do."""
    files = [p.name for p in _storage_files(path) if p.suffix in STORAGE_SUFFIXES]
    what = ', '.join(files) or 'its storage file'
    return (f'{what} of {path} is truncated or damaged (an MCAP file without its end, or a '
            f'sqlite3 file cut short, is what a killed recorder leaves); run '
            f'"record recover {path}" (or analyze --recover) to keep what is readable')


def _select(reader: AnyReader, specs: Sequence[TopicSpec]) -> dict[str, list[Any]]:
    """Pick the connections of each wanted topic: exact name first, else a unique suffix."""
    by_topic: dict[str, list[Any]] = {}
    for conn in reader.connections:
        by_topic.setdefault(conn.topic, []).append(conn)
    selected: dict[str, list[Any]] = {}
    for spec in specs:
        name = spec.name if spec.name in by_topic else None
        if name is None:
            suffix = '/' + spec.name.lstrip('/')
            candidates = [t for t in by_topic if t.endswith(suffix)]
            name = candidates[0] if len(candidates) == 1 else None
        if name is None:
            if spec.required:
                found = ', '.join(f'{t} ({c[0].msgtype})' for t, c in sorted(by_topic.items()))
                raise BagError(f'the bag has no {spec.name} topic; it has: {found or "nothing"}')
            continue
        types = {c.msgtype for c in by_topic[name]}
        if types != {spec.msgtype}:
            raise BagError(f'topic {name} has type {", ".join(sorted(types))}; the analysis '
                           f'needs {spec.msgtype}')
        selected[spec.key] = by_topic[name]
    return selected


def _collect(reader: AnyReader, selected: dict[str, list[Any]], progress: bool | None,
             path: Path) -> dict[str, tuple[list[int], list[bytes]]]:
    """Read the raw messages of the selected connections, in bag order."""
    key_of = {id(conn): key for key, conns in selected.items() for conn in conns}
    buckets: dict[str, tuple[list[int], list[bytes]]] = {key: ([], []) for key in selected}
    appenders = {key: (stamps.append, raws.append) for key, (stamps, raws) in buckets.items()}
    conns = [conn for conns in selected.values() for conn in conns]
    total = sum(conn.msgcount for conn in conns)
    show = total >= PROGRESS_MIN_MESSAGES if progress is None else progress
    bar = tqdm(total=total, unit='msg', unit_scale=True, desc='reading bag', disable=not show,
               leave=False, mininterval=0.5)
    count = 0
    try:
        for conn, timestamp, raw in reader.messages(connections=conns):
            add_stamp, add_raw = appenders[key_of[id(conn)]]
            add_stamp(timestamp)
            add_raw(raw)
            count += 1
            if not count % PROGRESS_BATCH:
                bar.update(PROGRESS_BATCH)
    except READ_ERRORS as err:
        raise BagError(f'{path} is truncated or damaged after {count} readable messages; run '
                       f'"record recover {path}" (or analyze --recover) to keep what is '
                       'readable') from err
    finally:
        bar.close()
    return buckets


def _command_info_rows(raws: Sequence[bytes],
                       deserialize: Callable[[bytes, str], Any]) -> np.ndarray:
    """Every command_info record as a row (receive order); records of another size dropped."""
    rows = []
    for raw in raws:
        data = deserialize_checked(
            deserialize, raw, TOPIC_TYPES[COMMAND_INFO_TOPIC], COMMAND_INFO).data
        if len(data) == COMMAND_INFO_SIZE:
            rows.append(np.asarray(data, dtype=float))
    return np.vstack(rows) if rows else np.zeros((0, COMMAND_INFO_SIZE))


def _command_info_x_ref(t_recv: np.ndarray, raws: Sequence[bytes],
                        deserialize: Callable[[bytes, str], Any]) -> Series | None:
    keep_t, keep_v = [], []
    for t, raw in zip(t_recv, raws):
        data = deserialize_checked(
            deserialize, raw, TOPIC_TYPES[COMMAND_INFO_TOPIC], COMMAND_INFO).data
        if len(data) > COMMAND_INFO_X_REF and math.isfinite(data[COMMAND_INFO_X_REF]):
            keep_t.append(t)
            keep_v.append(float(data[COMMAND_INFO_X_REF]))
    return Series(np.asarray(keep_t), np.asarray(keep_v)) if keep_t else None


def _gains(t_recv: np.ndarray, raws: Sequence[bytes],
           deserialize: Callable[[bytes, str], Any]) -> tuple[Series | None, int]:
    keep_t, keep_k, dropped = [], [], 0
    for t, raw in zip(t_recv, raws):
        data = np.asarray(deserialize_checked(
            deserialize, raw, TOPIC_TYPES[GAIN_TOPIC], GAIN).data)
        if data.shape == (GAIN_SIZE,) and np.all(np.isfinite(data)):
            keep_t.append(t)
            keep_k.append(data)
        else:
            dropped += 1
    if not keep_t:
        return None, dropped
    return Series(np.asarray(keep_t), np.vstack(keep_k)), dropped


def _disturbances(t_recv: np.ndarray, raws: Sequence[bytes],
                  deserialize: Callable[[bytes, str], Any]) -> tuple[Series | None, int]:
    """Extract force.x (N) of each push; a non-finite force is dropped and counted."""
    keep_t, keep_f, dropped = [], [], 0
    for t, raw in zip(t_recv, raws):
        force = float(deserialize_checked(
            deserialize, raw, TOPIC_TYPES[DISTURBANCE_TOPIC], DISTURBANCE).force.x)
        if math.isfinite(force):
            keep_t.append(t)
            keep_f.append(force)
        else:
            dropped += 1
    if not keep_t:
        return None, dropped
    return Series(np.asarray(keep_t), np.asarray(keep_f)), dropped


def read_bag(path: str | Path, *, progress: bool | None = None,
             topics: Sequence[TopicSpec] = DEFAULT_TOPICS) -> BagData:
    """
    Read a run's bag directory (or a single .mcap/.db3 file) into arrays.

    ``progress``: None shows a progress bar on stderr for bags of 100k messages or more.
    Raises BagError for every expected problem.
    """
    path = Path(path)
    _check_path(path)
    check_metadata(path)
    damage = check_storage_files(path)
    if damage:
        raise BagError(f'{damage}; run "record recover {path}" to drop the messages no CRC '
                       f'verifies and analyse the rest')
    try:
        reader = AnyReader([path])
        reader.open()
    except READ_ERRORS as err:
        raise BagError(f'cannot open bag {path}: {_storage_problem(path)}') from err
    try:
        selected = _select(reader, topics)
        buckets = _collect(reader, selected, progress, path)
        topic_info = {c.topic: {'type': c.msgtype, 'count': c.msgcount}
                      for c in reader.connections}
        for key, conns in selected.items():
            # What was read, not what metadata.yaml says.
            topic_info[conns[0].topic]['count'] = len(buckets[key][0])
        return _decode_skipping(path, reader, selected, buckets, topic_info)
    finally:
        try:
            reader.close()
        except READ_ERRORS:
            pass  # closing a reader whose file broke mid-read; the real error is raised above


def _decode(path: Path, reader: AnyReader, selected: dict[str, list[Any]],
            buckets: dict[str, tuple[list[int], list[bytes]]],
            topic_info: dict[str, dict[str, Any]]) -> BagData:
    deserialize = reader.deserialize
    stamps = {key: np.asarray(value[0], dtype=np.int64) for key, value in buckets.items()}
    # Receive times count from the first joint_states, so float64 seconds keep nanosecond
    # resolution (seconds since 1970 would only resolve 0.24 us).
    origin = int(stamps[JOINT_STATES][0]) if stamps[JOINT_STATES].size else 0
    stamps = {key: value - origin for key, value in stamps.items()}
    raws = {key: value[1] for key, value in buckets.items()}
    if not raws[JOINT_STATES]:
        raise BagError(f'{selected[JOINT_STATES][0].topic} holds no messages')
    if not raws[MOTOR_VOLTAGE]:
        raise BagError(f'{selected[MOTOR_VOLTAGE][0].topic} holds no messages (the '
                       f'controller never commanded)')
    joint_states = decode_joint_states(stamps[JOINT_STATES], raws[JOINT_STATES], deserialize)
    voltage = Series(stamps[MOTOR_VOLTAGE] / NS_PER_S,
                     decode_float64(raws[MOTOR_VOLTAGE], deserialize, MOTOR_VOLTAGE))
    gain, x_ref, disturbance, events, dropped = None, None, None, [], {}
    pushes: list[tuple[float, float]] = []
    info_rows, lockstep, skipped = None, None, 0
    reports: tuple[ControllerReport, ...] = ()
    namespaces: tuple[str, ...] = ()
    x_ref_source = 'none'
    robot = topic_namespace(selected[JOINT_STATES][0].topic)
    if GAIN in raws:
        gain, dropped[GAIN] = _gains(stamps[GAIN] / NS_PER_S, raws[GAIN], deserialize)
    if DIAGNOSTICS in raws:
        content = read_diagnostics(
            ((t, deserialize_checked(deserialize, raw, TOPIC_TYPES[DIAGNOSTICS_TOPIC],
                                     DIAGNOSTICS_TOPIC))
             for t, raw in zip(stamps[DIAGNOSTICS] / NS_PER_S, raws[DIAGNOSTICS])), robot)
        events, pushes = list(content.events), list(content.pushes)
        if content.x_ref_t:
            x_ref = Series(np.asarray(content.x_ref_t), np.asarray(content.x_ref_v))
            x_ref_source = f'{selected[DIAGNOSTICS][0].topic} key {DIAG_X_REF}'
        lockstep, reports = content.lockstep, content.controller
        namespaces, skipped = content.namespaces, content.skipped
    if COMMAND_INFO in raws:
        info = _command_info_x_ref(stamps[COMMAND_INFO] / NS_PER_S, raws[COMMAND_INFO],
                                   deserialize)
        if info is not None:
            x_ref = info
            x_ref_source = f'{selected[COMMAND_INFO][0].topic} {X_REF_EVERY_COMMAND}'
        info_rows = _command_info_rows(raws[COMMAND_INFO], deserialize)
    if DISTURBANCE in raws:
        disturbance, dropped[DISTURBANCE] = _disturbances(
            stamps[DISTURBANCE] / NS_PER_S, raws[DISTURBANCE], deserialize)
    storage = 'mcap' if any(p.suffix == '.mcap' for p in _storage_files(path)) else 'sqlite3'
    return BagData(
        path=path, storage=storage, ros_distro=_ros_distro(reader), topics=topic_info,
        custom_data=_custom_data(reader),
        topic_names={key: conns[0].topic for key, conns in selected.items()},
        joint_states=joint_states, voltage=voltage, gain=gain, x_ref=x_ref,
        x_ref_source=x_ref_source, recv_origin_ns=origin,
        diagnostics_count=len(raws.get(DIAGNOSTICS, [])), diagnostic_events=events,
        dropped=dropped, disturbance=disturbance, pushes_taken=pushes, command_info=info_rows,
        lockstep=lockstep, robot_namespace=robot, status_namespaces=namespaces,
        statuses_skipped=skipped, controller_reports=reports)


def _storage_files(path: Path) -> list[Path]:
    return sorted(path.iterdir()) if path.is_dir() else [path]


def _custom_data(reader: AnyReader) -> dict[str, str]:
    custom: dict[str, str] = {}
    for sub in reader.readers:
        metadata = getattr(getattr(sub, 'storage', None), 'metadata', None)
        custom.update(getattr(metadata, 'custom', None) or {})
    return custom


def _ros_distro(reader: AnyReader) -> str | None:
    distros = {r.ros_distro for r in reader.readers if hasattr(r, 'ros_distro')}
    distros.discard(None)
    return distros.pop() if len(distros) == 1 else None


def _decode_skipping(path: Path, reader: AnyReader, selected: dict[str, list[Any]],
                     buckets: dict[str, tuple[list[int], list[bytes]]],
                     topic_info: dict[str, dict[str, Any]]) -> BagData:
    """
    Decode the messages; leave out, and count, those whose bytes do not fit their type.

    A good bag is decoded once. When a message does not decode, its stream is checked one
    message at a time, the undecodable ones are set aside (``BagData.undecodable``) and the
    whole is decoded again; a stream none of whose messages decodes is an error.
    """
    left_out: dict[str, list[int]] = {}
    while True:
        try:
            data = _decode(path, reader, selected, buckets, topic_info)
            break
        except UndecodableMessage as err:
            key = err.stream
            if key in left_out or key not in buckets:
                raise
            buckets[key], left_out[key] = _split_decodable(
                buckets[key], reader.deserialize, selected[key][0].msgtype, key)
            if not buckets[key][0]:
                raise
    data.undecodable = {
        selected[key][0].topic: [(t - data.recv_origin_ns) / NS_PER_S for t in stamps]
        for key, stamps in left_out.items()}
    return data


def _split_decodable(bucket: tuple[list[int], list[bytes]],
                     deserialize: Callable[[bytes, str], Any], msgtype: str,
                     key: str) -> tuple[tuple[list[int], list[bytes]], list[int]]:
    """Return the messages of a stream that decode (and, joint states, name our joints)."""
    keep: tuple[list[int], list[bytes]] = ([], [])
    bad: list[int] = []
    for stamp, raw in zip(*bucket):
        try:
            msg = deserialize(raw, msgtype)
            usable = key != JOINT_STATES or joint_state_usable(msg)
        except READ_ERRORS:
            usable = False
        if usable:
            keep[0].append(stamp)
            keep[1].append(raw)
        else:
            bad.append(stamp)
    return keep, bad
