"""
LMI state-feedback design of the paper (eqs. 15-19, corrected), on cvxpy + Clarabel.

Minimise gamma subject to the corrected (17) and (18); ``K = W S^-1`` with ``u = K x``. The
problem is built once per plant and options (``LmiDesigner``) and re-solved with new ``Q``,
``R`` and ``x0`` through cvxpy Parameters (DPP). Options beyond the paper: a decay rate, an
input bound on the ellipsoid through ``x0``, and a polytope of plants. Every gain is checked
against the designer's ``GainPolicy`` (the controller's: finite, bounded, ``A + B K`` Hurwitz
with margin at every plant, the loop sampled at the control rate with one sample of delay
stable with margin) and for each option's promise before it is returned; anything else raises
one of the project's errors. See ``docs/maths.md`` for the formulation.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import itertools
import math
import time
from typing import Mapping
import warnings

import cvxpy as cp
from ipc_control.design.certificate import (
    CertificateCheck, continuous_residuals, kleinman_polish, relative_distance,
    RESIDUAL_TOLERANCE, SOLVER_ACCURACY_WARNING)
from ipc_control.design.gain_check import (
    check_gain, DEFAULT_GAIN_POLICY, GainCheck, GainPolicy)
from ipc_control.design.lmi_inputs import (
    check_plausible_params, check_stabilisable, check_weighted_on_axis, cost_matrices,
    initial_state, plant_matrices)
from ipc_control.design.lmi_problem import (
    build_lmi_problem, LmiProblem, SOLVER, SOLVER_TOLERANCES, TOLERANCE_SETTINGS)
from ipc_control.design.model import linearise
from ipc_lmi.errors import (
    DesignInfeasibleError, DesignInputError, GainRejectedError, SolverFailureError)
from ipc_lmi.physical import PhysicalParams
import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_continuous_are

DEFAULT_RATE_HZ = 200.0
# Strict promises from non-strict LMIs: design for a slightly faster decay and a slightly
# smaller input bound than asked for, then check the asked-for values on the result.
DECAY_MARGIN_RELATIVE = 1.0e-3
DECAY_MARGIN_ABSOLUTE = 1.0e-4
INPUT_BOUND_MARGIN_RELATIVE = 1.0e-4
# The certificate must satisfy gamma >= x0^T P x0 to this relative accuracy.
CERTIFICATE_TOLERANCE = 1.0e-6
# The polished plain answer must agree with SciPy's CARE this closely (both are accurate to
# round-off of the Riccati solution, about 1e-12 relative here).
CARE_AGREEMENT = 1.0e-8
# Floor on the eigenvalues of the Riccati solution used for the change of coordinates.
COORDINATE_EIGEN_FLOOR = 1.0e-9
INFEASIBLE_STATUSES = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)


@dataclass(frozen=True)
class DesignOptions:
    """Constraints beyond the paper's design; the defaults give the paper's problem."""

    decay_rate: float = 0.0
    v_max: float | None = None
    vertices: tuple[tuple[np.ndarray, np.ndarray], ...] = ()


@dataclass(frozen=True)
class DesignResult:
    """A checked gain with its certificate and the evidence that it is safe to use."""

    K: np.ndarray
    P: np.ndarray
    gamma: float
    eigenvalues: np.ndarray
    sampled_spectral_radius: float
    status: str
    solver: str
    solve_time_s: float
    Q: np.ndarray
    R: np.ndarray
    x0: np.ndarray
    options: DesignOptions
    certificate: CertificateCheck | None = None


CONTINUOUS_LOOP = 'continuous linear loop (no sampling, no delay)'


def _checked_options(options: DesignOptions, n: int) -> DesignOptions:
    """Validate the options and return them with the vertices as float arrays."""
    if not isinstance(options, DesignOptions):
        raise DesignInputError(f'options must be DesignOptions, got {type(options).__name__}')
    decay = options.decay_rate
    if isinstance(decay, bool) or not isinstance(decay, (int, float)) or not (
            math.isfinite(decay) and decay >= 0.0):
        raise DesignInputError(f'decay_rate must be a finite number >= 0, got {decay!r}')
    v_max = options.v_max
    if v_max is not None and (isinstance(v_max, bool) or not isinstance(v_max, (int, float))
                              or not (math.isfinite(v_max) and v_max > 0.0)):
        raise DesignInputError(f'v_max must be a finite number > 0 (or None), got {v_max!r}')
    try:
        pairs = list(options.vertices)
    except TypeError as err:
        raise DesignInputError('vertices must be a sequence of (A_i, B_i) pairs') from err
    vertices = []
    for index, pair in enumerate(pairs):
        try:
            a_i, b_i = pair
        except (TypeError, ValueError) as err:
            raise DesignInputError(f'vertex {index} must be a pair (A_i, B_i)') from err
        a_i, b_i = plant_matrices(a_i, b_i, f'vertex {index}')
        if a_i.shape[0] != n:
            raise DesignInputError(
                f'vertex {index}: A has {a_i.shape[0]} states, the nominal plant has {n}')
        vertices.append((a_i, b_i))
    return DesignOptions(float(decay), None if v_max is None else float(v_max), tuple(vertices))


def _checked_rate(rate_hz: float) -> float:
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not (
            math.isfinite(rate_hz) and rate_hz > 0.0):
        raise DesignInputError(f'rate_hz must be a finite number > 0, got {rate_hz!r}')
    return float(rate_hz)


def _psd_root(matrix: np.ndarray) -> np.ndarray:
    """Return the symmetric square root of a PSD matrix (tiny negative eigenvalues clipped)."""
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T


def _riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    try:
        p = solve_continuous_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise SolverFailureError(f'the Riccati equation has no stabilising solution: {err}') \
            from err
    if not np.all(np.isfinite(p)):
        raise SolverFailureError('the Riccati solution is not finite')
    return (p + p.T) / 2.0


def _coordinates(a: np.ndarray, b: np.ndarray, q: np.ndarray,
                 r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """
    Return (T, T^-1, P_lqr) of the state coordinates ``x = T z`` the solver works in.

    T = P_lqr^(-1/2) makes the nominal LQR certificate the identity, so the solver sees a
    well-scaled problem. Every LMI is invariant under this congruence: the optimum in x
    coordinates is the same; only the numerics change. Falls back to T = I (and no P_lqr).
    """
    n = a.shape[0]
    try:
        p = _riccati(a, b, q, r)
    except SolverFailureError:
        return np.eye(n), np.eye(n), None
    values, vectors = np.linalg.eigh(p)
    if values[-1] <= 0.0:
        return np.eye(n), np.eye(n), None
    values = np.maximum(values, COORDINATE_EIGEN_FLOOR * values[-1])
    return ((vectors / np.sqrt(values)) @ vectors.T, (vectors * np.sqrt(values)) @ vectors.T,
            p)


class LmiDesigner:
    """
    Build the cvxpy problem ONCE for (A, B, options); re-solve it with cp.Parameter (DPP).

    The nominal plant ``(a, b)`` is always one of the constrained plants; polytope vertices
    in ``options.vertices`` add one LMI each with the shared certificate and gain. Not
    thread-safe: one solve at a time.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, options: DesignOptions = DesignOptions(),
                 rate_hz: float = DEFAULT_RATE_HZ,
                 policy: GainPolicy = DEFAULT_GAIN_POLICY) -> None:
        a, b = plant_matrices(a, b, 'nominal plant')
        self._n = a.shape[0]
        self._options = _checked_options(options, self._n)
        self._rate_hz = _checked_rate(rate_hz)
        self._policy = policy
        self._plants = ((a, b),) + self._options.vertices
        for index, (a_i, b_i) in enumerate(self._plants):
            check_stabilisable(a_i, b_i, self._plant_name(index))
        decay = self._options.decay_rate
        design_decay = (decay * (1.0 + DECAY_MARGIN_RELATIVE) + DECAY_MARGIN_ABSOLUTE
                        if decay > 0.0 else None)
        self._lmi: LmiProblem = build_lmi_problem(
            self._n, len(self._plants), design_decay, self._options.v_max is not None)
        self._compile()

    @property
    def problem(self) -> cp.Problem:
        """Return the cvxpy problem, built once; every solve re-uses it."""
        return self._lmi.problem

    @property
    def options(self) -> DesignOptions:
        """Return the checked design options, their vertices as float arrays."""
        return self._options

    @property
    def rate_hz(self) -> float:
        """Return the control rate (Hz) of the sampled-loop check."""
        return self._rate_hz

    @property
    def policy(self) -> GainPolicy:
        """Return the gain policy every returned gain meets (the controller's)."""
        return self._policy

    def _plant_name(self, index: int) -> str:
        return 'nominal plant' if index == 0 else f'vertex {index - 1}'

    def _compile(self) -> None:
        """Canonicalise once now (with placeholder values) so that every solve is fast."""
        eye = np.eye(self._n)
        self._set_parameters(eye, eye, eye, np.eye(1), eye[:, 0])
        self._lmi.problem.get_problem_data(SOLVER, enforce_dpp=True)

    def _set_parameters(self, to_z: np.ndarray, from_z: np.ndarray, q: np.ndarray,
                        r: np.ndarray, x0: np.ndarray) -> float:
        """Write the data in z coordinates, x0 scaled to unit length; return that scale."""
        lmi = self._lmi
        for (a_i, b_i), a_param, b_param in zip(self._plants, lmi.plant_a, lmi.plant_b):
            a_param.value = from_z @ a_i @ to_z
            b_param.value = from_z @ b_i
        lmi.q_root.value = _psd_root(to_z.T @ q @ to_z)
        lmi.r_root.value = np.sqrt(r)
        x0_z = from_z @ x0
        scale = float(np.linalg.norm(x0_z))
        lmi.x0.value = (x0_z / scale).reshape(-1, 1)
        v_max = self._options.v_max
        if lmi.input_bound_squared is not None:
            if v_max is None:  # the problem has an input bound only when v_max is given
                raise DesignInputError('an input-bound problem without v_max')
            bound = v_max * (1.0 - INPUT_BOUND_MARGIN_RELATIVE) / scale
            lmi.input_bound_squared.value = np.array([[bound ** 2]])
        return scale

    def _infeasible_reason(self) -> str:
        parts = ['the performance bound (17)']
        if self._options.decay_rate > 0.0:
            parts.append(f'decay rate {self._options.decay_rate:g} 1/s')
        if self._options.v_max is not None:
            parts.append(f'|V| <= {self._options.v_max:g} V on the ellipsoid through x0')
        if len(self._plants) > 1:
            parts.append(f'one certificate for all {len(self._plants)} plants (nominal and '
                         'vertices)')
        return ('no gain satisfies ' + ', '.join(parts) +
                '; relax an option (smaller decay rate, larger v_max, smaller x0 or ranges)')

    def _run_solver(self) -> None:
        """Solve at the tightest tolerance first, then looser ones; accept only optimal."""
        problem = self._lmi.problem
        solver_error: cp.SolverError | None = None
        for tolerance in SOLVER_TOLERANCES:
            settings = {name: tolerance for name in TOLERANCE_SETTINGS}
            try:
                with warnings.catch_warnings():
                    # An inaccurate solution is reported through the status, checked below.
                    warnings.filterwarnings('ignore', message='Solution may be inaccurate')
                    problem.solve(solver=SOLVER, enforce_dpp=True, **settings)
            except cp.SolverError as err:
                solver_error = err
                continue
            solver_error = None
            if problem.status == cp.OPTIMAL:
                return
            if problem.status in INFEASIBLE_STATUSES:
                raise DesignInfeasibleError(
                    f'{self._infeasible_reason()} (solver status {problem.status})')
        if solver_error is not None and self._is_constrained():
            # Clarabel may stop with a numerical error on an infeasible constrained problem
            # instead of certifying infeasibility (design notes, section 5).
            raise DesignInfeasibleError(
                f'{self._infeasible_reason()}; the solver stopped without a solution '
                f'({solver_error}): the constraints probably cannot all hold (or the problem '
                'is numerically too hard)') from solver_error
        if solver_error is not None:
            raise SolverFailureError(
                f'the solver stopped without a solution: {solver_error}') from solver_error
        raise SolverFailureError(
            f'solver status is {problem.status!r}, not optimal, even at tolerance '
            f'{SOLVER_TOLERANCES[-1]:g}; the gain is not trusted')

    def _is_constrained(self) -> bool:
        return (self._options.decay_rate > 0.0 or self._options.v_max is not None
                or len(self._plants) > 1)

    def solve(self, q: npt.ArrayLike, r: np.ndarray | float, x0: npt.ArrayLike) -> DesignResult:
        """Solve for Q (diagonal (n,) or (n, n) PSD), R (> 0) and x0; return a checked gain."""
        start = time.perf_counter()
        q, r = cost_matrices(q, r, self._n)
        x0 = initial_state(x0, self._n)
        a, b = self._plants[0]
        check_weighted_on_axis(a, q)
        to_z, from_z, p_lqr = _coordinates(
            a + self._options.decay_rate * np.eye(self._n), b, q, r)
        scale = self._set_parameters(to_z, from_z, q, r, x0)
        self._run_solver()
        gain, certificate, gamma = self._solution(from_z, scale)
        gain, certificate, gamma, evidence = self._verified(
            gain, certificate, gamma, q, r, x0, p_lqr)
        checks = self._checked(gain, certificate, gamma, x0)
        return DesignResult(
            K=gain, P=certificate, gamma=gamma, eigenvalues=checks.continuous_eigenvalues,
            sampled_spectral_radius=checks.sampled_spectral_radius, status=cp.OPTIMAL,
            solver=SOLVER, solve_time_s=time.perf_counter() - start, Q=q, R=r, x0=x0,
            options=self._options, certificate=evidence)

    def _verified(self, gain: np.ndarray, certificate: np.ndarray, gamma: float,
                  q: np.ndarray, r: np.ndarray, x0: np.ndarray, p_lqr: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, float, CertificateCheck]:
        """
        Check the solver's certificate itself; polish the plain problem's answer.

        The plain problem's exact optimum is the Riccati solution (docs/maths.md section 3):
        its answer is refined by Newton's method from the solver's gain, and the polished
        gain must agree with SciPy's CARE. Every LMI is then evaluated with the returned
        P and K; one violated beyond RESIDUAL_TOLERANCE refuses the answer, naming it.
        """
        notes = []
        care_distance = solver_distance = None
        steps = 0
        if not self._is_constrained():
            a, b = self._plants[0]
            care_gain = (None if p_lqr is None
                         else -np.linalg.solve(r, b.T @ p_lqr).ravel())
            if care_gain is not None:
                solver_distance = relative_distance(gain, care_gain)
            gain, certificate, steps = kleinman_polish(a, b, q, r, gain)
            gamma = float(x0 @ certificate @ x0)
            notes.append('polished by Newton steps on the Riccati equation (the plain '
                         "problem's exact optimum)")
            if care_gain is not None:
                care_distance = relative_distance(gain, care_gain)
                if solver_distance is not None and solver_distance > SOLVER_ACCURACY_WARNING:
                    notes.append(f"the solver's own K was {solver_distance:.1e} (relative) "
                                 'from the optimum: inaccurate, replaced by the polished K')
                if care_distance > CARE_AGREEMENT:
                    raise SolverFailureError(
                        f'inaccurate answer: the polished K is {care_distance:.2e} (relative) '
                        f"from SciPy's CARE, more than {CARE_AGREEMENT:g}; the solver's K "
                        f'was {solver_distance:.2e} away')
        residuals = continuous_residuals(
            self._plants, q, r, x0, gain, certificate, gamma, self._options.decay_rate,
            self._options.v_max)
        evidence = CertificateCheck(residuals, CONTINUOUS_LOOP, care_distance, solver_distance,
                                    steps, tuple(notes))
        if not evidence.holds():
            name, value = evidence.worst()
            raise SolverFailureError(
                f'inaccurate answer: the LMI {name} does not hold with the returned P and K '
                f'(relative smallest eigenvalue {value:.2e} < -{RESIDUAL_TOLERANCE:g}); '
                'the solver reported optimal, the certificate says otherwise')
        return gain, certificate, gamma, evidence

    def _solution(self, from_z: np.ndarray,
                  scale: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Return (K, P, gamma) in x coordinates from the solver's variables."""
        s, w, gamma = self._lmi.s.value, self._lmi.w.value, self._lmi.gamma.value
        if s is None or w is None or gamma is None:
            raise SolverFailureError('the solver reported optimal but returned no solution')
        s = (s + s.T) / 2.0
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(w)) and np.isfinite(gamma)):
            raise SolverFailureError('the solver returned non-finite values')
        if float(np.min(np.linalg.eigvalsh(s))) <= 0.0 or gamma <= 0.0:
            raise SolverFailureError(
                'the solver returned a singular certificate (S not positive definite)')
        gain_z = np.linalg.solve(s, w.T).T
        certificate_z = gamma * np.linalg.inv(s)
        gain = (gain_z @ from_z).ravel()
        certificate = from_z.T @ certificate_z @ from_z
        gamma_x = float(gamma) * scale ** 2
        # Nothing leaves the designer unless gamma, P and K are finite numbers.
        if not (np.all(np.isfinite(gain)) and np.all(np.isfinite(certificate))
                and math.isfinite(gamma_x) and gamma_x > 0.0):
            raise SolverFailureError(
                f'the design is not finite (gamma {gamma_x:.4g}); nothing is returned')
        return gain, (certificate + certificate.T) / 2.0, gamma_x

    def _checked(self, gain: np.ndarray, certificate: np.ndarray, gamma: float,
                 x0: np.ndarray) -> GainCheck:
        """Check the gain at every plant and each option's promise; return the nominal check."""
        checks = []
        for index, (a_i, b_i) in enumerate(self._plants):
            try:
                check = check_gain(gain, a_i, b_i, self._rate_hz, self._policy)
            except GainRejectedError as err:
                raise GainRejectedError(f'{self._plant_name(index)}: {err}') from err
            checks.append(check)
            slowest = float(np.max(check.continuous_eigenvalues.real))
            if slowest >= -self._options.decay_rate and self._options.decay_rate > 0.0:
                raise SolverFailureError(
                    f'{self._plant_name(index)}: slowest pole {slowest:.4g} misses the decay '
                    f'rate {self._options.decay_rate:g} 1/s (numerical trouble)')
        bound = float(x0 @ certificate @ x0)
        if not math.isfinite(bound) or bound > gamma * (1.0 + CERTIFICATE_TOLERANCE):
            raise SolverFailureError(
                f'certificate inconsistent: x0^T P x0 = {bound:.6g} > gamma = {gamma:.6g}')
        if self._options.v_max is not None:
            peak = math.sqrt(gamma * float(gain @ np.linalg.solve(certificate, gain)))
            if peak > self._options.v_max:
                raise SolverFailureError(
                    f'input bound missed: peak |V| {peak:.4g} V > v_max '
                    f'{self._options.v_max:g} V on the ellipsoid (numerical trouble)')
        return checks[0]


def design_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray | float,
                x0: np.ndarray, options: DesignOptions = DesignOptions(),
                rate_hz: float = DEFAULT_RATE_HZ,
                policy: GainPolicy = DEFAULT_GAIN_POLICY) -> DesignResult:
    """Build a designer and solve once (a convenience for one-off designs)."""
    return LmiDesigner(a, b, options, rate_hz, policy).solve(q, r, x0)


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """Return the LQR gain from SciPy's CARE with the ``u = K x`` sign: K = -R^-1 B^T P."""
    a, b = plant_matrices(a, b)
    q, r = cost_matrices(q, r, a.shape[0])
    check_stabilisable(a, b)
    p = _riccati(a, b, q, r)
    return -np.linalg.solve(r, b.T @ p).ravel()


def vertices_from_ranges(params: PhysicalParams,
                         ranges: Mapping[str, tuple[float, float]]
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
    """
    Return linearise() at every corner of a box of multiplicative parameter factors.

    ``ranges`` maps PhysicalParams field names to (low, high) factors, e.g.
    ``{'rod_mass': (0.8, 1.2)}``; n ranges give 2^n vertices.
    """
    names = {item.name for item in fields(PhysicalParams)}
    corners = []
    for name, bounds in ranges.items():
        if name not in names:
            raise DesignInputError(
                f'unknown physical parameter {name!r}; expected one of {sorted(names)}')
        try:
            low, high = (float(value) for value in bounds)
        except (TypeError, ValueError) as err:
            raise DesignInputError(
                f'range of {name} must be two numbers (low, high), got {bounds!r}') from err
        if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high):
            raise DesignInputError(
                f'range of {name} must satisfy 0 < low <= high, got ({low:g}, {high:g})')
        corners.append([(name, low), (name, high)])
    vertices = []
    for corner in itertools.product(*corners):
        scaled = params.scaled(**dict(corner))
        # Checked before linearising: 1e300 kg or a 1e-300 m rod over- or underflows there.
        check_plausible_params(scaled, 'robust corner ' + ', '.join(
            f'{name} x{factor:g}' for name, factor in corner))
        vertices.append(linearise(scaled))
    return vertices
