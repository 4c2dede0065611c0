"""
The LMI design against known answers, and each option's promise checked on its result.

Known answers: the paper's K, SciPy's CARE, closed-form Riccati solutions of a scalar plant and
a double integrator. Options: poles left of -alpha; a simulated linear response that keeps
|K x| <= v_max; a gain that stabilises every vertex of a polytope the LQR gain does not.
"""
from __future__ import annotations

from pathlib import Path
import re

import cvxpy as cp
from ipc_control.design.certificate import continuous_residuals, RESIDUAL_TOLERANCE
from ipc_control.design.gain_check import sampled_loop_with_delay
from ipc_control.design.lmi import (
    design_gain, DesignOptions, LmiDesigner, lqr_gain, vertices_from_ranges)
from ipc_control.design.model import linearise, PAPER_A, PAPER_B, PAPER_K, PAPER_Q, PAPER_R
from ipc_lmi.errors import (
    DesignInfeasibleError, DesignInputError, GainRejectedError, SolverFailureError)
from ipc_lmi.physical import load_physical_params, PhysicalParams
import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

PHYSICAL_FILE = Path(__file__).resolve().parent.parent / 'config' / 'physical.yaml'
X0 = np.array([0.0, 0.0, 0.1, 0.0])
RATE_HZ = 200.0
# The issue: K within 1e-3 relative per entry of the paper (the paper's printed K is 2e-5 off
# the Riccati K: its own rounding and solver).
PAPER_TOLERANCE = 1e-3
# The bar, and within 1e-4 of SciPy's Riccati solution. The plain design is polished
# by Newton's method to that solution: K, P and gamma agree with CARE to round-off (~1e-13).
CARE_TOLERANCE = 1e-4
# Printed to 0.01 (0.855 to 1e-3) in the design notes: rounding <= 0.005, hence atol 0.01.
DESIGN_NOTES_POLES = np.array([-16.97 + 10.10j, -16.97 - 10.10j, -1.17 + 0.855j, -1.17 - 0.855j])
SIMULATION_STEP = 1e-3      # s, exact discretisation of the linear closed loop
SIMULATION_TIME = 8.0       # s, the slowest paper pole decays by e^-9 in this time


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    return float(np.max(np.abs(actual - expected) / np.abs(expected)))


def care(a: np.ndarray, b: np.ndarray, q: np.ndarray,
         r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (K, P) of the LQR problem directly from SciPy, u = K x."""
    p = solve_continuous_are(a, b, q, r)
    return -np.linalg.solve(r, b.T @ p).ravel(), p


def peak_input(a: np.ndarray, b: np.ndarray, gain: np.ndarray, x: np.ndarray) -> float:
    """Return max |K x(t)| of the continuous loop xdot = (A + B K) x from x."""
    step = expm((a + b @ gain.reshape(1, -1)) * SIMULATION_STEP)
    peak = 0.0
    for _ in range(int(SIMULATION_TIME / SIMULATION_STEP)):
        peak = max(peak, abs(float(gain @ x)))
        x = step @ x
    return peak


def peak_input_sampled(a: np.ndarray, b: np.ndarray, gain: np.ndarray, x: np.ndarray) -> float:
    """Return max |u_k| of the loop sampled at RATE_HZ with one sample of delay, u_-1 = 0."""
    loop = sampled_loop_with_delay(a, b, gain, RATE_HZ)
    state = np.append(x, 0.0)
    peak = 0.0
    for _ in range(int(SIMULATION_TIME * RATE_HZ)):
        peak = max(peak, abs(float(gain @ state[:-1])))
        state = loop @ state
    return peak


def ellipsoid_boundary_points(p: np.ndarray, level: float, count: int,
                              seed: int = 0) -> list[np.ndarray]:
    """Return points x with x^T P x = level, in random directions."""
    values, vectors = np.linalg.eigh(p)
    inverse_root = (vectors / np.sqrt(values)) @ vectors.T
    rng = np.random.default_rng(seed)
    points = []
    for _ in range(count):
        direction = rng.normal(size=p.shape[0])
        points.append(np.sqrt(level) * inverse_root @ (direction / np.linalg.norm(direction)))
    return points


@pytest.fixture(scope='module')
def paper_designer() -> LmiDesigner:
    return LmiDesigner(PAPER_A, PAPER_B)


@pytest.fixture(scope='module')
def params() -> PhysicalParams:
    return load_physical_params(PHYSICAL_FILE)


# --- the paper's design -------------------------------------------------------------------

def test_reproduces_the_paper_gain(paper_designer: LmiDesigner) -> None:
    result = paper_designer.solve(np.diag(PAPER_Q), 1.0, X0)
    assert result.K.shape == (4,)
    assert relative_error(result.K, PAPER_K) < PAPER_TOLERANCE
    assert result.status == 'optimal' and result.solver == 'CLARABEL'
    poles = np.sort_complex(result.eigenvalues)
    np.testing.assert_allclose(poles, np.sort_complex(DESIGN_NOTES_POLES), atol=0.01)
    assert 0.0 < result.sampled_spectral_radius < 1.0
    assert result.solve_time_s > 0.0


def test_agrees_with_scipy_care(paper_designer: LmiDesigner) -> None:
    result = paper_designer.solve(PAPER_Q, PAPER_R, X0)
    k_care, p_care = care(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    assert relative_error(result.K, k_care) < CARE_TOLERANCE
    assert np.linalg.norm(result.P - p_care) / np.linalg.norm(p_care) < CARE_TOLERANCE
    assert result.gamma == pytest.approx(X0 @ p_care @ X0, rel=CARE_TOLERANCE)
    # lqr_gain is SciPy's CARE itself: identical but for round-off (rtol 1e-7 of allclose).
    np.testing.assert_allclose(lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R), k_care)


def test_certificate_satisfies_the_corrected_riccati_inequality(
        paper_designer: LmiDesigner) -> None:
    """Eq. (15) with its missing P: (A+BK)^T P + P (A+BK) + Q + K^T R K <= 0, P > 0."""
    result = paper_designer.solve(PAPER_Q, PAPER_R, X0)
    gain = result.K.reshape(1, -1)
    closed = PAPER_A + PAPER_B @ gain
    lhs = closed.T @ result.P + result.P @ closed + PAPER_Q + gain.T @ PAPER_R @ gain
    # Polished to the Riccati solution: the residual is round-off (measured 4e-12 .. 4e-11
    # across BLAS kernels against the bound's 2e-3).
    assert np.max(np.linalg.eigvalsh(lhs)) <= 1e-6 * np.linalg.norm(PAPER_Q)
    assert np.min(np.linalg.eigvalsh(result.P)) > 0.0
    # The polished design sets gamma = x0^T P x0 from its P: equal to round-off (1e-16).
    assert result.gamma >= X0 @ result.P @ X0 * (1.0 - 1e-9)


def test_scalar_plant_closed_form() -> None:
    """Scalar xdot = a x + b u: p = r (a + sqrt(a^2 + b^2 q / r)) / b^2, k = -b p / r."""
    a, b, q, r, x0 = 1.0, 2.0, 3.0, 0.5, 0.4
    p = r * (a + np.sqrt(a ** 2 + b ** 2 * q / r)) / b ** 2
    result = design_gain([[a]], [[b]], [q], r, [x0])
    assert result.K[0] == pytest.approx(-b * p / r, rel=CARE_TOLERANCE)
    assert result.P[0, 0] == pytest.approx(p, rel=CARE_TOLERANCE)
    assert result.gamma == pytest.approx(p * x0 ** 2, rel=CARE_TOLERANCE)


def test_double_integrator_closed_form() -> None:
    """Q = I, R = 1: P = [[sqrt3, 1], [1, sqrt3]], K = -[1, sqrt3]."""
    root3 = np.sqrt(3.0)
    result = design_gain([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], np.eye(2), 1.0, [1.0, -0.5])
    np.testing.assert_allclose(result.K, [-1.0, -root3], rtol=CARE_TOLERANCE)
    np.testing.assert_allclose(result.P, [[root3, 1.0], [1.0, root3]], rtol=CARE_TOLERANCE)


@pytest.mark.parametrize('q', [
    np.array([100.0, 0.0, 2000.0, 0.0]),                       # PSD: velocities unweighted
    np.array([[200.0, 30.0, 0.0, 0.0], [30.0, 10.0, 0.0, 0.0],
              [0.0, 0.0, 2000.0, 50.0], [0.0, 0.0, 50.0, 5.0]]),  # full, coupled
])
def test_semidefinite_and_full_q_match_care(paper_designer: LmiDesigner, q: np.ndarray) -> None:
    q_matrix = np.diag(q) if q.ndim == 1 else q
    result = paper_designer.solve(q, 0.5, X0)
    assert relative_error(result.K, care(PAPER_A, PAPER_B, q_matrix, np.array([[0.5]]))[0]) \
        < CARE_TOLERANCE


# --- DPP: one problem, re-solved ----------------------------------------------------------

def test_problem_is_dpp_and_reused_across_solves() -> None:
    designer = LmiDesigner(PAPER_A, PAPER_B)
    problem = designer.problem
    assert problem.is_dpp()
    assert problem.parameters(), 'Q, R and x0 must enter as cp.Parameter'
    rng = np.random.default_rng(1)
    for _ in range(4):
        q = np.diag(PAPER_Q) * 10.0 ** rng.uniform(-1.0, 1.0, 4)
        r = 10.0 ** rng.uniform(-1.0, 1.0)
        x0 = X0 + rng.normal(scale=0.05, size=4)
        result = designer.solve(q, r, x0)
        assert designer.problem is problem
        assert relative_error(result.K, care(PAPER_A, PAPER_B, np.diag(q),
                                             np.array([[r]]))[0]) < CARE_TOLERANCE
        # Polished to the Riccati solution: gamma agrees with CARE's to round-off (~1e-14).
        assert result.gamma == pytest.approx(
            x0 @ care(PAPER_A, PAPER_B, np.diag(q), np.array([[r]]))[1] @ x0, rel=1e-6)


def test_solve_does_not_rebuild_the_problem(monkeypatch: pytest.MonkeyPatch) -> None:
    designer = LmiDesigner(PAPER_A, PAPER_B)
    designer.solve(PAPER_Q, PAPER_R, X0)
    constructed = []
    original = cp.Problem.__init__

    def counting(self, *args, **kwargs):
        constructed.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, '__init__', counting)
    designer.solve(PAPER_Q * 2.0, PAPER_R, X0)
    assert not constructed


# --- options: each promise checked on the result -----------------------------------------

@pytest.mark.parametrize('alpha', [2.0, 4.0])
def test_decay_rate_puts_every_pole_left_of_minus_alpha(alpha: float) -> None:
    lqr = lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    lqr_slowest = np.max(np.linalg.eigvals(PAPER_A + PAPER_B @ lqr.reshape(1, -1)).real)
    assert lqr_slowest > -alpha, 'the option must matter: LQR alone is slower'
    result = design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, DesignOptions(decay_rate=alpha))
    # Strict, with no tolerance: the design asks for alpha (1 + 1e-3) + 1e-4 (lmi.DECAY_MARGIN_*),
    # far more than the solver's ~1e-5 in K; measured -2.97 and -5.71 here.
    assert np.max(result.eigenvalues.real) < -alpha
    closed = PAPER_A + PAPER_B @ result.K.reshape(1, -1)
    assert np.max(np.linalg.eigvals(closed).real) < -alpha
    assert result.sampled_spectral_radius < 1.0


def test_input_bound_holds_on_simulated_responses() -> None:
    v_max = 5.0
    lqr = lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    assert peak_input(PAPER_A, PAPER_B, lqr, X0) > v_max, 'the option must matter'
    result = design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, DesignOptions(v_max=v_max))
    # A constrained SDP answer: gamma >= x0^T P x0 holds to the solver's feasibility tolerance
    # (1e-11 .. 1e-8; measured +1.8e-10 and -2.9e-11 on two BLAS kernels), checked by the
    # design to RESIDUAL_TOLERANCE; 1e-9 was narrower than that.
    assert result.gamma >= X0 @ result.P @ X0 * (1.0 - RESIDUAL_TOLERANCE)
    # Strict: the design bounds |K x| by v_max (1 - 1e-4) on the ellipsoid
    # (lmi.INPUT_BOUND_MARGIN_RELATIVE); the peaks measured are 4.75 V and 4.28 V.
    assert peak_input(PAPER_A, PAPER_B, result.K, X0) <= v_max
    # Every start on the boundary of the invariant ellipsoid x^T P x <= gamma (through x0).
    for start in ellipsoid_boundary_points(result.P, result.gamma, count=8):
        assert peak_input(PAPER_A, PAPER_B, result.K, start) <= v_max
    # The LMI promises the continuous loop; the 200 Hz loop with its delay is measured too
    # (4.84 V: 3 % below the bound, against the solver's ~1e-5).
    assert peak_input_sampled(PAPER_A, PAPER_B, result.K, X0) <= v_max


def test_polytope_stabilises_every_vertex_where_lqr_fails(params: PhysicalParams) -> None:
    ranges = {'motor_alpha': (0.3, 1.0), 'motor_beta': (0.5, 2.0)}
    vertices = vertices_from_ranges(params, ranges)
    lqr = lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)

    def slowest(gain: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float(np.max(np.linalg.eigvals(a + b @ gain.reshape(1, -1)).real))

    assert max(slowest(lqr, a, b) for a, b in vertices) > 0.0, 'the option must matter'
    result = design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0,
                         DesignOptions(vertices=tuple(vertices)))
    # Strict signs: the slowest vertex pole is -0.19 1/s and the largest radius 0.99905, both
    # far beyond the solver's ~1e-5 in K (the design checks each vertex the same way).
    for a, b in vertices:
        assert slowest(result.K, a, b) < 0.0
        radius = np.max(np.abs(np.linalg.eigvals(
            sampled_loop_with_delay(a, b, result.K, RATE_HZ))))
        assert radius < 1.0
    # Plants inside the box are not convex combinations of the vertices (the model is
    # nonlinear in the parameters); sampled ones are stabilised as well.
    rng = np.random.default_rng(2)
    for _ in range(10):
        factors = {name: rng.uniform(low, high) for name, (low, high) in ranges.items()}
        assert slowest(result.K, *linearise(params.scaled(**factors))) < 0.0


def test_options_combine(params: PhysicalParams) -> None:
    vertices = vertices_from_ranges(params, {'rod_mass': (0.8, 1.2), 'motor_alpha': (0.8, 1.2)})
    options = DesignOptions(decay_rate=1.0, v_max=12.0, vertices=tuple(vertices))
    result = design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, options)
    # Strict, as above: poles at -1.72 .. -1.85 and peaks of 7.29 V, far from -1 and 12 V.
    for a, b in [(PAPER_A, PAPER_B), *vertices]:
        assert np.max(np.linalg.eigvals(a + b @ result.K.reshape(1, -1)).real) < -1.0
        assert peak_input(a, b, result.K, X0) <= 12.0


def test_vertices_from_ranges_builds_every_corner(params: PhysicalParams) -> None:
    vertices = vertices_from_ranges(params, {'rod_mass': (0.8, 1.2), 'motor_alpha': (0.9, 1.1)})
    assert len(vertices) == 4
    corner = linearise(params.scaled(rod_mass=1.2, motor_alpha=0.9))
    # The same function of the same numbers: identical; allclose's 1e-5 is far below the
    # 10 % or more between two corners.
    assert any(np.allclose(a, corner[0]) and np.allclose(b, corner[1]) for a, b in vertices)
    assert len(vertices_from_ranges(params, {})) == 1


@pytest.mark.parametrize('ranges, reason', [
    ({'wheel_radius': (0.9, 1.1)}, 'unknown physical parameter'),
    ({'rod_mass': (1.2, 0.8)}, 'low <= high'),
    ({'rod_mass': (0.0, 1.2)}, '0 < low'),
    ({'rod_mass': (0.8,)}, 'two numbers'),
])
def test_vertices_from_ranges_refuses_bad_ranges(params: PhysicalParams, ranges: dict,
                                                 reason: str) -> None:
    with pytest.raises(DesignInputError, match=reason):
        vertices_from_ranges(params, ranges)


# --- bad inputs: refused before any solve ------------------------------------------------

@pytest.fixture
def no_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError('the solver ran on invalid input')

    monkeypatch.setattr(cp.Problem, 'solve', refuse)


UNSTABILISABLE_A = np.diag([1.0, -1.0, -2.0, -3.0])
UNSTABILISABLE_B = np.array([[0.0], [1.0], [1.0], [1.0]])


@pytest.mark.parametrize('a, b, options, rate_hz, reason', [
    (PAPER_A[:3], PAPER_B, DesignOptions(), RATE_HZ, 'square'),
    (PAPER_A, PAPER_B[:3], DesignOptions(), RATE_HZ, 'shape'),
    (PAPER_A * np.nan, PAPER_B, DesignOptions(), RATE_HZ, 'non-finite'),
    (UNSTABILISABLE_A, UNSTABILISABLE_B, DesignOptions(), RATE_HZ, 'not stabilisable'),
    (PAPER_A, PAPER_B, DesignOptions(decay_rate=-1.0), RATE_HZ, 'decay_rate'),
    (PAPER_A, PAPER_B, DesignOptions(decay_rate=float('inf')), RATE_HZ, 'decay_rate'),
    (PAPER_A, PAPER_B, DesignOptions(v_max=0.0), RATE_HZ, 'v_max'),
    (PAPER_A, PAPER_B, DesignOptions(v_max=-5.0), RATE_HZ, 'v_max'),
    (PAPER_A, PAPER_B, DesignOptions(vertices=((PAPER_A[:2, :2], PAPER_B[:2]),)), RATE_HZ,
     'vertex 0'),
    (PAPER_A, PAPER_B, DesignOptions(vertices=((UNSTABILISABLE_A, UNSTABILISABLE_B),)),
     RATE_HZ, 'vertex 0.*not stabilisable'),
    (PAPER_A, PAPER_B, DesignOptions(), 0.0, 'rate_hz'),
])
def test_bad_plant_or_options_refused(no_solve: None, a: np.ndarray, b: np.ndarray,
                                      options: DesignOptions, rate_hz: float,
                                      reason: str) -> None:
    with pytest.raises(DesignInputError, match=reason):
        LmiDesigner(a, b, options, rate_hz)


@pytest.mark.parametrize('q, r, x0, reason', [
    (np.ones(3), 1.0, X0, 'shape'),
    (np.ones((4, 3)), 1.0, X0, 'shape'),
    ([1.0, np.nan, 1.0, 1.0], 1.0, X0, 'non-finite'),
    (PAPER_Q + np.triu(np.ones((4, 4)), 1), 1.0, X0, 'symmetric'),
    (np.diag([100.0, 1.0, -2000.0, 1.0]), 1.0, X0, 'positive semi-definite'),
    (PAPER_Q, 0.0, X0, 'R must be positive'),
    (PAPER_Q, -1.0, X0, 'R must be positive'),
    (PAPER_Q, np.eye(2), X0, 'R must be a scalar'),
    (PAPER_Q, 'one', X0, 'R must be numeric'),
    (PAPER_Q, 1.0, np.zeros(4), 'x0 must not be zero'),
    (PAPER_Q, 1.0, [0.0, np.inf, 0.0, 0.0], 'x0 has non-finite'),
    (PAPER_Q, 1.0, [0.1, 0.0], 'x0 must have shape'),
    ([0.0, 1.0, 2000.0, 1.0], 1.0, X0, 'no weight to the mode'),
])
def test_bad_costs_refused_before_solving(paper_designer: LmiDesigner, no_solve: None,
                                          q: object, r: object, x0: object,
                                          reason: str) -> None:
    with pytest.raises(DesignInputError, match=reason):
        paper_designer.solve(q, r, x0)


# --- failures: errors with reasons, never a gain -----------------------------------------

def test_input_bound_too_small_is_infeasible() -> None:
    with pytest.raises(DesignInfeasibleError, match=r'\|V\| <= 1 V'):
        design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, DesignOptions(v_max=1.0))


def test_fast_decay_with_input_bound_is_infeasible() -> None:
    with pytest.raises(DesignInfeasibleError, match='decay rate 100'):
        design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0,
                    DesignOptions(decay_rate=100.0, v_max=12.0))


def test_fast_decay_alone_gives_no_gain() -> None:
    """Feasible in exact arithmetic, but the gain (~1e7) is refused or the solve fails."""
    with pytest.raises((GainRejectedError, SolverFailureError)):
        design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, DesignOptions(decay_rate=100.0))


def test_sampled_loop_failure_is_an_error_not_a_result() -> None:
    """At 5 Hz with one sample of delay the paper's loop is unstable: no gain comes back."""
    with pytest.raises(GainRejectedError, match='one sample of delay is unstable'):
        design_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R, X0, rate_hz=5.0)


def test_inaccurate_status_is_a_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    designer = LmiDesigner(PAPER_A, PAPER_B)
    original = cp.Problem.solve

    def starved(self, *args, **kwargs):
        return original(self, *args, **{**kwargs, 'max_iter': 3})

    monkeypatch.setattr(cp.Problem, 'solve', starved)
    with pytest.raises(SolverFailureError, match='not optimal'):
        designer.solve(PAPER_Q, PAPER_R, X0)


@pytest.mark.parametrize('options, error', [
    (DesignOptions(), SolverFailureError),
    (DesignOptions(v_max=5.0), DesignInfeasibleError),
])
def test_solver_crash_is_reported(monkeypatch: pytest.MonkeyPatch, options: DesignOptions,
                                  error: type) -> None:
    designer = LmiDesigner(PAPER_A, PAPER_B, options)

    def crash(*args, **kwargs):
        raise cp.SolverError('Solver CLARABEL failed')

    monkeypatch.setattr(cp.Problem, 'solve', crash)
    with pytest.raises(error, match='stopped without a solution'):
        designer.solve(PAPER_Q, PAPER_R, X0)


@pytest.mark.parametrize('x0, message', [
    ([0.0, 0.0, 1e154, 0.0], 'plausible range'),   # its square overflowed: gamma = inf
    ([0.0, 0.0, 1e300, 0.0], 'plausible range'),
    ([1e-300, 0.0, 0.0, 0.0], 'too small'),         # its square underflowed: gamma = 0
])
def test_implausible_x0_is_refused_before_solving(x0: list[float], message: str) -> None:
    """Issue 14 item 3: this x0 used to give gamma = inf and a wrong, published gain."""
    with pytest.raises(DesignInputError, match=message):
        LmiDesigner(PAPER_A, PAPER_B).solve([100.0, 1.0, 2000.0, 1.0], 1.0, x0)


@pytest.mark.parametrize('q, r', [([1e13, 1.0, 1.0, 1.0], 1.0), (PAPER_Q, 1e13),
                                  (PAPER_Q, 1e-13)])
def test_implausible_weights_are_refused(q: object, r: float) -> None:
    with pytest.raises(DesignInputError, match='plausible range'):
        LmiDesigner(PAPER_A, PAPER_B).solve(q, r, X0)


def test_non_finite_solution_is_never_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    """A solver answer that turns into inf in x coordinates raises instead of returning."""
    designer = LmiDesigner(PAPER_A, PAPER_B)
    original = LmiDesigner._solution

    def overflowing(self, from_z, scale):
        return original(self, from_z * 1e300, scale)

    monkeypatch.setattr(LmiDesigner, '_solution', overflowing)
    with np.errstate(over='ignore', invalid='ignore'):
        with pytest.raises(SolverFailureError, match='not finite'):
            designer.solve(PAPER_Q, PAPER_R, X0)


@pytest.mark.parametrize('ranges', [
    {'rod_mass': (0.5, 1e300)}, {'rod_half_length': (1e-300, 1.0)}, {'cart_mass': (1e-300, 1.0)}])
def test_implausible_robust_corner_is_refused_before_linearising(ranges: dict) -> None:
    """These ranges raised OverflowError / ZeroDivisionError inside linearise()."""
    params = load_physical_params(PHYSICAL_FILE)
    with pytest.raises(DesignInputError, match='plausible range'):
        vertices_from_ranges(params, ranges)


# --- never trust the solver's word alone (issue 13) ------------------------------------------

EXTREME_WEIGHTS = [
    (np.full(4, 1.0e4), 0.01),
    (np.array([0.01, 1.0e4, 0.01, 1.0e4]), 1.0),
]
# The bar for an accepted answer to an extreme weighting: within 1e-4 of CARE.
EXTREME_CARE_TOLERANCE = 1.0e-4
# A figure printed to 4 significant digits is within 5e-4 relative of its value.
QUOTED_TOLERANCE = 1.0e-3


@pytest.mark.parametrize('q, r', EXTREME_WEIGHTS)
def test_extreme_weights_are_solved_to_care_or_refused_for_accuracy(q: np.ndarray,
                                                                    r: float) -> None:
    """
    Clarabel calls both "optimal" with K 27-33 % off LQR; the answer must not be that K.

    Accepted outcomes: a refusal that says the answer is inaccurate; a gain within 1e-4 of
    CARE; or a refusal by the gain checks that quotes CARE's gain's own figures (these very
    fast or very slow LQR gains fail the 200 Hz loop's margins), which shows that the gain
    checked was the accurate one and not the solver's.
    """
    k_care, _ = care(PAPER_A, PAPER_B, np.diag(q), np.array([[r]]))
    try:
        result = LmiDesigner(PAPER_A, PAPER_B).solve(q, r, X0)
    except SolverFailureError as err:
        assert 'inaccurate' in str(err)
        return
    except GainRejectedError as err:
        slowest = float(np.max(np.linalg.eigvals(
            PAPER_A + PAPER_B @ k_care.reshape(1, -1)).real))
        radius = float(np.max(np.abs(np.linalg.eigvals(
            sampled_loop_with_delay(PAPER_A, PAPER_B, k_care, RATE_HZ)))))
        # The message prints its figure to 4 significant digits (or 4 decimals): read it back
        # and compare to 1e-3 relative, not its digits, whose last one a 1e-12 difference
        # between the checked K and CARE's could flip. The solver's own K is 27-33 % off.
        quoted = [float(value) for value in re.findall(
            r'(?:pole|spectral radius) (-?\d+(?:\.\d*)?(?:e[-+]?\d+)?)', str(err))]
        matched = [value == pytest.approx(figure, rel=QUOTED_TOLERANCE)
                   for value in quoted for figure in (slowest, radius)]
        assert any(matched), (str(err), quoted, slowest, radius)
        return
    assert relative_error(result.K, k_care) < EXTREME_CARE_TOLERANCE
    assert result.certificate.holds()
    assert result.certificate.care_distance < EXTREME_CARE_TOLERANCE


def test_certificate_reports_round_off_for_the_paper(paper_designer: LmiDesigner) -> None:
    result = paper_designer.solve(PAPER_Q, PAPER_R, X0)
    check = result.certificate
    assert check.holds() and 'continuous' in check.loop
    # Polished to the Riccati solution: round-off of CARE itself (about 1e-13 here).
    assert check.care_distance < 1.0e-9
    assert any('Newton' in note for note in check.notes)


def test_certificate_check_finds_a_violated_lmi() -> None:
    """The check can fail: a P 1 % too small breaks (15) and the gamma bound."""
    k_care, p_care = care(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    gamma = float(X0 @ p_care @ X0)
    good = continuous_residuals([(PAPER_A, PAPER_B)], PAPER_Q, PAPER_R, X0, k_care, p_care,
                                gamma)
    # CARE's own P and K: the residuals are round-off (measured -2e-16 .. -3e-15).
    assert min(good.values()) > -1.0e-9
    bad = continuous_residuals([(PAPER_A, PAPER_B)], PAPER_Q, PAPER_R, X0, k_care,
                               0.99 * p_care, gamma * 0.98)
    # 1 % off P gives -5e-3, fifty times this bound and far beyond round-off.
    assert bad['(15) at nominal'] < -1.0e-4
    assert bad['gamma >= x0^T P x0'] < 0.0


def test_an_inaccurate_constrained_answer_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """A solver answer whose P does not certify its K is refused, naming the LMI."""
    designer = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(v_max=10.0))
    original = designer._solution

    def skewed(*args: object) -> tuple[np.ndarray, np.ndarray, float]:
        gain, certificate, gamma = original(*args)
        return gain, certificate * 0.9, gamma   # "optimal", but P shrunk by 10 %

    monkeypatch.setattr(designer, '_solution', skewed)
    with pytest.raises(SolverFailureError,
                       match=r'inaccurate answer: the LMI .* does not hold with the returned P'):
        designer.solve(np.diag(PAPER_Q), 1.0, np.array([0.0, 0.0, 0.2, 0.0]))
