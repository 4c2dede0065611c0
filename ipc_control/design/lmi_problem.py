"""
The cvxpy problem of the LMI design, built once and re-solved through Parameters (DPP).

Variables (gamma-scaled, so that the input bound stays an LMI): ``S = gamma P^-1``,
``W = K S`` and ``gamma``; the paper's ``Y = P^-1 = S / gamma`` and ``W_paper = W / gamma``.
For every plant ``(A_i, B_i)`` (the nominal one and each polytope vertex):

    [[-He(A_i S + B_i W), S Q^(1/2),  W^T R^(1/2)],
     [Q^(1/2) S,          gamma I,    0          ],
     [R^(1/2) W,          0,          gamma I    ]]  >= 0          (17, corrected and scaled)

    [[1, x0^T], [x0, S]] >= 0     <=>  x0^T P x0 <= gamma           (18)

and, as options, ``He(A_i S + B_i W) + 2 alpha S <= 0`` (decay rate) and
``[[u_max^2, W], [W^T, S]] >= 0`` (|K x| <= u_max on the ellipsoid x^T P x <= gamma).
The objective is to minimise gamma (19, corrected). ``He(M) = M + M^T``.
"""
from __future__ import annotations

from dataclasses import dataclass
import warnings

import cvxpy as cp
from ipc_lmi.errors import SolverFailureError
import numpy as np

SOLVER = 'CLARABEL'
# K is recovered to about the square root of the solver's tolerance (at the optimum the gain
# enters the LMI quadratically), so the first try is tight; a problem that cannot reach it
# (about 1 in 10 nominal ones, polytopes typically) is solved again at the next, down to
# Clarabel's standard 1e-8. Accuracy and time per tier: bench/bench_lmi.py.
SOLVER_TOLERANCES = (1.0e-11, 1.0e-10, 1.0e-8)
TOLERANCE_SETTINGS = ('tol_gap_abs', 'tol_gap_rel', 'tol_feas')
# Statuses whose solution a caller may check further (its own residual checks decide).
CHECKED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def solve_checked(problem: cp.Problem, what: str) -> None:
    """
    Solve with ``SOLVER``; raise ``SolverFailureError`` naming ``what`` unless in ``CHECKED``.

    An inaccurate solution is let through silently (no cvxpy warning): the caller checks the
    result itself (residuals, eigenvalues) before it trusts it.
    """
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings('ignore', message='Solution may be inaccurate')
            problem.solve(solver=SOLVER)
    except cp.SolverError as err:
        raise SolverFailureError(f'{what}: the solver stopped ({err})') from err
    if problem.status not in CHECKED:
        raise SolverFailureError(f'{what}: solver status {problem.status!r}')


def solved(variable: cp.Expression, what: str) -> np.ndarray:
    """Return a variable's value after a checked solve; raise ``SolverFailureError`` if none."""
    value = variable.value
    if value is None:
        raise SolverFailureError(f'{what}: the solver returned no value')
    return value


@dataclass(frozen=True)
class LmiProblem:
    """The problem, its Parameters (set before each solve) and its Variables (read after)."""

    problem: cp.Problem
    plant_a: tuple[cp.Parameter, ...]
    plant_b: tuple[cp.Parameter, ...]
    q_root: cp.Parameter
    r_root: cp.Parameter
    x0: cp.Parameter
    input_bound_squared: cp.Parameter | None
    s: cp.Variable
    w: cp.Variable
    gamma: cp.Variable


def _symmetric(matrix: cp.Expression) -> cp.Expression:
    """Return (M + M^T) / 2: equal to M for the blocks built here, and visibly symmetric."""
    return (matrix + matrix.T) / 2.0


def _hermitian_part(a: cp.Parameter, b: cp.Parameter, s: cp.Variable,
                    w: cp.Variable) -> cp.Expression:
    """Return He(A S + B W) = A S + S A^T + B W + W^T B^T."""
    product = a @ s + b @ w
    return product + product.T


def build_lmi_problem(n_states: int, n_plants: int, decay_rate: float | None,
                      has_input_bound: bool) -> LmiProblem:
    """Build the design problem for ``n_plants`` plants sharing one certificate and gain."""
    n = n_states
    s = cp.Variable((n, n), symmetric=True, name='S')
    w = cp.Variable((1, n), name='W')
    gamma = cp.Variable(name='gamma')
    plant_a = tuple(cp.Parameter((n, n), name=f'A_{i}') for i in range(n_plants))
    plant_b = tuple(cp.Parameter((n, 1), name=f'B_{i}') for i in range(n_plants))
    q_root = cp.Parameter((n, n), name='Q_root')
    r_root = cp.Parameter((1, 1), name='R_root')
    x0 = cp.Parameter((n, 1), name='x0')
    eye_n, eye_1 = np.eye(n), np.eye(1)
    zero_n1 = np.zeros((n, 1))

    constraints = []
    for a, b in zip(plant_a, plant_b):
        he = _hermitian_part(a, b, s, w)
        performance = cp.bmat([
            [-he, s @ q_root, w.T @ r_root],
            [q_root @ s, gamma * eye_n, zero_n1],
            [r_root @ w, zero_n1.T, gamma * eye_1],
        ])
        constraints.append(_symmetric(performance) >> 0)
        if decay_rate is not None:
            constraints.append(_symmetric(he + 2.0 * decay_rate * s) << 0)
    ellipsoid = cp.bmat([[eye_1, x0.T], [x0, s]])
    constraints.append(_symmetric(ellipsoid) >> 0)

    input_bound_squared = None
    if has_input_bound:
        input_bound_squared = cp.Parameter((1, 1), pos=True, name='u_max_squared')
        input_bound = cp.bmat([[input_bound_squared, w], [w.T, s]])
        constraints.append(_symmetric(input_bound) >> 0)

    problem = cp.Problem(cp.Minimize(gamma), constraints)
    return LmiProblem(problem, plant_a, plant_b, q_root, r_root, x0, input_bound_squared,
                      s, w, gamma)
