"""
LMI design with regional pole placement (D-stability) and an input bound: the spec design's step.

One convex problem per candidate region (Chilali & Gahinet 1996, with the gamma-scaled
variables ``S = gamma P^-1``, ``W = K S`` of ``lmi_problem``), for ``Acl = A + B K``:

- the performance LMI (17'), minimise gamma (the cost bound from ``x0``);
- decay rate: ``He(A S + B W) + 2 alpha S <= 0``       (every pole has Re < -alpha);
- conic sector of half-angle theta about the negative real axis (damping >= cos theta):
  ``[[sin(theta) He(M), cos(theta) (M - M^T)], [cos(theta) (M^T - M), sin(theta) He(M)]] <= 0``
  with ``M = A S + B W``;
- disk of radius rho about 0 (no pole faster than rho, so the sampled loop keeps its margin):
  ``[[-rho S, M], [M^T, -rho S]] <= 0``;
- every test initial state ``x_i`` in the ellipsoid ``x^T S^-1 x <= 1`` and
  ``[[v_max^2, W], [W^T, S]] >= 0``: |K x| <= v_max on it, for the continuous loop.

The problem is built once and re-solved with new region parameters (DPP). After each solve the
certificate is evaluated with the returned P and K (``certificate``); an answer whose LMIs do
not hold is refused, never returned. No ROS, no simulator here: the nonlinear verification is
the caller's (``spec_search``).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence
import warnings

import cvxpy as cp
from ipc_control.design.certificate import continuous_residuals, RESIDUAL_TOLERANCE
from ipc_control.design.lmi_inputs import cost_matrices, plant_matrices
from ipc_control.design.lmi_problem import (
    CHECKED, solved, SOLVER, SOLVER_TOLERANCES, TOLERANCE_SETTINGS)
from ipc_lmi.errors import DesignInfeasibleError, SolverFailureError
import numpy as np
from scipy.linalg import solve_continuous_are

# Strict regions from non-strict LMIs: design a slightly tighter region than asked for.
REGION_MARGIN = 1.0e-3
INPUT_BOUND_MARGIN = 1.0e-4
# The polish (RegionalDesigner.solve): re-centred solves until K moves by less than this
# (relative; measured: re-centred passes agree to about 3e-8), at most this many passes.
GAIN_AGREEMENT = 1.0e-6
POLISH_PASSES = 3
# K is given with this many significant digits (a unit of the last is 1e-6 .. 1e-5 relative,
# at least 30 times the polished answer's spread): the same digits on any machine.
GAIN_DIGITS = 6
# Relative margin on the test states and the bound in the fixed-K analysis (its optimum is
# tight there).
FIXED_GAIN_MARGIN = 1.0e-6
INFEASIBLE = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
# Statuses whose answer is still worth checking: the certificate, not the status, decides.


@dataclass(frozen=True)
class Region:
    """A pole region: Re(s) < -decay_rate, inside the sector and inside the disk."""

    decay_rate: float                 # alpha, 1/s
    sector_deg: float                 # theta: |Im s| <= tan(theta) |Re s|; 90 = no sector
    max_pole_magnitude: float         # rho, 1/s

    def label(self) -> str:
        """Return a short description for tables and progress."""
        damping = math.cos(math.radians(self.sector_deg))
        return (f'Re < -{self.decay_rate:g}, damping >= {damping:.2f}, '
                f'|s| < {self.max_pole_magnitude:g}')


@dataclass(frozen=True)
class RegionalResult:
    """A certified gain for one region: K, P, gamma, the poles and the checked certificate."""

    region: Region
    K: np.ndarray
    P: np.ndarray
    gamma: float
    eigenvalues: np.ndarray
    status: str
    worst_residual: tuple[str, float]


def _he(m: cp.Expression) -> cp.Expression:
    return m + m.T


def _sym(m: cp.Expression) -> cp.Expression:
    return (m + m.T) / 2.0


@dataclass(frozen=True)
class _Problem:
    """One built problem in solver coordinates x = to_z z; ``w`` is K S (fixed K or free)."""

    problem: cp.Problem
    s: cp.Variable
    w: cp.Expression
    gamma: cp.Variable
    alpha: cp.Parameter
    sin: cp.Parameter
    cos: cp.Parameter
    rho: cp.Parameter
    from_z: np.ndarray
    fixed_gain: np.ndarray | None

    @property
    def margins(self) -> bool:
        """Return True for the design problem (margins on), False for a fixed K's analysis."""
        return self.fixed_gain is None


class RegionalDesigner:
    """Build the regional problem once for (A, B, Q, R, test states, v_max); solve per region."""

    def __init__(self, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float,
                 test_states: Sequence[np.ndarray], v_max: float) -> None:
        self._a, self._b = plant_matrices(a, b, 'plant')
        n = self._a.shape[0]
        self._q, self._r = cost_matrices(q, r, n)
        self._states = [np.asarray(x, dtype=float).reshape(n) for x in test_states]
        self._v_max = float(v_max)
        # Solver coordinates x = T z, T = P_lqr^(-1/2) (as in lmi.py): a well-scaled problem.
        p = solve_continuous_are(self._a, self._b, self._q, self._r)
        self._main = self._build(_inverse_root(p))

    def _build(self, to_z: np.ndarray, gain: np.ndarray | None = None) -> _Problem:
        """
        Build the problem in the coordinates x = to_z z.

        With ``gain`` the gain is fixed (W = K S, an analysis problem for that K) and the
        region and bound are the asked-for ones, without the design's margins.
        """
        n = self._a.shape[0]
        from_z = np.linalg.inv(to_z)
        a_z = from_z @ self._a @ to_z
        b_z = from_z @ self._b
        q_root = _psd_root(to_z.T @ self._q @ to_z)
        r_root = math.sqrt(float(self._r[0, 0]))
        s = cp.Variable((n, n), symmetric=True, name='S')
        w = cp.Variable((1, n), name='W') if gain is None else \
            (np.asarray(gain, dtype=float).reshape(1, n) @ to_z) @ s
        gamma = cp.Variable(name='gamma')
        alpha = cp.Parameter(nonneg=True, name='alpha')
        sin = cp.Parameter(nonneg=True, name='sin_theta')
        cos = cp.Parameter(nonneg=True, name='cos_theta')
        rho = cp.Parameter(pos=True, name='rho')
        m = a_z @ s + b_z @ w
        he = _he(m)
        zeros = np.zeros((n, 1))
        constraints = [
            _sym(cp.bmat([[-he, s @ q_root, w.T * r_root],
                          [q_root @ s, gamma * np.eye(n), zeros],
                          [r_root * w, zeros.T, gamma * np.eye(1)]])) >> 0,
            _sym(he + 2.0 * alpha * s) << 0,
            _sym(cp.bmat([[sin * he, cos * (m - m.T)], [cos * (m.T - m), sin * he]])) << 0,
            _sym(cp.bmat([[-rho * s, m], [m.T, -rho * s]])) << 0,
        ]
        # With K fixed, minimising gamma makes the ellipsoid just hold the test states and
        # just meet the bound: a slightly larger state and a slightly smaller bound are asked
        # for, so that the check finds both strictly inside (rounding moved K by <= 5e-6).
        margin = INPUT_BOUND_MARGIN if gain is None else FIXED_GAIN_MARGIN
        bound = (self._v_max * (1.0 - margin)) ** 2
        state_scale = 1.0 if gain is None else 1.0 + FIXED_GAIN_MARGIN
        for x in self._states:
            x_z = (from_z @ x * state_scale).reshape(n, 1)
            constraints.append(_sym(cp.bmat([[np.eye(1), x_z.T], [x_z, s]])) >> 0)
        constraints.append(_sym(cp.bmat([[np.array([[bound]]), w], [w.T, s]])) >> 0)
        return _Problem(cp.Problem(cp.Minimize(gamma), constraints), s, w, gamma, alpha, sin,
                        cos, rho, from_z, None if gain is None else np.asarray(gain, float))

    def solve(self, region: Region) -> RegionalResult:
        """
        Solve for one region; raise DesignInfeasibleError or SolverFailureError otherwise.

        The answer is polished and its K given with ``GAIN_DIGITS`` significant digits, so that
        it is the same on any machine: the first solve (in coordinates from the LQR solution)
        stops short of the optimum by about 1e-5 (relative K), by as much as CPUs differ; a
        second solve re-centred on its ellipsoid (there S = I) reaches the optimum to about
        1e-8. The rounded K is then certified on its own: the problem with K fixed (an
        analysis LMI for that K, the region and bound as asked, without the margins) gives its
        P and gamma, checked like every answer.
        """
        result = self._solve_in(self._main, region)
        for _ in range(POLISH_PASSES):
            previous = result
            result = self._solve_in(self._build(_root(result.gamma * np.linalg.inv(result.P))),
                                    region)
            if result.status == cp.OPTIMAL and _relative(result.K, previous.K) < GAIN_AGREEMENT:
                break
        gain = np.array([float(f'{k:.{GAIN_DIGITS}g}') for k in result.K])
        fixed = self._build(_root(result.gamma * np.linalg.inv(result.P)), gain)
        return self._solve_in(fixed, region)

    def _solve_in(self, built: _Problem, region: Region) -> RegionalResult:
        scale = (1.0 + REGION_MARGIN, 1.0 - REGION_MARGIN) if built.margins else (1.0, 1.0)
        theta = math.radians(region.sector_deg) * scale[1]
        built.alpha.value = region.decay_rate * scale[0]
        built.sin.value = math.sin(theta)
        built.cos.value = math.cos(theta)
        built.rho.value = region.max_pole_magnitude * scale[1]
        # The design's solves take Clarabel's defaults; the fixed K's analysis, whose status
        # the gain file records, tries the tolerance tiers of lmi.py until one is 'optimal'.
        tiers = [{}] if built.margins else [
            {name: tolerance for name in TOLERANCE_SETTINGS} for tolerance in SOLVER_TOLERANCES]
        for settings in tiers:
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings('ignore', message='Solution may be inaccurate')
                    built.problem.solve(solver=SOLVER, **settings)
            except cp.SolverError as err:
                raise DesignInfeasibleError(
                    f'{region.label()}: the solver stopped without a solution ({err})') from err
            if built.problem.status != cp.OPTIMAL_INACCURATE:
                break
        status = built.problem.status
        if status in INFEASIBLE:
            raise DesignInfeasibleError(
                f'{region.label()}: no gain puts every pole in the region with |V| <= '
                f'{self._v_max:g} V on an ellipsoid holding the test states')
        if status not in CHECKED or built.s.value is None:
            raise SolverFailureError(f'{region.label()}: solver status {status!r}')
        return self._certified(built, region, status)

    def _certified(self, built: _Problem, region: Region, status: str) -> RegionalResult:
        s_value = solved(built.s, region.label())
        s_z = (s_value + s_value.T) / 2.0
        gamma = float(solved(built.gamma, region.label()))
        if not np.all(np.linalg.eigvalsh(s_z) > 0.0) or not gamma > 0.0:
            raise SolverFailureError(f'{region.label()}: singular certificate')
        gain = built.fixed_gain if built.fixed_gain is not None else \
            (np.linalg.solve(s_z, solved(built.w, region.label()).T).T @ built.from_z).ravel()
        p = built.from_z.T @ (gamma * np.linalg.inv(s_z)) @ built.from_z
        p = (p + p.T) / 2.0
        residuals = continuous_residuals(
            [(self._a, self._b)], self._q, self._r, self._states[0], gain, p, gamma,
            region.decay_rate, self._v_max)
        for index, x in enumerate(self._states[1:], start=1):
            residuals[f'test state {index} in the ellipsoid'] = (gamma - float(x @ p @ x)) / gamma
        residuals.update(region_residuals(self._a, self._b, gain, p, region))
        worst = min(residuals.items(), key=lambda item: item[1])
        if worst[1] < -RESIDUAL_TOLERANCE:
            raise SolverFailureError(
                f'{region.label()}: inaccurate answer (status {status}): the LMI {worst[0]} '
                f'does not hold with the returned P and K (relative min eigenvalue '
                f'{worst[1]:.2e})')
        eigenvalues = np.linalg.eigvals(self._a + self._b @ gain.reshape(1, -1))
        return RegionalResult(region, gain, p, gamma, eigenvalues, status, worst)


def region_residuals(a: np.ndarray, b: np.ndarray, gain: np.ndarray, p: np.ndarray,
                     region: Region) -> dict[str, float]:
    """Return the sector and disk LMIs evaluated with P and K, relative smallest eigenvalues."""
    closed = a + b @ gain.reshape(1, -1)
    y = np.linalg.inv(p)
    m = closed @ y
    theta = math.radians(region.sector_deg)
    sector = -np.block([[math.sin(theta) * (m + m.T), math.cos(theta) * (m - m.T)],
                        [math.cos(theta) * (m.T - m), math.sin(theta) * (m + m.T)]])
    rho = region.max_pole_magnitude
    disk = np.block([[rho * y, -m], [-m.T, rho * y]])
    scale = 2.0 * float(np.linalg.norm(m, 2)) + rho * float(np.linalg.norm(y, 2))
    return {
        f'sector {region.sector_deg:g} deg': _min_eig(sector) / scale,
        f'disk |s| < {rho:g}': _min_eig(disk) / scale,
    }


def _min_eig(matrix: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh((matrix + matrix.T) / 2.0)))


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(values)) @ vectors.T


def _inverse_root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors / np.sqrt(values)) @ vectors.T


def _psd_root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T
