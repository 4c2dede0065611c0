"""
The gain service's accepted design on disk, so that a retune survives a restart. No ROS.

The file holds the design parameters of the last accepted design (what ``ros2 param set``
changed, and everything else it was solved with) and, for a reader, the gain it gave. It is
written atomically (a temporary file in the same folder, then ``os.replace``), so a killed
service leaves the previous design or the new one, never half a file.
"""
from __future__ import annotations

from datetime import datetime, timezone
import os
from pathlib import Path
import tempfile
from typing import Any, Mapping, Sequence

from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import read_yaml_file
import yaml

DESIGN_KEY = 'design'
GAIN_KEY = 'K'
SAVED_KEY = 'saved'


def expand(path: str) -> Path:
    """Return ``path`` with ``~`` and environment variables expanded."""
    return Path(os.path.expandvars(os.path.expanduser(path)))


def _plain(value: Any) -> Any:
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [float(item) for item in value]
    return value


def save_design(path: Path, values: Mapping[str, Any], gain: Sequence[float]) -> None:
    """Write the design parameters ``values`` and their gain to ``path`` atomically."""
    document = {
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


def load_design(path: Path, names: Sequence[str]) -> tuple[dict[str, Any], str] | None:
    """
    Return (design parameter values, when saved) from ``path``; None if there is no file.

    Only the names in ``names`` are returned; a file that is not a saved design raises
    ConfigError (the caller logs it and starts from its parameters).
    """
    if not path.exists():
        return None
    document = read_yaml_file(path, 'saved design')
    if not isinstance(document, dict) or not isinstance(document.get(DESIGN_KEY), dict):
        raise ConfigError(f'saved design {path} has no {DESIGN_KEY!r} mapping')
    design = document[DESIGN_KEY]
    values = {name: design[name] for name in names if name in design}
    return values, str(document.get(SAVED_KEY, 'unknown time'))
