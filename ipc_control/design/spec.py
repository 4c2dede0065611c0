"""
Design to a specification: the spec's lines, their measurement, and the search for a gain.

A :class:`Specification` holds the paper's requirements as explicit lines for two test cases,
a tilt recovery and a cart set-point step (settling time and band, overshoot or peak tilt,
rise time, and the supply limit on the applied voltage). :func:`spec_search` walks a grid of
pole regions (decay rate x damping sector, inside a disk), designs one certified gain per
region by LMI (``regional.RegionalDesigner``: D-stability, the gamma cost and |V| <= supply on
an ellipsoid holding both test states), checks it like every gain (``gain_check``), and has
a verifier of the caller's run it on the robot; the lines are measured on what it returns.
The regions are independent tasks, run in this process, on local processes or on a Dask
cluster (``ipc_lmi.task_map``), with the same candidates on any of them. The chosen gain meets
every line with the largest smallest margin; when none does, the best compromise is the one
whose worst line misses least. No ROS, no simulator here: the CLI passes a verifier that runs
``ipc_sim.closed_loop`` (the nonlinear pybullet robot).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import itertools
import math
from typing import Any, Callable, ContextManager, Mapping, Sequence

from ipc_control.analysis import metrics
from ipc_control.design.gain_check import check_gain
from ipc_control.design.regional import Region, RegionalDesigner, RegionalResult
from ipc_lmi.errors import ConfigError, GainRejectedError, IpcLmiError
from ipc_lmi.task_map import map_chunks
import numpy as np


@dataclass(frozen=True)
class CaseSpec:
    """The requirements on one test case; ``peak_deg`` is overshoot or peak tilt."""

    settling_time_s: float = 5.0
    band_fraction: float = 0.02
    peak_deg: float = 10.0
    rise_time_s: float = 0.5


@dataclass(frozen=True)
class SearchGrid:
    """The pole regions tried, in this order; each region is one LMI solve and one check."""

    decay_rates: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
    sector_degs: tuple[float, ...] = (45.0, 60.0, 75.0)
    max_pole_magnitude: float = 60.0

    def regions(self) -> list[Region]:
        """Return every (decay rate, sector) pair inside the disk."""
        return [Region(alpha, sector, self.max_pole_magnitude)
                for alpha, sector in itertools.product(self.decay_rates, self.sector_degs)]


@dataclass(frozen=True)
class Specification:
    """The paper's specification (Section I; design notes erratum 6) made explicit."""

    supply_voltage: float = 12.0
    tilt_rad: float = 0.1
    step_m: float = 0.1
    tilt: CaseSpec = CaseSpec()
    cart: CaseSpec = CaseSpec()
    duration_s: float = 10.0
    delay_samples: int = 1
    grid: SearchGrid = SearchGrid()

    def test_states(self) -> list[np.ndarray]:
        """Return the test cases as initial states relative to the set-point."""
        return [np.array([0.0, 0.0, self.tilt_rad, 0.0]),
                np.array([-self.step_m, 0.0, 0.0, 0.0])]


@dataclass(frozen=True)
class Run:
    """One verified run at the control rate: time, cart position, tilt, applied voltage."""

    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    voltage: np.ndarray
    fell: bool


# verify(K) -> (tilt recovery from tilt_rad, cart step of step_m from rest)
Verifier = Callable[[np.ndarray], tuple[Run, Run]]
# verifier() -> a context that yields a Verifier and frees what it holds (a simulator) on exit;
# it must pickle to run on other processes (e.g. functools.partial of a module function).
VerifierFactory = Callable[[], ContextManager[Verifier]]


@dataclass(frozen=True)
class SpecLine:
    """One line of the table: what is required and what was measured."""

    case: str
    metric: str
    definition: str
    unit: str
    limit: float
    value: float | None
    inclusive: bool = False    # '<=' (supply) rather than '<'

    @property
    def met(self) -> bool:
        if self.value is None:
            return False
        return self.value <= self.limit if self.inclusive else self.value < self.limit

    @property
    def margin(self) -> float:
        """Return (limit - value) / limit: > 0 met with room, < 0 missed; -inf unmeasured."""
        return -math.inf if self.value is None else (self.limit - self.value) / self.limit

    def required(self) -> str:
        return f'{"<=" if self.inclusive else "<"} {self.limit:g} {self.unit}'

    def achieved(self) -> str:
        return 'not measured (fell or did not settle)' if self.value is None else \
            f'{self.value:.3f} {self.unit}'

    def as_dict(self) -> dict[str, Any]:
        return {'case': self.case, 'metric': self.metric, 'definition': self.definition,
                'required': self.required(), 'limit': self.limit, 'value': self.value,
                'unit': self.unit, 'met': self.met}


@dataclass(frozen=True)
class Candidate:
    """One region tried: its certified gain and measured lines, or why it was dropped."""

    region: Region
    result: RegionalResult | None
    lines: tuple[SpecLine, ...] = ()
    dropped: str | None = None

    @property
    def met(self) -> bool:
        return self.dropped is None and all(line.met for line in self.lines)

    @property
    def worst_margin(self) -> float:
        return -math.inf if self.dropped else min(line.margin for line in self.lines)


@dataclass(frozen=True)
class SpecOutcome:
    """The chosen candidate (or the best compromise) and every candidate tried."""

    spec: Specification
    chosen: Candidate | None
    candidates: tuple[Candidate, ...]
    explanation: str = ''
    unmet: tuple[SpecLine, ...] = field(default_factory=tuple)

    @property
    def met(self) -> bool:
        return self.chosen is not None and self.chosen.met


def measure_lines(spec: Specification, tilt: Run, cart: Run) -> tuple[SpecLine, ...]:
    """Measure every line of ``spec`` on a tilt-recovery run and a cart-step run."""
    tilt_case, cart_case = spec.tilt, spec.cart
    t_resp = metrics.step_response(
        tilt.t, tilt.theta, tilt.theta[0], 0.0, band_fraction=tilt_case.band_fraction,
        band_floor=metrics.THETA_BAND_FLOOR_RAD, min_step=metrics.MIN_TILT_STEP_RAD,
        confirm_s=metrics.SETTLE_CONFIRM_S)
    c_resp = metrics.step_response(
        cart.t, cart.x, cart.x[0], cart.x[0] + spec.step_m,
        band_fraction=cart_case.band_fraction, band_floor=metrics.X_BAND_FLOOR_M,
        min_step=metrics.MIN_CART_STEP_M, confirm_s=metrics.SETTLE_CONFIRM_S)
    fell_t, fell_c = tilt.fell, cart.fell
    tilt_name = f'tilt recovery from {spec.tilt_rad:g} rad'
    cart_name = f'cart step of {spec.step_m:g} m'
    band_t = f'{100.0 * tilt_case.band_fraction:g}%'
    band_c = f'{100.0 * cart_case.band_fraction:g}%'
    return (
        SpecLine(tilt_name, 'settling time',
                 f'theta within max({band_t} |theta0|, 1 mrad) of 0 until the end', 's',
                 tilt_case.settling_time_s, None if fell_t else t_resp.settling_time),
        SpecLine(tilt_name, 'overshoot', 'peak of theta on the other side of 0', 'deg',
                 tilt_case.peak_deg, None if fell_t else math.degrees(t_resp.overshoot)),
        SpecLine(tilt_name, 'rise time', 'theta from 0.9 theta0 to 0.1 theta0', 's',
                 tilt_case.rise_time_s, None if fell_t else t_resp.rise_time),
        SpecLine(tilt_name, 'peak |V|', 'largest applied voltage (supply limit)', 'V',
                 spec.supply_voltage, float(np.max(np.abs(tilt.voltage))), inclusive=True),
        SpecLine(cart_name, 'settling time',
                 f'x within max({band_c} of the step, 1 mm) of x_ref until the end', 's',
                 cart_case.settling_time_s, None if fell_c else c_resp.settling_time),
        SpecLine(cart_name, 'peak tilt', 'largest |theta| during the move', 'deg',
                 cart_case.peak_deg,
                 None if fell_c else math.degrees(float(np.max(np.abs(cart.theta))))),
        SpecLine(cart_name, 'rise time', 'x from 10% to 90% of the step', 's',
                 cart_case.rise_time_s, None if fell_c else c_resp.rise_time),
        SpecLine(cart_name, 'peak |V|', 'largest applied voltage (supply limit)', 'V',
                 spec.supply_voltage, float(np.max(np.abs(cart.voltage))), inclusive=True),
    )


def spec_search(spec: Specification, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float,
                verifier: VerifierFactory, rate_hz: float = 200.0, *, workers: int = 1,
                client: Any = None,
                progress: Callable[[Candidate], None] = lambda candidate: None) -> SpecOutcome:
    """
    Try every region of the grid; return the gain meeting every line with most margin.

    Each region is one task (``design_candidate``: its own LMI designer and its own verifier),
    mapped like the sweep's chunks (``workers`` local processes or a Dask ``client``) and put
    back in grid order: the candidates, and so the choice, are the same wherever they ran.
    ``progress`` gets each candidate as it is done.
    """
    tasks = [(spec, a, b, q, r, region, verifier, rate_hz) for region in spec.grid.regions()]
    candidates = map_chunks(design_candidate, tasks, workers=workers, client=client,
                            progress=progress)
    return choose(spec, tuple(candidates))


def design_candidate(spec: Specification, a: np.ndarray, b: np.ndarray, q: np.ndarray,
                     r: float, region: Region, verifier: VerifierFactory,
                     rate_hz: float) -> Candidate:
    """Design, check and verify one region with nothing shared with any other region."""
    # A fresh designer per region: a solve cannot depend on which regions ran before it here.
    designer = RegionalDesigner(a, b, q, r, spec.test_states(), spec.supply_voltage)
    try:
        result = designer.solve(region)
    except IpcLmiError as err:
        return Candidate(region, None, dropped=f'LMI: {err}')
    try:
        check_gain(result.K, a, b, rate_hz)
    except GainRejectedError as err:
        return Candidate(region, result, dropped=f'gain check: {err}')
    with verifier() as verify:
        tilt, cart = verify(result.K)
    return Candidate(region, result, measure_lines(spec, tilt, cart))


def choose(spec: Specification, candidates: tuple[Candidate, ...]) -> SpecOutcome:
    """Pick the candidate meeting every line with the largest smallest margin, or explain."""
    measured = [c for c in candidates if c.dropped is None]
    if not measured:
        reasons = '; '.join(sorted({c.dropped for c in candidates if c.dropped is not None}))[:400]
        return SpecOutcome(spec, None, candidates,
                           f'no region gave a certified gain that passes the gain checks '
                           f'({reasons})')
    # Ties (equal margins to the last digit) keep the earlier, gentler region: deterministic.
    best = max(measured, key=lambda c: c.worst_margin)
    if best.met:
        return SpecOutcome(spec, best, candidates)
    unmet = tuple(line for line in best.lines if not line.met)
    return SpecOutcome(spec, best, candidates, _explain(spec, best, candidates, unmet), unmet)


def _explain(spec: Specification, best: Candidate, candidates: Sequence[Candidate],
             unmet: Sequence[SpecLine]) -> str:
    """Say why the best compromise misses: which lines, and what limited faster regions."""
    names = ', '.join(f'{line.case}: {line.metric} {line.achieved()} (required '
                      f'{line.required()})' for line in unmet)
    infeasible = [c.region for c in candidates if c.dropped and c.dropped.startswith('LMI')]
    faster = [r.decay_rate for r in infeasible if r.decay_rate > best.region.decay_rate]
    text = f'best compromise {best.region.label()} misses {names}'
    if faster:
        text += (f'; every region with decay rate >= {min(faster):g} 1/s is infeasible with '
                 f'|V| <= {spec.supply_voltage:g} V on the ellipsoid of the test states: the '
                 'cart dynamics are non-minimum-phase (the cart must first move the wrong way '
                 'to tip the rod toward the goal), so a faster cart step or recovery needs more '
                 'voltage than the supply gives')
    elif any(line.metric == 'peak |V|' for line in unmet):
        text += '; the supply limit binds on the nonlinear robot'
    return text


# -- configuration ---------------------------------------------------------------------------
CASE_KEYS = ('settling_time_s', 'band_fraction', 'peak_deg', 'rise_time_s')
GRID_KEYS = ('decay_rates', 'sector_degs', 'max_pole_magnitude')
SPEC_KEYS = ('supply_voltage', 'tilt_rad', 'step_m', 'tilt_recovery', 'cart_step',
             'duration_s', 'delay_samples', 'search')


def _number(source: str, where: str, value: Any, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value):
        raise ConfigError(f'design config {source}: field {where!r}: expected a finite '
                          f'number, got {value!r}')
    if not low < value <= high:
        raise ConfigError(f'design config {source}: field {where!r}: must be in '
                          f'({low:g}, {high:g}], got {value!r}')
    return float(value)


def _mapping(source: str, where: str, value: Any, known: Sequence[str]) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f'design config {source}: field {where!r}: expected a mapping, got '
                          f'{value!r}')
    for key in value:
        if key not in known:
            raise ConfigError(f'design config {source}: field {where}.{key}: unknown; '
                              f'expected one of {", ".join(known)}')
    return value


def _case(source: str, where: str, value: Any) -> CaseSpec:
    data = _mapping(source, where, value, CASE_KEYS)
    limits = {'settling_time_s': (0.0, 60.0), 'band_fraction': (0.0, 0.5),
              'peak_deg': (0.0, 90.0), 'rise_time_s': (0.0, 60.0)}
    values = {key: _number(source, f'{where}.{key}', data[key], *limits[key])
              for key in CASE_KEYS if key in data}
    return CaseSpec(**values)


def _grid(source: str, value: Any) -> SearchGrid:
    data = _mapping(source, 'spec.search', value, GRID_KEYS)
    grid = SearchGrid()
    changes: dict[str, Any] = {}
    for key, (low, high) in (('decay_rates', (0.0, 100.0)), ('sector_degs', (0.0, 90.0))):
        if key in data:
            items = data[key]
            if not isinstance(items, list) or not items:
                raise ConfigError(f'design config {source}: field spec.search.{key}: expected '
                                  f'a non-empty list of numbers, got {items!r}')
            changes[key] = tuple(_number(source, f'spec.search.{key}', item, low, high)
                                 for item in items)
    if 'max_pole_magnitude' in data:
        changes['max_pole_magnitude'] = _number(
            source, 'spec.search.max_pole_magnitude', data['max_pole_magnitude'], 0.0, 1.0e4)
    return replace(grid, **changes)


def parse_spec(value: Any, source: str) -> Specification:
    """Check a ``spec`` mapping of a design config; every error names the field."""
    data = _mapping(source, 'spec', value, SPEC_KEYS)
    spec = Specification()
    changes: dict[str, Any] = {}
    for key, (low, high) in (('supply_voltage', (0.0, 1.0e3)), ('tilt_rad', (0.0, 1.5)),
                             ('step_m', (0.0, 1.0)), ('duration_s', (0.0, 600.0))):
        if key in data:
            changes[key] = _number(source, f'spec.{key}', data[key], low, high)
    if 'delay_samples' in data:
        delay = data['delay_samples']
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 10:
            raise ConfigError(f'design config {source}: field spec.delay_samples: expected '
                              f'an integer 0..10, got {delay!r}')
        changes['delay_samples'] = delay
    if 'tilt_recovery' in data:
        changes['tilt'] = _case(source, 'spec.tilt_recovery', data['tilt_recovery'])
    if 'cart_step' in data:
        changes['cart'] = _case(source, 'spec.cart_step', data['cart_step'])
    if 'search' in data:
        changes['grid'] = _grid(source, data['search'])
    return replace(spec, **changes)


def spec_with_overrides(base: Mapping[str, Any] | None,
                        overrides: Sequence[str]) -> dict[str, Any]:
    """Return ``base`` with ``KEY=VALUE`` overrides (dotted keys, YAML values) applied."""
    import yaml  # only the CLI's --spec needs it

    data: dict[str, Any] = _deep_copy(base or {})
    for item in overrides:
        key, sep, text = item.partition('=')
        if not sep or not key:
            raise ConfigError(f'--spec {item!r}: expected KEY=VALUE, e.g. '
                              'cart_step.rise_time_s=0.5')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ConfigError(f'--spec {item!r}: the value is not valid YAML') from err
        node = data
        parts = key.split('.')
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f'--spec {item!r}: {part} is not a section')
            node = child
        node[parts[-1]] = value
    return data


def _deep_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {key: _deep_copy(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_deep_copy(item) for item in value]
    return value
