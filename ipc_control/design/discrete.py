"""
Certificates for the loop as it runs (200 Hz, ZOH, one sample of delay), and a design on them.

The controller samples ``x_k``, computes ``u_k = K x_k`` and the plant applies it from step
``k + 1`` (``gain_check.sampled_loop_with_delay``). With the augmented state
``xi_k = [x_k; u_(k-1)]`` the loop is ``xi_(k+1) = Fc xi_k``, ``Fc = [[Ad, Bd], [K, 0]]``, and
the command is ``u_k = Kbar xi_k``, ``Kbar = [K, 0]``.

For a given K every certificate is an LMI in one matrix (convex; ``certify_sampled``):

- cost: ``Fc^T P Fc - P + Qd + Kbar^T Rd Kbar <= 0`` (``Qd = blkdiag(Q T, 0)``, ``Rd = R T``, T
  the period, so the sum approximates the integral), minimise ``gamma >= xi0^T P xi0`` with
  ``xi0 = [x0; 0]`` (no command yet): ``J_sampled <= gamma``;
- decay: ``Fc^T P Fc <= rho^2 P`` with rho the spectral radius (times 1 + 1e-6): ``|xi_k|_P``
  shrinks at least like ``rho^k``;
- input bound: the smallest ``t`` with an ellipsoid ``E = {xi^T S^-1 xi <= 1}`` that is
  invariant (``[[S, S Fc^T], [Fc S, S]] >= 0``), holds ``xi0`` and gives ``Kbar S Kbar^T <= t``:
  then ``|u_k| <= sqrt(t)`` at every step from every start in E, the one at ``x0`` included.

Synthesis in one step is not convex here (the structure ``Kbar = [K, 0]`` does not survive the
change of variables with a full S, and a block-diagonal S cannot certify even the paper's gain),
so the sampled-loop input-bound design (``design_sampled_input_bound``) is an outer search:
bisect the bound ``v'`` of the continuous input-bound LMI design for the largest ``v'`` whose
gain the sampled-loop certificate holds to ``|u| <= v_max``. No ROS here.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import cvxpy as cp
from ipc_control.design.certificate import RESIDUAL_TOLERANCE
from ipc_control.design.gain_check import check_gain, sampled_loop_with_delay
from ipc_control.design.lmi_inputs import cost_matrices, initial_state, plant_matrices
from ipc_control.design.lmi_problem import solve_checked, solved
from ipc_lmi.errors import DesignInfeasibleError, IpcLmiError, SolverFailureError
import numpy as np

SAMPLED_LOOP = 'linear loop sampled at {rate:g} Hz, zero-order hold, one sample of delay'
RADIUS_SLACK = 1.0e-6
# Bisection of the continuous design's bound: stop when the bracket is this fraction of v_max.
BISECTION_TOLERANCE = 1.0e-3
# The certified peak may exceed v_max by round-off only.
PEAK_TOLERANCE = 1.0e-6


@dataclass(frozen=True)
class SampledCertificate:
    """What is certified for one gain on the sampled loop with its delay."""

    K: np.ndarray
    gamma: float                  # J_sampled <= gamma from xi0 = [x0; 0]
    P: np.ndarray                 # the cost certificate, on xi = [x; u_prev]
    spectral_radius: float
    peak_input: float             # |u_k| <= this from every start in the ellipsoid E
    ellipsoid: np.ndarray         # S of E = {xi^T S^-1 xi <= 1}
    residuals: dict[str, float]
    loop: str
    x0: np.ndarray

    def worst_point(self) -> np.ndarray:
        """Return the point of E where |Kbar xi| is largest (u_prev included)."""
        kbar = np.append(self.K, 0.0)
        return self.ellipsoid @ kbar / math.sqrt(float(kbar @ self.ellipsoid @ kbar))


def _min_eig(matrix: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh((matrix + matrix.T) / 2.0)))


def certify_sampled(a: np.ndarray, b: np.ndarray, gain: np.ndarray, q: np.ndarray, r: float,
                    x0: np.ndarray, rate_hz: float = 200.0) -> SampledCertificate:
    """Return the sampled-loop certificates of ``gain``; each is checked, not trusted."""
    a, b = plant_matrices(a, b, 'plant')
    n = a.shape[0]
    q, r_matrix = cost_matrices(q, r, n)
    x0 = initial_state(x0, n)
    gain = np.asarray(gain, dtype=float).reshape(n)
    check_gain(gain, a, b, rate_hz)
    period = 1.0 / rate_hz
    closed = sampled_loop_with_delay(a, b, gain, rate_hz)
    radius = float(np.max(np.abs(np.linalg.eigvals(closed))))
    kbar = np.append(gain, 0.0)
    xi0 = np.append(x0, 0.0)
    qd = np.zeros((n + 1, n + 1))
    qd[:n, :n] = q * period
    cost = qd + np.outer(kbar, kbar) * float(r_matrix[0, 0]) * period
    # Cost certificate: the discrete Lyapunov equation gives the smallest P (exact, no SDP).
    p = _discrete_lyapunov(closed, cost)
    gamma = float(xi0 @ p @ xi0)
    # Input bound: the smallest invariant ellipsoid through xi0 in the direction of Kbar,
    # solved in coordinates xi = T z, T = Pl^(-1/2) (Fc^T Pl Fc - Pl = -I): the LMIs are
    # invariant under the congruence, the conditioning is not (m, rad and V mixed).
    lyapunov = _discrete_lyapunov(closed, np.eye(n + 1))
    values, vectors = np.linalg.eigh(lyapunov)
    to_z = (vectors / np.sqrt(values)) @ vectors.T
    from_z = (vectors * np.sqrt(values)) @ vectors.T
    closed_z = from_z @ closed @ to_z
    size = n + 1
    s = cp.Variable((size, size), symmetric=True)
    peak = cp.Variable()
    xi0_col = (from_z @ xi0).reshape(-1, 1)
    kbar_row = (kbar @ to_z).reshape(1, -1)
    problem = cp.Problem(cp.Minimize(peak), [
        _sym(cp.bmat([[s, s @ closed_z.T], [closed_z @ s, s]])) >> 0,
        _sym(cp.bmat([[np.eye(1), xi0_col.T], [xi0_col, s]])) >> 0,
        _sym(cp.bmat([[cp.reshape(peak, (1, 1), order='C'), kbar_row @ s],
                      [s @ kbar_row.T, s]])) >> 0,
    ])
    solve_checked(problem, 'sampled-loop input-bound certificate')
    s_value = solved(s, 'sampled-loop input-bound certificate')
    ellipsoid = to_z @ ((s_value + s_value.T) / 2.0) @ to_z.T
    ellipsoid = (ellipsoid + ellipsoid.T) / 2.0
    residuals = _residuals(closed, cost, p, gamma, xi0, radius, ellipsoid, kbar)
    worst = min(residuals.items(), key=lambda item: item[1])
    if worst[1] < -RESIDUAL_TOLERANCE:
        raise SolverFailureError(
            f'sampled-loop certificate: inaccurate answer: {worst[0]} does not hold with the '
            f'returned matrices (relative min eigenvalue {worst[1]:.2e})')
    peak_input = math.sqrt(max(float(kbar @ ellipsoid @ kbar), 0.0))
    return SampledCertificate(gain, gamma, p, radius, peak_input, ellipsoid, residuals,
                              SAMPLED_LOOP.format(rate=rate_hz), x0)


def _discrete_lyapunov(closed: np.ndarray, cost: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_discrete_lyapunov

    p = solve_discrete_lyapunov(closed.T, cost)
    return (p + p.T) / 2.0


def _residuals(closed: np.ndarray, cost: np.ndarray, p: np.ndarray, gamma: float,
               xi0: np.ndarray, radius: float, ellipsoid: np.ndarray,
               kbar: np.ndarray) -> dict[str, float]:
    """Evaluate every sampled-loop certificate with the matrices found (relative values)."""
    norm_p = float(np.linalg.norm(p, 2))
    rho = radius * (1.0 + RADIUS_SLACK)
    # Decay certificate: (Fc / rho)^T Pd (Fc / rho) - Pd = -I gives Fc^T Pd Fc <= rho^2 Pd.
    p_decay = _discrete_lyapunov(closed / rho, np.eye(closed.shape[0]))
    norm_d = float(np.linalg.norm(p_decay, 2))
    invariance = np.block([[ellipsoid, ellipsoid @ closed.T], [closed @ ellipsoid, ellipsoid]])
    return {
        'P >= 0 (cost)': _min_eig(p) / norm_p,
        'discrete cost LMI': _min_eig(p - closed.T @ p @ closed - cost) / (2.0 * norm_p),
        f'decay |z| <= {rho:.6f}': _min_eig(
            rho ** 2 * p_decay - closed.T @ p_decay @ closed) / (2.0 * norm_d),
        'E invariant': _min_eig(invariance) / (2.0 * float(np.linalg.norm(ellipsoid, 2))),
        'x0 in E': 1.0 - float(xi0 @ np.linalg.solve(ellipsoid, xi0)),
    }


def design_sampled_input_bound(
        a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float, x0: np.ndarray,
        v_max: float, rate_hz: float,
        continuous_design: Callable[[float], np.ndarray]) -> tuple[SampledCertificate, float]:
    """
    Return the certificate of the gain with |u| <= v_max certified on the delayed loop.

    ``continuous_design(v)`` returns the continuous input-bound LMI design's K for bound v
    (``lmi.LmiDesigner`` with ``DesignOptions(v_max=v)``). Bisect the largest v <= v_max
    whose gain's sampled-loop certified peak is <= v_max; return (certificate, v).
    """
    def certified(bound: float) -> SampledCertificate | None:
        try:
            cert = certify_sampled(a, b, continuous_design(bound), q, r, x0, rate_hz)
        except IpcLmiError:
            return None
        return cert if cert.peak_input <= v_max * (1.0 + PEAK_TOLERANCE) else None

    best = certified(v_max)
    if best is not None:
        return best, v_max
    low, high = 0.5 * v_max, v_max
    best = certified(low)
    while best is None and low > 1e-3 * v_max:
        high, low = low, 0.5 * low
        best = certified(low)
    if best is None:
        raise DesignInfeasibleError(
            f'no continuous input-bound design gives |u| <= {v_max:g} V certified on the '
            'sampled loop with its delay')
    while high - low > BISECTION_TOLERANCE * v_max:
        middle = 0.5 * (low + high)
        cert = certified(middle)
        if cert is None:
            high = middle
        else:
            low, best = middle, cert
    return best, low


def _sym(matrix: cp.Expression) -> cp.Expression:
    return (matrix + matrix.T) / 2.0
