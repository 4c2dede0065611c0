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
from ipc_control.design.lmi_problem import CHECKED, SOLVER
from ipc_lmi.errors import DesignInfeasibleError, SolverFailureError
import numpy as np
from scipy.linalg import solve_continuous_are

# Strict regions from non-strict LMIs: design a slightly tighter region than asked for.
REGION_MARGIN = 1.0e-3
INPUT_BOUND_MARGIN = 1.0e-4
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
        values, vectors = np.linalg.eigh((p + p.T) / 2.0)
        self._to_z = (vectors / np.sqrt(values)) @ vectors.T
        self._from_z = (vectors * np.sqrt(values)) @ vectors.T
        self._build(n)

    def _build(self, n: int) -> None:
        a_z = self._from_z @ self._a @ self._to_z
        b_z = self._from_z @ self._b
        q_root = _psd_root(self._to_z.T @ self._q @ self._to_z)
        r_root = math.sqrt(float(self._r[0, 0]))
        self._s = cp.Variable((n, n), symmetric=True, name='S')
        self._w = cp.Variable((1, n), name='W')
        self._gamma = cp.Variable(name='gamma')
        self._alpha = cp.Parameter(nonneg=True, name='alpha')
        self._sin = cp.Parameter(nonneg=True, name='sin_theta')
        self._cos = cp.Parameter(nonneg=True, name='cos_theta')
        self._rho = cp.Parameter(pos=True, name='rho')
        m = a_z @ self._s + b_z @ self._w
        he = _he(m)
        zeros = np.zeros((n, 1))
        constraints = [
            _sym(cp.bmat([[-he, self._s @ q_root, self._w.T * r_root],
                          [q_root @ self._s, self._gamma * np.eye(n), zeros],
                          [r_root * self._w, zeros.T, self._gamma * np.eye(1)]])) >> 0,
            _sym(he + 2.0 * self._alpha * self._s) << 0,
            _sym(cp.bmat([[self._sin * he, self._cos * (m - m.T)],
                          [self._cos * (m.T - m), self._sin * he]])) << 0,
            _sym(cp.bmat([[-self._rho * self._s, m], [m.T, -self._rho * self._s]])) << 0,
        ]
        bound = (self._v_max * (1.0 - INPUT_BOUND_MARGIN)) ** 2
        for x in self._states:
            x_z = (self._from_z @ x).reshape(n, 1)
            constraints.append(_sym(cp.bmat([[np.eye(1), x_z.T], [x_z, self._s]])) >> 0)
        constraints.append(_sym(cp.bmat([[np.array([[bound]]), self._w],
                                         [self._w.T, self._s]])) >> 0)
        self._problem = cp.Problem(cp.Minimize(self._gamma), constraints)

    def solve(self, region: Region) -> RegionalResult:
        """Solve for one region; raise DesignInfeasibleError or SolverFailureError otherwise."""
        alpha = region.decay_rate * (1.0 + REGION_MARGIN)
        theta = math.radians(region.sector_deg) * (1.0 - REGION_MARGIN)
        self._alpha.value = alpha
        self._sin.value = math.sin(theta)
        self._cos.value = math.cos(theta)
        self._rho.value = region.max_pole_magnitude * (1.0 - REGION_MARGIN)
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings('ignore', message='Solution may be inaccurate')
                self._problem.solve(solver=SOLVER, enforce_dpp=True)
        except cp.SolverError as err:
            raise DesignInfeasibleError(
                f'{region.label()}: the solver stopped without a solution ({err})') from err
        status = self._problem.status
        if status in INFEASIBLE:
            raise DesignInfeasibleError(
                f'{region.label()}: no gain puts every pole in the region with |V| <= '
                f'{self._v_max:g} V on an ellipsoid holding the test states')
        if status not in CHECKED or self._s.value is None:
            raise SolverFailureError(f'{region.label()}: solver status {status!r}')
        return self._certified(region, status)

    def _certified(self, region: Region, status: str) -> RegionalResult:
        s_z = (self._s.value + self._s.value.T) / 2.0
        gamma = float(self._gamma.value)
        if not np.all(np.linalg.eigvalsh(s_z) > 0.0) or not gamma > 0.0:
            raise SolverFailureError(f'{region.label()}: singular certificate')
        gain = (np.linalg.solve(s_z, self._w.value.T).T @ self._from_z).ravel()
        p = self._from_z.T @ (gamma * np.linalg.inv(s_z)) @ self._from_z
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


def _psd_root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T
