"""
The paper's results reproduced on the nonlinear pybullet robot, and LMI designs beyond it.

Pure computation, no printing and no files: ``reproduce()`` designs every gain, runs each on the
nonlinear robot (``ipc_sim.closed_loop``) with the 12 V supply, measures it with the metrics of
``ipc_control.analysis.metrics`` against the paper's specifications, bisects the largest initial
tilt it recovers from, checks each design's own promise, and sweeps randomly perturbed plants
(``ipc_control.design.robustness``). ``Reproduction.summary()`` is the plain, JSON-ready record
that ``ipc_control.study.report`` writes. Everything is deterministic (fixed seeds).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import functools
import math
from typing import Any, Callable, Iterable, Mapping

from ipc_control.analysis import metrics
from ipc_control.design.gain_check import check_gain
from ipc_control.design.lmi import (
    DesignOptions, DesignResult, LmiDesigner, lqr_gain, vertices_from_ranges)
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K, PAPER_Q, PAPER_R
from ipc_control.design.robustness import DEFAULT_SPREAD, robustness_sweep
from ipc_control.study.beyond import beyond, spec_gain
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.physical import PhysicalParams
from ipc_sim.closed_loop import (
    ClosedLoopSimulator, FALLEN_ANGLE, LoopSettings, RECOVERED_THETA, RECOVERED_X, Trajectory)
from ipc_sim.plant.core import LIMIT_TOLERANCE
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT
import numpy as np

# A progress reporter with tqdm's signature: progress(iterable, desc=..., total=...).
Progress = Callable[..., Iterable]

# The paper's "stabilizes the pendulum in less than 2 seconds" (Section VI).
PAPER_CLAIM_S = 2.0
# A looser band than the 2 % of the settling-time metric, to show what the claim needs.
LOOSE_BAND_FRACTION = 0.05
# The decay promise x^T P x <= x0^T P x0 exp(-2 a t) is checked to this relative slack.
DECAY_CHECK_SLACK = 1.0e-3
# The observed decay rate of x^T P x is taken while it is above this fraction of its start
# (below, the simulator's round-off dominates).
DECAY_RATE_FLOOR = 1.0e-10
ROD_MASS_AND_MOTOR_GAIN = ('rod_mass', 'motor_alpha')


def _no_progress(iterable: Iterable, **_: Any) -> Iterable:
    return iterable


@dataclass(frozen=True)
class SweepBox:
    """A box of relative half-widths of uniform perturbations of the physical parameters."""

    name: str
    label: str
    description: str
    spread: Mapping[str, float]


DEFAULT_BOXES = (
    SweepBox('default', 'all ±20% (length ±10%)', 'masses and motor constants ±20%, rod '
             'length ±10% (the default box of ipc_control.design.robustness)',
             dict(DEFAULT_SPREAD)),
    SweepBox('wide', 'all ±50%', 'every parameter ±50%: cart mass, rod mass, rod length, '
             'motor gain alpha, back-EMF beta', {name: 0.5 for name in DEFAULT_SPREAD}),
    SweepBox('rod_mass_motor_gain', 'rod mass, motor gain ±90%', 'rod mass and motor gain '
             'alpha ±90% (the two parameters of the robust design, far beyond its ±20%)',
             {name: 0.9 for name in ROD_MASS_AND_MOTOR_GAIN}),
)


@dataclass(frozen=True)
class ReproductionSettings:
    """Every choice of the reproduction: initial states, design options, sweep, bisection."""

    tilt_rad: float = 0.1                  # tilt-recovery test, theta0 (design.md erratum 6)
    cart_step_m: float = 0.1               # cart set-point step from rest at 0
    bound_tilt_rad: float = 0.2            # x0 of the extended designs and of the |V| promise
    input_bounds_v: tuple[float, ...] = (6.0, 10.0)
    decay_rate: float = 2.0                # 1/s
    robust_ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: {
        name: (0.8, 1.2) for name in ROD_MASS_AND_MOTOR_GAIN})
    duration_s: float = 10.0               # every nonlinear run
    bisection_upper_rad: float = 1.4
    bisection_tolerance_rad: float = 1.0e-3
    sweep_samples: int = 2000
    sweep_seed: int = 0
    sweep_boxes: tuple[SweepBox, ...] = DEFAULT_BOXES
    loop: LoopSettings = LoopSettings()

    def tilt_state(self, tilt: float) -> np.ndarray:
        """Return the state at rest tilted by ``tilt`` rad."""
        return np.array([0.0, 0.0, tilt, 0.0])


@dataclass(frozen=True)
class Design:
    """One gain: where it came from and what it promises."""

    name: str
    label: str
    method: str
    promise: str
    promise_kind: str      # 'none', 'cost', 'input_bound', 'decay', 'polytope'
    K: np.ndarray
    result: DesignResult | None = None
    sdp: bool = False      # K from a constrained SDP: reproduces to the solver's accuracy


def _result(design: Design) -> DesignResult:
    """Return the LMI result of a design that has one (every design promising a bound)."""
    if design.result is None:
        raise IpcLmiError(f'design {design.name!r} has no LMI result')
    return design.result


def input_bound(design: Design) -> float:
    """Return the |V| bound (V) an input-bound design was made with."""
    v_max = _result(design).options.v_max
    if v_max is None:  # an input-bound design is made with its bound
        raise IpcLmiError(f'design {design.name!r} promises an input bound but has none')
    return v_max


@dataclass(frozen=True)
class Evaluation:
    """One design on the nonlinear robot: runs, metrics, largest tilt, promise check."""

    tilt: Trajectory
    bound_tilt: Trajectory
    cart: Trajectory
    tilt_metrics: metrics.TiltRecovery
    cart_metrics: metrics.CartStep
    max_tilt_rad: float
    at_max_tilt: Trajectory
    beyond_max_tilt: Trajectory | None
    corners_recovered: dict[str, bool]
    promise_check: dict[str, Any]


@dataclass(frozen=True)
class Reproduction:
    """Everything the report shows; ``summary()`` is its JSON-ready form."""

    settings: ReproductionSettings
    params: PhysicalParams
    designs: dict[str, Design]
    evaluations: dict[str, Evaluation]
    sweeps: dict[str, dict[str, Any]]
    beyond: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """Return the plain (JSON-ready) record of every number the report shows."""
        return plain({
            'settings': _settings_summary(self.settings, self.params),
            'paper_vs_lqr': _agreement(self.designs, self.evaluations),
            'designs': {name: _design_summary(d) for name, d in self.designs.items()},
            'evaluation': {name: _evaluation_summary(e, self.settings)
                           for name, e in self.evaluations.items()},
            'robustness': self.sweeps,
            'two_second_claim': two_second_claim(self.evaluations['paper'].tilt,
                                                 self.settings.tilt_rad),
            'beyond': self.beyond,
        })


def plain(value: Any) -> Any:
    """Return ``value`` with numpy scalars and arrays turned into Python numbers and lists."""
    if isinstance(value, Mapping):
        return {str(key): plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(item) for item in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


# -- designs ----------------------------------------------------------------------------------
def design_all(params: PhysicalParams, settings: ReproductionSettings) -> dict[str, Design]:
    """Return the paper's gain, its LMI (eq. 19) and LQR, and the extended LMI designs."""
    q, r = np.diag(PAPER_Q), float(PAPER_R[0, 0])
    paper_x0 = settings.tilt_state(settings.tilt_rad)
    x0 = settings.tilt_state(settings.bound_tilt_rad)
    lmi = LmiDesigner(PAPER_A, PAPER_B).solve(q, r, paper_x0)
    designs = [
        Design('paper', 'paper K', 'printed in the paper (Section IV)',
               'none stated beyond "the required specifications"', 'none', PAPER_K.copy()),
        Design('lmi', 'LMI eq. 19', 'minimise gamma s.t. corrected (17), (18); '
               f'x0 = {settings.tilt_rad:g} rad tilt',
               'J <= gamma = x0^T P x0 (continuous linear loop)', 'cost', lmi.K, lmi),
        Design('lqr', 'LQR (SciPy)', 'scipy.linalg.solve_continuous_are, K = -R^-1 B^T P',
               'minimum J from every x0 (continuous linear loop)', 'none',
               lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)),
    ]
    for bound in settings.input_bounds_v:
        result = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(v_max=bound)).solve(q, r, x0)
        designs.append(Design(
            f'vmax_{bound:g}', f'LMI |V|<={bound:g} V',
            f'eq. 19 + input-bound LMI, v_max = {bound:g} V, x0 = '
            f'{settings.bound_tilt_rad:g} rad tilt',
            f'|V| <= {bound:g} V from every start in the ellipsoid through x0 (linear loop)',
            'input_bound', result.K, result, sdp=True))
    decay = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(decay_rate=settings.decay_rate))
    result = decay.solve(q, r, x0)
    designs.append(Design(
        f'decay_{settings.decay_rate:g}', f'LMI decay {settings.decay_rate:g}/s',
        f'eq. 19 + decay-rate LMI, rate {settings.decay_rate:g} 1/s, x0 = '
        f'{settings.bound_tilt_rad:g} rad tilt',
        f'every pole Re < -{settings.decay_rate:g} 1/s; x^T P x decays at least like '
        f'exp(-{2.0 * settings.decay_rate:g} t) (linear loop)', 'decay', result.K, result,
        sdp=True))
    vertices = vertices_from_ranges(params, settings.robust_ranges)
    result = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(vertices=tuple(vertices))).solve(
        q, r, x0)
    designs.append(Design(
        'robust', f'LMI robust {_ranges_label(settings.robust_ranges)}',
        f'eq. 19 at the nominal plant and the {len(vertices)} corners of '
        f'{_ranges_text(settings.robust_ranges)}, one certificate; x0 = '
        f'{settings.bound_tilt_rad:g} rad tilt',
        'one Lyapunov function for the nominal plant and every corner (linear loop)',
        'polytope', result.K, result, sdp=True))
    gain, outcome = spec_gain(params)
    designs.append(Design(
        'spec', 'spec design (12 V)', 'LMI regional pole placement with |V| <= 12 V on the test '
        f'states, grid search verified on the robot ({outcome["region"]}; '
        '`design --config config/design_spec.yaml`)',
        "every line of the paper's specification on the nonlinear robot (200 Hz, one sample "
        'of delay, 12 V)' + ('' if outcome['met'] else ': NOT met'), 'none', gain, sdp=True))
    return {design.name: design for design in designs}


def _ranges_label(ranges: Mapping[str, tuple[float, float]]) -> str:
    """Return e.g. '±20%' for symmetric equal ranges, else 'polytope'."""
    widths = {round(100.0 * (high - 1.0), 9) for _, high in ranges.values()}
    symmetric = all(math.isclose(low + high, 2.0) for low, high in ranges.values())
    return f'±{widths.pop():g}%' if symmetric and len(widths) == 1 else 'polytope'


def _ranges_text(ranges: Mapping[str, tuple[float, float]]) -> str:
    return ' x '.join(f'{name} x[{low:g}, {high:g}]' for name, (low, high) in ranges.items())


def _corner_params(params: PhysicalParams,
                   ranges: Mapping[str, tuple[float, float]]) -> dict[str, PhysicalParams]:
    """Return the physical parameters at each corner of the robust design's box."""
    corners: dict[str, dict[str, float]] = {'': {}}
    for name, bounds in ranges.items():
        corners = {f'{key} {name} x{factor:g}'.strip(): {**value, name: factor}
                   for key, value in corners.items() for factor in bounds}
    return {key: params.scaled(**factors) for key, factors in corners.items()}


# -- the nonlinear runs -------------------------------------------------------------------------
def _tilt_metrics(run: Trajectory) -> metrics.TiltRecovery:
    return metrics.tilt_recovery(run.t, run.states[:, 0], run.states[:, 2], 0.0)


def quadratic_cost(run: Trajectory, q: np.ndarray, r: float) -> float:
    """Return J = integral(x^T Q x + r V^2) dt: trapezoid on x, held V (metrics' energy)."""
    state_cost = np.trapezoid(np.einsum('ij,jk,ik->i', run.states, q, run.states), run.t)
    energy = metrics.control_effort(run.t, run.voltage, float(run.t[-1])).control_energy_v2s
    if energy is None:  # only for a run without commands, and run.t[-1] has failed then
        raise IpcLmiError('a run without commands has no control energy')
    return float(state_cost + r * energy)


def decay_ratio(run: Trajectory, certificate: np.ndarray, rate: float) -> float:
    """Return max over t of x^T P x / (x0^T P x0 exp(-2 rate t)); <= 1 keeps the promise."""
    lyapunov = np.einsum('ij,jk,ik->i', run.states, certificate, run.states)
    return float(np.max(lyapunov / (lyapunov[0] * np.exp(-2.0 * rate * run.t))))


def observed_decay_rate(run: Trajectory, certificate: np.ndarray) -> float:
    """Return min over t > 0 of -ln(V(t) / V(0)) / (2 t), V = x^T P x: the slowest rate."""
    lyapunov = np.einsum('ij,jk,ik->i', run.states, certificate, run.states)
    used = (run.t > 0.0) & (lyapunov > DECAY_RATE_FLOOR * lyapunov[0])
    return float(np.min(-np.log(lyapunov[used] / lyapunov[0]) / (2.0 * run.t[used])))


def outcome(run: Trajectory, x_ref: float = 0.0) -> str:
    """Say how a run ended: recovered, hit the rail's end stop, fell over, or not settled."""
    if run.recovered(x_ref):
        return 'recovered'
    final = run.states[-1]
    if run.faulted:
        return "controller's safety limit latched 0 V (|theta| or |x| beyond its limit)"
    if run.fell and abs(final[0]) >= DEFAULT_TRAVEL_LIMIT - LIMIT_TOLERANCE:
        return f'cart hit the end of the rail (±{DEFAULT_TRAVEL_LIMIT:g} m)'
    if run.fell and abs(final[2]) > FALLEN_ANGLE:
        return 'pendulum fell over'
    return 'not settled at the end of the run'


def _promise_check(design: Design, tilt: Trajectory, bound_tilt: Trajectory,
                   corners: Mapping[str, bool], settings: ReproductionSettings
                   ) -> dict[str, Any]:
    """Check, on the nonlinear runs, what the design promises for the linear loop."""
    kind = design.promise_kind
    if kind == 'cost':
        ratio = quadratic_cost(tilt, PAPER_Q, float(PAPER_R[0, 0])) / _result(design).gamma
        return {'check': f'J on the nonlinear run from {settings.tilt_rad:g} rad / gamma',
                'value': ratio, 'kept': bool(ratio <= 1.0)}
    if kind == 'input_bound':
        peak = float(np.max(np.abs(bound_tilt.voltage)))
        v_max = input_bound(design)
        return {'check': f'peak |V| (V) from the {settings.bound_tilt_rad:g} rad tilt, '
                f'bound {v_max:g} V', 'value': peak,
                'kept': bool(peak <= v_max)}
    if kind == 'decay':
        result = _result(design)
        ratio = decay_ratio(tilt, result.P, result.options.decay_rate)
        return {'check': f'slowest decay rate of x^T P x from {settings.tilt_rad:g} rad (1/s), '
                f'promised >= {result.options.decay_rate:g}',
                'value': observed_decay_rate(tilt, result.P), 'worst_ratio': ratio,
                'kept': bool(ratio <= 1.0 + DECAY_CHECK_SLACK)}
    if kind == 'polytope':
        return {'check': f'recovers from {settings.bound_tilt_rad:g} rad on the nonlinear robot '
                f'at all {len(corners)} corner plants', 'value': sum(corners.values()),
                'kept': all(corners.values())}
    return {'check': 'no promise to check', 'value': None, 'kept': None}


def evaluate(design: Design, simulator: ClosedLoopSimulator,
             corner_simulators: Mapping[str, ClosedLoopSimulator],
             settings: ReproductionSettings) -> Evaluation:
    """Run one design on the nonlinear robot and measure it."""
    duration = settings.duration_s
    tilt = simulator.run(design.K, settings.tilt_state(settings.tilt_rad), duration)
    bound_tilt = simulator.run(design.K, settings.tilt_state(settings.bound_tilt_rad), duration)
    cart = simulator.run(design.K, np.zeros(4), duration, x_ref=settings.cart_step_m)
    corners = {name: corner.run(design.K, settings.tilt_state(settings.bound_tilt_rad),
                                duration).recovered()
               for name, corner in corner_simulators.items()}
    max_tilt = simulator.largest_recoverable_tilt(
        design.K, duration, settings.bisection_upper_rad, settings.bisection_tolerance_rad)
    beyond = max_tilt + settings.bisection_tolerance_rad
    return Evaluation(
        tilt=tilt, bound_tilt=bound_tilt, cart=cart, tilt_metrics=_tilt_metrics(tilt),
        cart_metrics=metrics.cart_step(cart.t, cart.states[:, 0], cart.states[:, 2],
                                       settings.cart_step_m),
        max_tilt_rad=max_tilt,
        at_max_tilt=simulator.run(design.K, settings.tilt_state(max_tilt), duration),
        beyond_max_tilt=(simulator.run(design.K, settings.tilt_state(beyond), duration)
                         if beyond <= settings.bisection_upper_rad else None),
        corners_recovered=corners,
        promise_check=_promise_check(design, tilt, bound_tilt, corners, settings))


def two_second_claim(run: Trajectory, theta0: float) -> dict[str, Any]:
    """
    Check "stabilizes the pendulum in less than 2 seconds" under explicit definitions.

    Main definition: theta's settling time (theta within max(2 % |theta0|, 1 mrad) of upright
    until the end, ``metrics.tilt_recovery``). Shown beside it: a 5 % band, and the whole
    state settled (theta and the cart's return within 1 mm).
    """
    base = _tilt_metrics(run)
    loose_band = max(LOOSE_BAND_FRACTION * abs(theta0), metrics.THETA_BAND_FLOOR_RAD)
    loose, _ = metrics.settling_time(run.t, run.states[:, 2], 0.0, loose_band,
                                     metrics.SETTLE_CONFIRM_S)
    whole = (None if base.settling_time_s is None or base.cart_settling_time_s is None
             else max(base.settling_time_s, base.cart_settling_time_s))
    definitions = [
        ('theta_2pct', 'theta within max(2% |theta0|, 1 mrad) of 0 until the end '
         '(the settling-time metric)', base.settling_time_s),
        ('theta_5pct', 'theta within max(5% |theta0|, 1 mrad) of 0 until the end', loose),
        ('whole_state', 'theta as in theta_2pct and the cart back within 1 mm of x_ref',
         whole),
    ]
    return {
        'claim_s': PAPER_CLAIM_S, 'theta0_rad': float(theta0), 'gain': 'paper',
        'main_definition': 'theta_2pct',
        'definitions': [{'name': name, 'definition': text, 'time_s': time,
                         'holds': time is not None and time < PAPER_CLAIM_S}
                        for name, text, time in definitions],
    }


# -- the whole reproduction ---------------------------------------------------------------------
def sweep(designs: Mapping[str, Design], params: PhysicalParams,
          settings: ReproductionSettings, progress: Progress = _no_progress
          ) -> dict[str, dict[str, Any]]:
    """Return the stabilised shares of every gain in every perturbation box."""
    gains = {name: design.K for name, design in designs.items()}
    results = {}
    for box in settings.sweep_boxes:
        result = robustness_sweep(
            gains, params, settings.sweep_samples, box.spread, settings.loop.control_rate_hz,
            settings.sweep_seed, functools.partial(
                progress, desc=f'robustness sweep ({box.name})', total=settings.sweep_samples))
        results[box.name] = {
            'label': box.label, 'description': box.description, 'spread': dict(result.spread),
            'n_samples': result.n_samples, 'seed': result.seed,
            'stabilised': dict(result.stabilised),
            'share': {name: result.share(name) for name in gains}}
    return results


def reproduce(params: PhysicalParams, settings: ReproductionSettings = ReproductionSettings(),
              progress: Progress = _no_progress) -> Reproduction:
    """Design every gain, evaluate each on the nonlinear robot and sweep perturbed plants."""
    designs = design_all(params, settings)
    simulator = ClosedLoopSimulator(params, settings.loop)
    corners = {name: ClosedLoopSimulator(corner, settings.loop)
               for name, corner in _corner_params(params, settings.robust_ranges).items()}
    try:
        evaluations = {
            name: evaluate(designs[name], simulator, corners, settings)
            for name in progress(designs, desc='nonlinear runs and bisection',
                                 total=len(designs))}
    finally:
        simulator.close()
        for corner in corners.values():
            corner.close()
    continuous = {name: {'loop': d.result.certificate.loop,
                         'what': 'every design LMI holds with the returned P and K'}
                  for name, d in designs.items()
                  if d.result is not None and d.result.certificate is not None}
    extra = beyond({name: d.K for name, d in designs.items()}, continuous, params,
                   settings.loop, settings.duration_s, settings.bisection_upper_rad,
                   settings.bisection_tolerance_rad, progress)
    return Reproduction(settings, params, designs, evaluations,
                        sweep(designs, params, settings, progress), extra)


# -- JSON-ready summaries -----------------------------------------------------------------------
def _poles(eigenvalues: np.ndarray) -> list[list[float]]:
    ordered = sorted(eigenvalues, key=lambda v: (round(v.real, 9), -v.imag))
    return [[float(v.real), float(v.imag)] for v in ordered]


def relative_difference(gain: np.ndarray, reference: np.ndarray) -> float:
    """Return max_i |K_i - Kref_i| / |Kref_i|."""
    return float(np.max(np.abs(gain - reference) / np.abs(reference)))


def _agreement(designs: Mapping[str, Design],
               evaluations: Mapping[str, Evaluation]) -> dict[str, Any]:
    paper, lmi, lqr = (designs[name].K for name in ('paper', 'lmi', 'lqr'))
    trajectories = [evaluations[name].tilt.states for name in ('paper', 'lmi', 'lqr')]
    return {
        'K': {name: designs[name].K.tolist() for name in ('paper', 'lmi', 'lqr')},
        'max_relative_difference': {
            'lmi_vs_lqr': relative_difference(lmi, lqr),
            'paper_vs_lqr': relative_difference(paper, lqr),
            'paper_vs_lmi': relative_difference(paper, lmi)},
        'max_theta_difference_rad': float(max(
            np.max(np.abs(other[:, 2] - trajectories[2][:, 2])) for other in trajectories[:2])),
        'gamma': _result(designs['lmi']).gamma,
        'x0': _result(designs['lmi']).x0.tolist(),
        'poles': _poles(_result(designs['lmi']).eigenvalues),
    }


def _design_summary(design: Design) -> dict[str, Any]:
    check = check_gain(design.K, PAPER_A, PAPER_B)
    summary = {'label': design.label, 'method': design.method, 'promise': design.promise,
               'K': design.K.tolist(), 'poles': _poles(check.continuous_eigenvalues),
               'sampled_spectral_radius': check.sampled_spectral_radius,
               'gamma': None, 'x0': None, 'sdp': design.sdp}
    if design.result is not None:
        result = design.result
        summary.update({'gamma': result.gamma, 'x0': result.x0.tolist(),
                        'decay_rate': result.options.decay_rate, 'v_max': result.options.v_max,
                        'vertices': len(result.options.vertices)})
    summary['slowest_pole_real'] = max(pole[0] for pole in summary['poles'])
    return summary


def _effort(run: Trajectory, x_ref: float = 0.0) -> dict[str, Any]:
    effort = metrics.control_effort(run.t, run.voltage, float(run.t[-1]))
    return {**asdict(effort), 'fell': run.fell, 'recovered': run.recovered(x_ref)}


def _evaluation_summary(evaluation: Evaluation, settings: ReproductionSettings
                        ) -> dict[str, Any]:
    return {
        'tilt_recovery': evaluation.tilt_metrics.to_dict(),
        'tilt_recovery_effort': _effort(evaluation.tilt),
        'tilt_recovery_spec': [asdict(row) for row in
                               metrics.specification_table(evaluation.tilt_metrics)],
        'cart_step': evaluation.cart_metrics.to_dict(),
        'cart_step_effort': _effort(evaluation.cart, settings.cart_step_m),
        'cart_step_spec': [asdict(row) for row in
                           metrics.specification_table(evaluation.cart_metrics)],
        'bound_tilt_effort': _effort(evaluation.bound_tilt),
        'max_recoverable_tilt_rad': evaluation.max_tilt_rad,
        'max_recoverable_tilt_deg': math.degrees(evaluation.max_tilt_rad),
        'at_max_tilt': {
            'outcome': outcome(evaluation.at_max_tilt),
            'peak_abs_x_m': float(np.max(np.abs(evaluation.at_max_tilt.states[:, 0])))},
        'beyond_max_tilt': None if evaluation.beyond_max_tilt is None else {
            'tilt_rad': evaluation.max_tilt_rad + settings.bisection_tolerance_rad,
            'outcome': outcome(evaluation.beyond_max_tilt)},
        'corners_recovered': dict(evaluation.corners_recovered),
        'promise_check': evaluation.promise_check,
    }


def _settings_summary(settings: ReproductionSettings, params: PhysicalParams
                      ) -> dict[str, Any]:
    loop = settings.loop
    return {
        'physical_params': {name: getattr(params, name) for name in (
            'cart_mass', 'rod_mass', 'rod_half_length', 'motor_alpha', 'motor_beta',
            'gravity')},
        'design_plant': "the paper's numeric A, B (Section IV)",
        'Q_diagonal': np.diag(PAPER_Q).tolist(), 'R': float(PAPER_R[0, 0]),
        'tilt_rad': settings.tilt_rad, 'cart_step_m': settings.cart_step_m,
        'bound_tilt_rad': settings.bound_tilt_rad,
        'input_bounds_v': list(settings.input_bounds_v), 'decay_rate': settings.decay_rate,
        'robust_ranges': {name: list(bounds) for name, bounds in settings.robust_ranges.items()},
        'duration_s': settings.duration_s, 'rail_travel_limit_m': DEFAULT_TRAVEL_LIMIT,
        'bisection': {'upper_rad': settings.bisection_upper_rad,
                      'tolerance_rad': settings.bisection_tolerance_rad,
                      'recovered': f'not fallen, |theta| < {math.degrees(RECOVERED_THETA):g} deg '
                      f'and |x - x_ref| < {100.0 * RECOVERED_X:g} cm at the end of the run'},
        'loop': {'control_rate_hz': loop.control_rate_hz,
                 'physics_rate_hz': loop.physics_rate_hz,
                 'supply_voltage': loop.supply_voltage, 'v_max': loop.v_max,
                 'theta_limit_rad': loop.theta_limit, 'x_limit_m': loop.x_limit},
        'sweep_samples': settings.sweep_samples, 'sweep_seed': settings.sweep_seed,
    }
