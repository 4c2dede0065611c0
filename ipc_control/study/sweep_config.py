"""
The Monte Carlo sweep's YAML config (``config/sweep.yaml``), validated into a ``SweepConfig``.

Every key is checked once here (type, range, known name) and a bad one is a ConfigError naming
it; the rest of the sweep never sees raw YAML. Spreads: each physical parameter of
``config/physical.yaml`` is multiplied by a uniform factor in ``[low, high]``; each initial
state component is uniform in ``[low, high]``; a push (horizontal force on the rod's centre of
mass) happens with a probability, with a uniform force and start time; the state the law sees
carries Gaussian noise of the given standard deviations (per sample, per component).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Mapping

from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import read_yaml_file
from ipc_sim.closed_loop import LoopSettings, RECOVERED_THETA, RECOVERED_X

PARAMETERS = ('cart_mass', 'rod_mass', 'rod_half_length', 'motor_alpha', 'motor_beta')
LOOP_KEYS = ('control_rate_hz', 'physics_rate_hz', 'supply_voltage', 'v_max', 'theta_limit',
             'x_limit', 'delay_samples')
MAX_RUNS = 10_000_000
MAX_CHUNK = 100_000
MAX_DURATION = 600.0   # s per run
MIN_FACTOR = 0.01      # parameter factors within [MIN_FACTOR, MAX_FACTOR]
MAX_FACTOR = 10.0
TOP_KEYS = ('runs', 'seed', 'duration', 'chunk_size', 'worst_cases', 'gain_file',
            'physical_params_file', 'x_ref', 'loop', 'parameters', 'initial_state', 'push',
            'noise', 'success')

Range = tuple[float, float]


@dataclass(frozen=True)
class PushSpread:
    """A push with ``probability``: uniform force (N) and start (s), fixed duration (s)."""

    probability: float = 0.0
    force: Range = (0.0, 0.0)
    start: Range = (0.0, 0.0)
    duration: float = 0.1


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: what to run and how it is judged."""

    runs: int = 1000
    seed: int = 0
    duration: float = 5.0
    chunk_size: int = 500
    worst_cases: int = 5
    gain_file: str = ''
    physical_params_file: str = ''
    x_ref: float = 0.0
    loop: LoopSettings = LoopSettings(delay_samples=1)
    parameters: dict[str, Range] = field(default_factory=dict)
    initial_state: dict[str, Range] = field(default_factory=dict)
    push: PushSpread = PushSpread()
    noise: dict[str, float] = field(default_factory=dict)
    theta_band: float = RECOVERED_THETA
    x_band: float = RECOVERED_X


def _number(value: Any, where: str, low: float = -math.inf, high: float = math.inf,
            positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f'{where} must be a finite number, got {value!r}')
    if positive and value <= 0.0:
        raise ConfigError(f'{where} must be > 0, got {value!r}')
    if not low <= value <= high:
        raise ConfigError(f'{where} must be within [{low:g}, {high:g}], got {value!r}')
    return float(value)


def _integer(value: Any, where: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f'{where} must be a whole number within [{low}, {high}], got '
                          f'{value!r}')
    return value


def _range(value: Any, where: str, low: float = -math.inf, high: float = math.inf) -> Range:
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f'{where} must be a list [low, high], got {value!r}')
    a, b = (_number(item, where, low, high) for item in value)
    if a > b:
        raise ConfigError(f'{where}: low {a:g} > high {b:g}')
    return a, b


def _mapping(value: Any, where: str, known: tuple[str, ...]) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f'{where} must be a mapping, got {type(value).__name__}')
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ConfigError(f'{where}: unknown key(s) {", ".join(map(str, unknown))} '
                          f'(known: {", ".join(known)})')
    return value


def _loop(data: Mapping[str, Any]) -> LoopSettings:
    values: dict[str, Any] = {}
    for key in LOOP_KEYS:
        if key in data:
            where = f'loop.{key}'
            values[key] = (_integer(data[key], where, 0, 100) if key == 'delay_samples'
                           else _number(data[key], where, positive=True))
    settings = LoopSettings(delay_samples=1)
    settings = LoopSettings(**{**settings.__dict__, **values})
    settings.substeps()  # the physics rate must be a whole multiple of the control rate
    if settings.v_max > settings.supply_voltage:
        raise ConfigError(f'loop.v_max {settings.v_max:g} V exceeds loop.supply_voltage '
                          f'{settings.supply_voltage:g} V')
    return settings


def parse_config(data: Any, source: str = 'sweep config') -> SweepConfig:
    """Validate a parsed YAML mapping; ConfigError naming the first bad key."""
    try:
        top = _mapping(data, 'the config', TOP_KEYS)
        default = SweepConfig()
        params = _mapping(top.get('parameters'), 'parameters', PARAMETERS)
        initial = _mapping(top.get('initial_state'), 'initial_state', STATE_NAMES)
        push = _mapping(top.get('push'), 'push', ('probability', 'force', 'start', 'duration'))
        noise = _mapping(top.get('noise'), 'noise', STATE_NAMES)
        success = _mapping(top.get('success'), 'success', ('theta_band', 'x_band'))
        duration = _number(top.get('duration', default.duration), 'duration', 0.0,
                           MAX_DURATION, positive=True)
        spread = PushSpread(
            probability=_number(push.get('probability', 0.0), 'push.probability', 0.0, 1.0),
            force=_range(push.get('force', [0.0, 0.0]), 'push.force', -1e3, 1e3),
            start=_range(push.get('start', [0.0, 0.0]), 'push.start', 0.0, duration),
            duration=_number(push.get('duration', 0.1), 'push.duration', 0.0, duration))
        return SweepConfig(
            runs=_integer(top.get('runs', default.runs), 'runs', 1, MAX_RUNS),
            seed=_integer(top.get('seed', default.seed), 'seed', 0, 2 ** 63 - 1),
            duration=duration,
            chunk_size=_integer(top.get('chunk_size', default.chunk_size), 'chunk_size', 1,
                                MAX_CHUNK),
            worst_cases=_integer(top.get('worst_cases', default.worst_cases), 'worst_cases',
                                 0, 1000),
            gain_file=_text(top.get('gain_file', ''), 'gain_file'),
            physical_params_file=_text(top.get('physical_params_file', ''),
                                       'physical_params_file'),
            x_ref=_number(top.get('x_ref', 0.0), 'x_ref', -10.0, 10.0),
            loop=_loop(_mapping(top.get('loop'), 'loop', LOOP_KEYS)),
            parameters={name: _range(params[name], f'parameters.{name}', MIN_FACTOR,
                                     MAX_FACTOR)
                        for name in PARAMETERS if name in params},
            initial_state={name: _range(initial[name], f'initial_state.{name}', -100.0, 100.0)
                           for name in STATE_NAMES if name in initial},
            push=spread,
            noise={name: _number(noise[name], f'noise.{name}', 0.0, 100.0)
                   for name in STATE_NAMES if name in noise},
            theta_band=_number(success.get('theta_band', RECOVERED_THETA),
                               'success.theta_band', positive=True),
            x_band=_number(success.get('x_band', RECOVERED_X), 'success.x_band',
                           positive=True))
    except ConfigError as err:
        raise ConfigError(f'{source}: {err}') from err


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f'{where} must be a string, got {value!r}')
    return value


def load_config(path: str | Path) -> SweepConfig:
    """Read and validate a sweep config file."""
    return parse_config(read_yaml_file(path, 'sweep config'), str(path))
