"""
The ``design`` executable's YAML configuration: read once, checked field by field.

Layout (``config/design.yaml`` is the paper's case)::

    plant:                       # exactly one of:
      preset: paper              #   the paper's numeric A, B
      physical_params_file: f    #   a file like physical.yaml (relative to this config)
      physical_params: {...}     #   the same fields inline
    q: [100.0, 1.0, 2000.0, 1.0] # diagonal of Q, or a 4x4 matrix (symmetric PSD)
    r: 1.0                       # R > 0
    x0: [0.0, 0.0, 0.1, 0.0]     # initial state of the gamma bound
    rate_hz: 200.0               # control rate of the sampled-loop check (optional)
    options:                     # optional, all entries optional
      decay_rate: 0.0            # 1/s, every pole left of -decay_rate (0 = off)
      v_max_bound: 0.0           # V, |V| <= v_max_bound on the ellipsoid through x0 (0 = off)
      robust_rod_mass: [0.8, 1.2]  # robust_<field>: [low, high] factors ([] = nominal)
      loop: continuous           # or sampled: v_max_bound certified for the 200 Hz loop
    spec: {...}                  # optional: design to a specification (design/spec.py)

The design inputs have the gain service's parameter names and go through the same checks
(``design/request.py``: one range, one way to say off, one error text); this module adds only
what is YAML's (numbers written as text, lists of the wrong length, unknown fields). Every
error is a ConfigError that names the file and the field.
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
import math
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

from ipc_control.design.lmi import DEFAULT_RATE_HZ, DesignOptions, vertices_from_ranges
from ipc_control.design.lmi_inputs import cost_matrices
from ipc_control.design.model import linearise, PAPER_A, PAPER_B
from ipc_control.design.request import (
    check_decay_rate, check_q, check_q_full, check_r, check_robust, check_v_max_bound, check_x0,
    ROBUST_PARAMETERS, ROBUST_PREFIX)
from ipc_lmi.contract import N_STATES
from ipc_lmi.errors import ConfigError, DesignInputError
from ipc_lmi.physical import load_physical_params, PhysicalParams, read_yaml_file
import numpy as np

PLANT_PRESETS = {'paper': (PAPER_A, PAPER_B)}
PLANT_KEYS = ('preset', 'physical_params_file', 'physical_params')
TOP_KEYS = ('plant', 'q', 'r', 'x0', 'rate_hz', 'options', 'spec')
OPTION_KEYS = ('decay_rate', 'v_max_bound', *ROBUST_PARAMETERS, 'loop')
# Earlier names, refused with the one to write now.
RENAMED_OPTIONS = {'v_max': 'v_max_bound (V; 0 = no input bound)',
                   'robust_ranges': 'robust_<field>: [low, high], one entry per field (' +
                                    ', '.join(ROBUST_PARAMETERS) + ')'}
LOOPS = ('continuous', 'sampled')
T = TypeVar('T')


@dataclass(frozen=True)
class DesignConfig:
    """A checked design configuration, ready for the LMI designer."""

    source: str
    plant: str                       # a description, e.g. 'preset paper'
    a: np.ndarray
    b: np.ndarray
    q: np.ndarray                    # (4, 4)
    r: float
    x0: np.ndarray
    rate_hz: float
    options: DesignOptions
    robust_ranges: dict[str, tuple[float, float]]
    spec: Any = None                 # the raw ``spec`` section (design.spec.parse_spec)
    loop: str = 'continuous'         # which loop the input bound is certified for
    params: PhysicalParams | None = None


class _Fields:
    """Read fields of one mapping, every error naming the config file and the field."""

    def __init__(self, source: str, data: Any, where: str = '') -> None:
        self.source = source
        self.where = where
        if not isinstance(data, Mapping):
            raise self.error('', f'expected a mapping of names to values, got {data!r}')
        self.data = data

    def error(self, name: str, message: str) -> ConfigError:
        field_name = f'{self.where}{name}' if name else self.where.rstrip('.') or 'top level'
        return ConfigError(f'design config {self.source}: field {field_name!r}: {message}')

    def checked(self, name: str, check: Callable[[Any], T], value: Any) -> T:
        """Run one of the design inputs' checks (design/request.py), naming the field."""
        try:
            return check(value)
        except DesignInputError as err:
            raise self.error(name, str(err)) from err

    def reject_unknown(self, known: tuple[str, ...],
                       renamed: Mapping[str, str] | None = None) -> None:
        for name in self.data:
            if renamed and name in renamed:
                raise self.error(str(name), f'renamed: write {renamed[name]}')
            if name not in known:
                raise self.error(str(name), f'unknown field; expected one of {", ".join(known)}')

    def require(self, name: str) -> Any:
        if name not in self.data:
            raise self.error(name, 'missing')
        return self.data[name]

    def number(self, name: str, value: Any) -> float:
        if isinstance(value, str):
            raise self.error(name, f'expected a number, got the text {value!r} (YAML reads '
                             '1e3 as text: write 1000.0 or 1.0e+3)')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f'expected a number, got {value!r}')
        if not math.isfinite(value):
            raise self.error(name, f'must be finite, got {value!r}')
        return float(value)

    def numbers(self, name: str, value: Any, length: int) -> list[float]:
        if not isinstance(value, list) or len(value) != length:
            raise self.error(name, f'expected a list of {length} numbers, got {value!r}')
        return [self.number(name, item) for item in value]


def _plant(fields_: _Fields, base: Path) -> tuple[str, np.ndarray, np.ndarray,
                                                  PhysicalParams | None]:
    plant = _Fields(fields_.source, fields_.require('plant'), 'plant.')
    plant.reject_unknown(PLANT_KEYS)
    given = [key for key in PLANT_KEYS if key in plant.data]
    if len(given) != 1:
        raise fields_.error('plant', f'give exactly one of {", ".join(PLANT_KEYS)}')
    key = given[0]
    value = plant.data[key]
    if key == 'preset':
        if value not in PLANT_PRESETS:
            raise plant.error(key, f'unknown preset {value!r}; known: {", ".join(PLANT_PRESETS)}')
        a, b = PLANT_PRESETS[value]
        return f'preset {value}', a.copy(), b.copy(), None
    try:
        if key == 'physical_params_file':
            if not isinstance(value, str) or not value:
                raise plant.error(key, f'expected a file name, got {value!r}')
            path = Path(value) if Path(value).is_absolute() else base / value
            params = load_physical_params(path)
            description = f'physical parameters from {path}'
        else:
            params = PhysicalParams.from_mapping(value, source='physical parameters')
            description = 'physical parameters (inline)'
    except ConfigError as err:
        raise plant.error(key, str(err)) from err
    a, b = linearise(params)
    return description, a, b, params


def _costs(fields_: _Fields) -> tuple[np.ndarray, float, np.ndarray]:
    raw_q = fields_.require('q')
    if isinstance(raw_q, list) and raw_q and all(isinstance(row, list) for row in raw_q):
        if len(raw_q) != N_STATES:
            raise fields_.error('q', f'a matrix Q needs {N_STATES} rows, got {len(raw_q)}')
        rows = [fields_.numbers('q', row, N_STATES) for row in raw_q]
        q = np.array(fields_.checked('q', check_q_full, [v for row in rows for v in row])
                     ).reshape(N_STATES, N_STATES)
    else:
        q = np.array(fields_.checked('q', check_q, fields_.numbers('q', raw_q, N_STATES)))
    r = fields_.checked('r', check_r, fields_.number('r', fields_.require('r')))
    try:
        q_matrix, _ = cost_matrices(q, r, N_STATES)  # symmetric and PSD (the designer's own)
    except DesignInputError as err:
        raise fields_.error('q', str(err)) from err
    x0 = fields_.checked('x0', check_x0, fields_.numbers('x0', fields_.require('x0'), N_STATES))
    return q_matrix, r, np.array(x0)


def _options(fields_: _Fields, params: PhysicalParams | None) -> tuple[
        DesignOptions, dict[str, tuple[float, float]]]:
    options = _Fields(fields_.source, fields_.data.get('options') or {}, 'options.')
    options.reject_unknown(OPTION_KEYS, RENAMED_OPTIONS)
    decay = options.checked('decay_rate', check_decay_rate,
                            options.number('decay_rate', options.data.get('decay_rate', 0.0)))
    bound = options.checked('v_max_bound', check_v_max_bound,
                            options.number('v_max_bound', options.data.get('v_max_bound', 0.0)))
    ranges = {}
    for name in ROBUST_PARAMETERS:
        raw = options.data.get(name, [])
        value = options.numbers(name, raw, 2) if raw else []
        bounds = options.checked(name, functools.partial(check_robust, name), value)
        if bounds is not None:
            ranges[name[len(ROBUST_PREFIX):]] = bounds
    vertices: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    if ranges:
        if params is None:
            raise options.error(next(ROBUST_PREFIX + name for name in ranges),
                                'scales physical parameters: give plant.physical_params_file '
                                'or plant.physical_params')
        vertices = tuple(vertices_from_ranges(params, ranges))
    return DesignOptions(decay, bound if bound > 0.0 else None, vertices), ranges


def parse_design_config(data: Any, source: str, base: Path) -> DesignConfig:
    """Check parsed YAML ``data``; relative file names are taken from ``base``."""
    top = _Fields(source, data)
    top.reject_unknown(TOP_KEYS)
    plant, a, b, params = _plant(top, base)
    q, r, x0 = _costs(top)
    rate_hz = top.number('rate_hz', top.data.get('rate_hz', DEFAULT_RATE_HZ))
    if rate_hz <= 0.0:
        raise top.error('rate_hz', f'must be > 0 (Hz), got {rate_hz:g}')
    options, ranges = _options(top, params)
    loop = (top.data.get('options') or {}).get('loop', 'continuous')
    if loop not in LOOPS:
        raise top.error('options.loop', f'expected one of {", ".join(LOOPS)}, got {loop!r}')
    if loop == 'sampled' and (options.v_max is None or options.decay_rate > 0.0
                              or options.vertices):
        raise top.error('options.loop', 'sampled: certifies the input bound v_max_bound on the '
                        'sampled loop; give v_max_bound and no decay_rate or robust_<field>')
    return DesignConfig(source, plant, a, b, q, r, x0, rate_hz, options, ranges,
                        spec=top.data.get('spec'), loop=loop, params=params)


def load_design_config(path: str | Path) -> DesignConfig:
    """Read and check a design configuration file."""
    path = Path(path)
    data = read_yaml_file(path, 'design config')
    return parse_design_config(data, str(path), path.parent)
