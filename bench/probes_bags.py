"""
Reliability probes of issue 21's bag items (``make reliability``): damage, recorder failures.

- 8 changed bytes (one theta set to 0.3 rad) in a bag the recorder's writer wrote: ``analyze``
  must exit non-zero naming the chunk; ``recover`` must drop that chunk and keep the rest.
- random byte flips: after ``recover`` no message may differ from one that was recorded.
- a few undecodable messages: ``analyze`` must report them and analyse the rest.
- recorder failures (a full disk, a real file-size limit, names the file system refuses, the
  ``record`` process itself): one error line, no traceback, the bag recoverable.
- the misleading messages of item 10: each must say what is actually wrong.
"""
from __future__ import annotations

import contextlib
import errno
import io
import os
from pathlib import Path
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
from typing import Any, Callable, TYPE_CHECKING

from bench.bench_bag import float64, joint_state, JOINTS, VOLTAGE, write_bag
from bench.common import BENCH_DOMAINS
from ipc_control.bag.cdr import _joint_state_layout
from ipc_control.bag.mcap_check import check_mcap
from ipc_control.bag.reader import read_bag
from ipc_control.bag.recovery import recover
from ipc_control.bag.writer import BagRecorder
from ipc_control.cli import analyze as analyze_cli
from ipc_control.demo.processes import claim_domain, executable, ros_env
from ipc_lmi.contract import FLOAT64_TYPE, JOINT_STATE_TYPE
from ipc_lmi.errors import BagError, IpcLmiError
import numpy as np
from rosbags.highlevel import AnyReader
import yaml

if TYPE_CHECKING:
    from bench.reliability import ProbeRow

EDITS = 5
FLIP_SEEDS = 20
FLIPS = 12


def _messages(bag: Path) -> set[tuple[str, int, bytes]]:
    with AnyReader([bag]) as reader:
        return {(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()}


def _mcap(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def _quiet(call: Callable[[], int]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = call()
    return code, err.getvalue()


def _edit_theta(bag: Path, index: int) -> None:
    with AnyReader([bag]) as reader:
        conn = next(c for c in reader.connections if c.topic == JOINTS)
        raws = [bytes(raw) for _, _, raw in reader.messages(connections=[conn])]
    raw = raws[index]
    layout = _joint_state_layout(raw)
    assert layout is not None
    data = bytearray(_mcap(bag).read_bytes())
    at = data.find(raw) + layout.position[0] + 8
    data[at:at + 8] = struct.pack('<d', 0.3)
    _mcap(bag).write_bytes(bytes(data))


def damage_probes(good: Path, work: Path) -> list[ProbeRow]:
    from bench.reliability import ProbeRow
    edited = ProbeRow('bag: 8 changed bytes (theta 0.3 rad), analyze + recover', EDITS)
    for n in range(EDITS):
        bag = work / f'edited{n}'
        shutil.copytree(good, bag)
        _edit_theta(bag, 1000 + 2000 * n)
        code, err = _quiet(lambda: analyze_cli.main([str(bag), '--out', str(work / 'o'),
                                                     '--no-progress']))
        if code == 0 or 'CRC mismatch' not in err or 'chunk' not in err:
            edited.accepted_bad = int(edited.accepted_bad) + 1
            edited.notes.append(f'analyze exit {code}: {err.strip()[:160]}')
        try:
            result = recover(bag)
            theta = read_bag(bag).joint_states.theta
            if np.max(np.abs(theta)) >= 0.3 or not result.dropped_messages:
                edited.accepted_bad = int(edited.accepted_bad) + 1
        except Exception as exc:  # noqa: B902 - a crash is what this probe counts
            edited.crashes = int(edited.crashes) + 1
            edited.notes.append(f'recover: {type(exc).__name__}: {exc}')
        if n == 0:
            edited.notes.append(f'analyze exit {code}: {err.strip()[:200]}')
    flips = ProbeRow(f'bag: {FLIPS} random byte flips, recover', FLIP_SEEDS)
    original = _messages(good)
    kept = dropped = refused = 0
    for seed in range(FLIP_SEEDS):
        bag = work / f'flipped{seed}'
        shutil.copytree(good, bag)
        data = bytearray(_mcap(bag).read_bytes())
        rng = np.random.default_rng(seed)
        for at in rng.integers(0, len(data), FLIPS):
            data[at] ^= 1 << int(rng.integers(8))
        _mcap(bag).write_bytes(bytes(data))
        try:
            code, _ = _quiet(lambda: analyze_cli.main([str(bag), '--out', str(work / 'o'),
                                                       '--no-progress']))
            flips.accepted_bad = int(flips.accepted_bad) + (code == 0)
            result = recover(bag)
            now = _messages(bag)
            flips.accepted_bad = int(flips.accepted_bad) + len(now - original)
            kept += len(now)
            dropped += result.dropped_messages
        except IpcLmiError:
            refused += 1
        except Exception as exc:  # noqa: B902
            flips.crashes = int(flips.crashes) + 1
            flips.notes.append(f'seed {seed}: {type(exc).__name__}: {exc}')
    flips.notes.append(f'{len(original)} messages a bag; after recover {kept} kept in all, '
                       f'{dropped} dropped as unverifiable, {refused} bags refused whole; '
                       'accepted_bad counts altered messages kept and analyze exits 0')
    return [edited, flips]


def undecodable_probe(work: Path) -> ProbeRow:
    from bench.reliability import ProbeRow
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    row = ProbeRow(f'bag: 3 undecodable {JOINTS} of 600, analyze', 3)
    for n in range(3):
        bag = work / f'undecodable{n}'
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            js = writer.add_connection(JOINTS, JOINT_STATE_TYPE,
                                       typestore=store)
            v = writer.add_connection(VOLTAGE, FLOAT64_TYPE, typestore=store)
            for k in range(600):
                stamp = 1_700_000_000 * 10**9 + k * 5_000_000
                bad = k in (50 + n, 300, 301 + n)
                writer.write(js, stamp, b'\x00\x01\x00\x00\x07' if bad
                             else joint_state(k * 5_000_000, 0.0, 0.01))
                writer.write(v, stamp + 1000, float64(0.1))
        code, err = _quiet(lambda: analyze_cli.main([str(bag), '--out', str(work / 'o'),
                                                     '--no-progress']))
        reported = '3 message(s) whose bytes do not fit' in err and f'{JOINTS} 3' in err
        if code != 0 or not reported:
            row.accepted_bad = int(row.accepted_bad) + 1
            row.notes.append(f'exit {code}: {err.strip()[:160]}')
        elif n == 0:
            row.notes.append(f'exit 0, {err.strip()[:200]}')
    return row


class _FullDisk:
    def __init__(self, real: Any) -> None:
        self.real = real

    def write(self, data: bytes) -> int:
        raise OSError(errno.ENOSPC, 'No space left on device')

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


def _fill(recorder: BagRecorder, first: int, count: int) -> None:
    for k in range(first, first + count):
        recorder.write(JOINTS, k * 5_000_000, joint_state(k * 5_000_000, 0.0, 0.01))


def _record_process(args: list[str], cwd: Path) -> tuple[int, str]:
    claim = claim_domain(BENCH_DOMAINS, purpose='probes_bags')
    try:
        env = ros_env({'ROS_DOMAIN_ID': str(claim.domain)})
        proc = subprocess.run([str(executable('record')), *args], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=60)
    finally:
        claim.release()
    return proc.returncode, proc.stdout + proc.stderr


# The recorder's writer in a child process whose files may not grow past a limit (SIGXFSZ
# ignored, so a write past it fails with EFBIG): what a full disk does, for real.
_LIMITED = """
import resource, signal, sys
from bench.probes_bags import limited_recording
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
sys.exit(limited_recording(sys.argv[1], int(sys.argv[2])))
"""


def limited_recording(path: str, limit: int) -> int:
    """Record until the file-size limit stops the writer; 3 after a clean BagError."""
    recorder = BagRecorder(Path(path))
    recorder.create()
    recorder.add_topic(JOINTS, JOINT_STATE_TYPE, [])
    _fill(recorder, 0, 100)
    recorder.flush()
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    try:
        for first in range(100, 10**6, 100):
            _fill(recorder, first, 100)
            recorder.flush()
    except BagError as err:
        print(err)
        recorder.close()
        return 3
    return 0


def recorder_probe(work: Path) -> ProbeRow:
    from bench.reliability import ProbeRow
    row = ProbeRow('recorder: full disk, file-size limit, bad names', 0)

    def case(name: str, attempt: Callable[[], str]) -> None:
        row.tried += 1
        try:
            problem = attempt()
        except Exception as exc:  # noqa: B902
            row.crashes = int(row.crashes) + 1
            row.notes.append(f'{name}: {type(exc).__name__}: {exc}')
            return
        if problem:
            row.accepted_bad = int(row.accepted_bad) + 1
            row.notes.append(f'{name}: {problem}')

    def full_disk() -> str:
        bag = work / 'full'
        recorder = BagRecorder(bag)
        recorder.create()
        recorder.add_topic(JOINTS, JOINT_STATE_TYPE, [])
        _fill(recorder, 0, 100)
        recorder.flush()
        storage: Any = recorder._writer.storage
        storage.bio = _FullDisk(storage.bio)
        _fill(recorder, 100, 100)
        try:
            recorder.flush()
            return 'flush on a full disk did not fail'
        except BagError as err:
            if 'No space left' not in str(err) or '\n' in str(err):
                return f'error: {err}'
        recorder.close()
        return '' if recover(bag).topics == {JOINTS: 100} else 'lost flushed messages'

    def names() -> str:
        bad = []
        for output in ('n' * 300, 'm' * 252, 'a\0b', str(work / 'plain' / 'bag')):
            (work / 'plain').write_text('x') if not (work / 'plain').exists() else None
            try:
                BagRecorder(work / output).create()
                bad.append(output[:20])
            except BagError:
                pass
        return f'accepted {bad}' if bad else ''

    def long_name() -> str:
        code, text = _record_process(['--output', 'o' * 300], work)
        fatal = [line for line in text.splitlines() if 'FATAL' in line]
        if code != 1 or len(fatal) != 1 or 'Traceback' in text or 'too long' not in text:
            return f'exit {code}, {len(fatal)} FATAL lines: {text.strip()[-200:]}'
        row.notes.append(f'record --output <300 chars>: exit 1, one line: '
                         f'{fatal[0][fatal[0].find("the output"):][:60]}...')
        return ''

    def file_size_limit() -> str:
        bag = work / 'limited'
        proc = subprocess.run([sys.executable, '-c', _LIMITED, str(bag), str(64 * 1024)],
                              capture_output=True, text=True, timeout=60,
                              cwd=Path(__file__).resolve().parent.parent)
        if proc.returncode != 3 or 'File too large' not in proc.stdout or proc.stderr:
            return f'exit {proc.returncode}: {(proc.stdout + proc.stderr)[-200:]}'
        kept = recover(bag).topics.get(JOINTS, 0)
        row.notes.append(f'64 KiB file-size limit: one error ("File too large"), {kept} '
                         'messages recovered')
        return '' if kept >= 100 else f'only {kept} messages recovered'

    case('full disk (ENOSPC injected)', full_disk)
    case('names: 300 chars, 252 chars (+ .mcap), NUL, parent a file', names)
    case('record --output <300 chars> (process)', long_name)
    case('file-size limit (EFBIG, a real write)', file_size_limit)
    return row


def message_probe(good: Path, work: Path) -> ProbeRow:
    from bench.reliability import ProbeRow
    row = ProbeRow('bag: misleading messages (item 10)', 0)

    def expect(name: str, call: Callable[[], object], words: str, never: str = '') -> None:
        row.tried += 1
        try:
            call()
            text = '(accepted)'
        except BagError as err:
            text = str(err)
        if words not in text or (never and never in text):
            row.accepted_bad = int(row.accepted_bad) + 1
            row.notes.append(f'{name}: {text[:160]}')

    short = work / 'short'
    short.mkdir()
    (short / 'short.mcap').write_bytes(b'\x89MC')
    expect('3-byte MCAP, recover', lambda: recover(short), 'too short to be an MCAP', 'empty')
    expect('3-byte MCAP, analyze', lambda: read_bag(short / 'short.mcap'), 'too short')
    v99 = work / 'v99'
    shutil.copytree(good, v99)
    meta = v99 / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('version: 9', 'version: 99', 1))
    expect('metadata version 99, analyze', lambda: read_bag(v99),
           'metadata version 99, which is not supported', 'truncated')
    plain = work / 'notes.txt'
    plain.write_text('not a bag')
    expect('plain file, analyze', lambda: read_bag(plain), 'is a file, not a bag directory')
    expect('plain file, recover', lambda: recover(plain), 'is a file, not a bag directory')
    counts = work / 'counts'
    shutil.copytree(good, counts)
    info = yaml.safe_load((counts / 'metadata.yaml').read_text())
    for entry in info['rosbag2_bagfile_information']['topics_with_message_count']:
        entry['message_count'] = 99_999_999
    (counts / 'metadata.yaml').write_text(yaml.safe_dump(info, sort_keys=False))
    actual = len(_messages(good))
    row.tried += 1
    reported = recover(counts).message_count
    if reported != actual:
        row.accepted_bad = int(row.accepted_bad) + 1
    row.notes.append(f'message_count 99,999,999 each: recover reports {reported} '
                     f'({actual} in the file)')
    return row


def probes() -> list[ProbeRow]:
    """Every bag probe of issue 21 (items 8-10); about 30 s."""
    with tempfile.TemporaryDirectory(prefix='probes_bags_') as tmp:
        work = Path(tmp)
        good = work / 'good'
        write_bag(good, 'mcap', 1)
        check = check_mcap(_mcap(good))
        rows = damage_probes(good, work)
        rows[0].notes.insert(0, f'a 1-minute bag: {len(check.chunks)} chunks, all with CRCs '
                                f'({os.path.getsize(_mcap(good))} bytes)')
        rows.append(undecodable_probe(work))
        rows.append(recorder_probe(work))
        rows.append(message_probe(good, work))
    return rows


if __name__ == '__main__':
    for probe_row in probes():
        print(probe_row, file=sys.stdout)
