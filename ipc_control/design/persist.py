"""
The gain service's accepted design on disk, so that a retune survives a restart. No ROS.

The file holds the design parameters of the last accepted design (what ``ros2 param set``
changed, and everything else it was solved with) and, for a reader, the gain it gave. It is
written atomically (a temporary file in the same folder, then ``os.replace``), so a killed
service leaves the previous design or the new one, never half a file.

One file per node: the ``persist_file`` setting names the file, and the node's fully
qualified name goes into it (:func:`node_file`: ``design.yaml`` of ``/robot1/gain_service``
is ``design.robot1.gain_service.yaml``), so two nodes given the same setting (one shipped
params file for ``/robot1`` and ``/robot2``) never read or write each other's design. The
file also records the node it belongs to, and a file of another node is refused on load.
"""
from __future__ import annotations

from datetime import datetime, timezone
import os
from pathlib import Path
import tempfile
from typing import Any, Iterable, Mapping, Sequence

from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import read_yaml_file
import yaml

DESIGN_KEY = 'design'
GAIN_KEY = 'K'
SAVED_KEY = 'saved'
NODE_KEY = 'node'


def expand(path: str) -> Path:
    """Return ``path`` with ``~`` and environment variables expanded."""
    return Path(os.path.expandvars(os.path.expanduser(path)))


def node_file(setting: str, node: str) -> Path:
    """
    Return the file of the node ``node`` (fully qualified) for the ``persist_file`` setting.

    ``~`` and environment variables are expanded; the node's name, its ``/`` written as
    ``.`` (no ROS name holds a dot, so two nodes never get one file), goes between the file's
    stem and suffix: ``~/d.yaml`` of ``/robot1/gain_service`` is
    ``~/d.robot1.gain_service.yaml``.
    """
    path = expand(setting)
    key = node.strip('/').replace('/', '.')
    if not path.name or not key:
        raise ConfigError(f'persist_file {setting!r} of node {node!r} names no file')
    return path.with_name(f'{path.stem}.{key}{path.suffix}')


def _plain(value: Any) -> Any:
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [float(item) for item in value]
    return value


def save_design(path: Path, values: Mapping[str, Any], gain: Iterable[float], *,
                node: str) -> None:
    """Write the design parameters ``values`` of ``node`` and their gain to ``path`` atomically."""
    document = {
        NODE_KEY: node,
        SAVED_KEY: datetime.now(timezone.utc).isoformat(timespec='seconds'),
        GAIN_KEY: [float(k) for k in gain],
        DESIGN_KEY: {name: _plain(value) for name, value in values.items()},
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=path.name, dir=path.parent)
        with os.fdopen(handle, 'w') as stream:
            yaml.safe_dump(document, stream, sort_keys=False)
        os.replace(temporary, path)
    except OSError as err:
        raise ConfigError(f'cannot save the design to {path}: {err.strerror or err}') from err


def load_design(path: Path, names: Sequence[str], *,
                node: str) -> tuple[dict[str, Any], str] | None:
    """
    Return (design parameter values, when saved) of ``node`` from ``path``; None if no file.

    Only the names in ``names`` are returned; a file that is not a saved design, or one saved
    by another node (its ``node`` entry is not ``node``), raises ConfigError (the caller logs
    it and starts from its parameters).
    """
    if not path.exists():
        return None
    document = read_yaml_file(path, 'saved design')
    if not isinstance(document, dict) or not isinstance(document.get(DESIGN_KEY), dict):
        raise ConfigError(f'saved design {path} has no {DESIGN_KEY!r} mapping')
    owner = document.get(NODE_KEY)
    if owner != node:
        raise ConfigError(f'saved design {path} belongs to node {owner!r}, not {node!r}')
    design = document[DESIGN_KEY]
    values = {name: design[name] for name in names if name in design}
    return values, str(document.get(SAVED_KEY, 'unknown time'))
