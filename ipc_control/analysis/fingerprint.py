"""
A run's fingerprint: digests of what the plant did and what the analysis found, to compare runs.

Pure (no ROS). Two lockstep runs of the same scenario on the same machine and checkout must
agree exactly (docs/demo.md, "Deterministic runs"): the plant-stamped ``joint_states`` (stamp,
positions, velocities, efforts, bit for bit), the ``motor_voltage`` sequence (values in
order), the commands paired with the state each answered (``~/command_info``: state stamp,
voltage, x_ref, gain version) and the analysis table (every segment's start, kind, metrics
and verdict; loop timing is wall-clock and left out).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import hashlib
import json
from pathlib import Path
from typing import Any, Sequence

from ipc_control.bag.reader import BagData
import numpy as np

CODE_SUFFIXES = ('.py', '.yaml')
# Which parts of a report's segments are a function of the run (wall-clock timing is not).
SEGMENT_KEYS = ('index', 'cause', 'kind', 't_start_s', 'duration_s', 'samples', 'gain',
                'x_ref_m', 'push_force_n', 'metrics', 'spec_table', 'verdict')


@dataclass(frozen=True)
class Fingerprint:
    """Digests (sha256) and sizes of one run's sequences and analysis table."""

    joint_states: str
    joint_states_count: int
    first_stamp_s: float
    last_stamp_s: float
    motor_voltage: str
    motor_voltage_count: int
    commands: str
    commands_count: int
    analysis: str
    # Digest of the code and configuration that produced the run (``code_digest``): runs of
    # different code are not expected to agree and are not compared.
    code: str = ''

    def differences(self, other: Fingerprint) -> list[str]:
        """Name every part of the run in which ``other`` differs from this one."""
        mine, theirs = asdict(self), asdict(other)
        return [f'{key}: {theirs[key]} -> {mine[key]}' for key in mine
                if key != 'code' and mine[key] != theirs[key]]

    def to_json(self) -> str:
        """Return the fingerprint as JSON."""
        return json.dumps(asdict(self), indent=2) + '\n'

    @staticmethod
    def from_json(text: str) -> Fingerprint:
        """Read a fingerprint written by ``to_json``."""
        return Fingerprint(**json.loads(text))


def _digest(*arrays: np.ndarray) -> str:
    sha = hashlib.sha256()
    for array in arrays:
        sha.update(np.ascontiguousarray(array, dtype='<f8').tobytes())
    return sha.hexdigest()


def analysis_table(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Return the run-determined part of a report: its segments without wall-clock timing."""
    return [{key: seg.get(key) for key in SEGMENT_KEYS} for seg in report['segments']]


def code_digest(roots: Sequence[Path]) -> str:
    """Return a digest of every Python and YAML file under ``roots`` (names and contents)."""
    sha = hashlib.sha256()
    for root in roots:
        for path in sorted(p for p in Path(root).rglob('*') if p.suffix in CODE_SUFFIXES):
            sha.update(str(path.relative_to(root)).encode())
            sha.update(path.read_bytes())
    return sha.hexdigest()


def fingerprint(bag: BagData, report: dict[str, Any], code: str = '') -> Fingerprint:
    """Fingerprint a run from its bag and its (JSON-clean) analysis report."""
    js = bag.joint_states
    commands = bag.command_records
    table = json.dumps(analysis_table(report), sort_keys=True).encode()
    return Fingerprint(
        joint_states=_digest(js.t_stamp, js.x, js.xdot, js.theta, js.thetadot, js.effort),
        joint_states_count=int(js.t_stamp.size),
        first_stamp_s=float(js.t_stamp[0]), last_stamp_s=float(js.t_stamp[-1]),
        motor_voltage=_digest(bag.voltage.values),
        motor_voltage_count=int(bag.voltage.values.size),
        commands=_digest(commands) if commands is not None else '',
        commands_count=int(commands.shape[0]) if commands is not None else 0,
        analysis=hashlib.sha256(table).hexdigest(), code=code)
