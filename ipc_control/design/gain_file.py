"""
The gain file: YAML with ``K: [k1, k2, k3, k4]`` (u = K x) and the design's metadata.

Written by ``design`` (atomically: a temporary file in the same folder, then a rename, so a
reader never sees half a file) and read by ``controller``. Reading checks that the file exists,
parses, and holds four finite numbers under ``K``; everything else is metadata.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
from pathlib import Path
import tempfile
from typing import Any, Mapping, TYPE_CHECKING

from ipc_lmi.bounded_log import shape_of
from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import read_yaml_file
import numpy as np
import yaml

if TYPE_CHECKING:  # the controller reads gain files: keep cvxpy out of its start-up
    from ipc_control.design.lmi import DesignResult

FIGURE_DIGITS = 10
HEADER = ('# State-feedback gain u = K x, state [x, xdot, theta, thetadot] (m, m/s, rad, rad/s),\n'
          '# u in volts. Written by `ros2 run ipc_lmi design`; read by the controller.\n')


@dataclass(frozen=True)
class GainFile:
    """A gain read from a file, with everything else the file holds."""

    K: np.ndarray
    metadata: dict[str, Any]
    path: Path


def _plain(value: Any) -> Any:
    """Convert numpy values to the plain Python numbers and lists that YAML writes."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, np.generic):
        return value.item()
    return value


def significant(value: complex | float, digits: int = FIGURE_DIGITS) -> complex | float:
    """Return ``value`` to ``digits`` significant digits."""
    if isinstance(value, complex):
        return complex(significant(value.real, digits), significant(value.imag, digits))
    return float(f'{float(value):.{digits}g}')


def gain_document(result: DesignResult, metadata: Mapping[str, Any] | None = None,
                  digits: int | None = None) -> dict[str, Any]:
    """
    Return the mapping written to a gain file for ``result`` plus extra ``metadata``.

    With ``digits`` the figures of the result are given to that many significant digits
    (``design`` writes ``FIGURE_DIGITS``): the last digits of a polished K, P and gamma and of
    the poles and spectral radius LAPACK computes from them are round-off that differs between
    CPUs (1e-14 relative), not a property of the design. Without it, full precision.
    """
    def fig(value: Any) -> Any:
        return value if digits is None else significant(value, digits)

    options = result.options
    document = {
        'K': [fig(k) for k in result.K],
        'state': list(STATE_NAMES),
        'gamma': fig(result.gamma),
        'Q': result.Q,
        'R': result.R,
        'x0': result.x0,
        'eigenvalues': [fig(complex(value)) for value in result.eigenvalues],
        'sampled_spectral_radius': fig(result.sampled_spectral_radius),
        'solver': result.solver,
        'status': result.status,
        'options': {'decay_rate': options.decay_rate, 'v_max': options.v_max,
                    'n_vertices': len(options.vertices)},
        'P': [[fig(value) for value in row] for row in np.asarray(result.P)],
    }
    for key, value in (metadata or {}).items():
        if key in document:
            raise ConfigError(f'metadata key {key!r} would overwrite the design result')
        document[key] = value
    return _plain(document)


def write_gain_file(path: str | Path, result: DesignResult,
                    metadata: Mapping[str, Any] | None = None, digits: int | None = None
                    ) -> Path:
    """Write the gain file atomically; raise ConfigError if the folder is not writable."""
    return _write_document(Path(path), gain_document(result, metadata, digits))


def set_metadata(path: str | Path, key: str, value: Any) -> Path:
    """
    Set one metadata entry of an existing gain file (atomically); K itself cannot be set.

    Used to add a certificate computed after the design (``region_of_attraction``); the file
    is read and checked first, so a bad file is refused and left as it was.
    """
    if key == 'K':
        raise ConfigError('set_metadata does not change the gain K')
    path = Path(path)
    read_gain_file(path)
    document = read_yaml_file(path, 'gain file')
    document[key] = _plain(value)
    return _write_document(path, document)


def _write_document(path: Path, document: Mapping[str, Any]) -> Path:
    """Write a gain document with the header, atomically."""
    text = HEADER + '# eigenvalues are [real, imaginary] pairs of A + B K.\n' + yaml.safe_dump(
        dict(document), sort_keys=False, default_flow_style=None, width=99)
    temporary = None
    try:
        with tempfile.NamedTemporaryFile('w', dir=path.parent, prefix=f'.{path.name}.',
                                         suffix='.tmp', delete=False) as handle:
            temporary = Path(handle.name)
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except OSError as err:
        if temporary is not None:
            temporary.unlink(missing_ok=True)
        raise ConfigError(f'cannot write gain file {path}: {err.strerror or err}') from err
    return path


def read_gain_file(path: str | Path, n_states: int = len(STATE_NAMES)) -> GainFile:
    """Read a gain file; raise ConfigError saying what is missing or malformed."""
    path = Path(path)
    data = read_yaml_file(path, 'gain file')
    if not isinstance(data, dict):
        raise ConfigError(f'gain file {path}: expected a mapping with a key K, got a '
                          f'{shape_of(data)}')
    if 'K' not in data:
        raise ConfigError(f'gain file {path}: no key K (the gain [k1, k2, k3, k4])')
    raw = data['K']
    if not isinstance(raw, list) or len(raw) != n_states:
        raise ConfigError(f'gain file {path}: K must be a list of {n_states} numbers, got a '
                          f'{shape_of(raw)}')
    for index, item in enumerate(raw):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(
                item):
            # Only the type, or a number: a refusal never echoes the file's text.
            shown = repr(item) if isinstance(item, float) else f'a {type(item).__name__}'
            raise ConfigError(f'gain file {path}: K must hold finite numbers, K[{index}] is '
                              f'{shown}')
    metadata = {key: value for key, value in data.items() if key != 'K'}
    return GainFile(np.array(raw, dtype=float), metadata, path)
