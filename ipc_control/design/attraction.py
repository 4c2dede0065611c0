"""
A certified region of attraction under saturation, for the loop as it runs.

The loop of ``discrete``: ``xi_(k+1) = F xi_k + G sat(Kbar xi_k)``, ``xi = [x; u_prev]``,
``F = [[Ad, Bd], [0, 0]]``, ``G = [0; 1]``, with ``|u| <= u_max``. The polytopic model of the
saturation (Hu & Lin 2001): if ``|H xi| <= u_max`` on the ellipsoid ``E = {xi^T S^-1 xi <= 1}``
then ``sat(Kbar xi)`` lies in the convex hull of ``Kbar xi`` and ``H xi``, so E is invariant
when it is for both vertex loops. With ``Y = H S`` (free) every condition is an LMI in (S, Y):

    [[rho S, (F S + G Kbar S)^T], [F S + G Kbar S, rho S]] >= 0
    [[rho S, (F S + G Y)^T],      [F S + G Y,      rho S]] >= 0       (rho < 1: contraction)
    [[u_max^2, Y], [Y^T, S]] >= 0                                   (E inside |H xi| <= u_max)
    [[1, beta d^T], [beta d, S]] >= 0                               (beta d in E)

Maximise beta for the direction ``d`` of a tilt from rest: every start inside E (so every tilt
up to beta) returns to upright on the linear model with saturation. The optimum is polished by
re-centred solves and reported floored to 1 mrad, so that it is the same on any machine. It
speaks about the linear sampled model; the robot's own nonlinearity is measured beside it
(``study.reproduction``).
"""
from __future__ import annotations

import math

import cvxpy as cp
from ipc_control.design.gain_check import discretise_zoh
from ipc_control.design.lmi_problem import solve_checked, solved
from ipc_lmi.errors import SolverFailureError
import numpy as np
from scipy.linalg import solve_discrete_lyapunov

# Contraction per step asked of both vertex loops: between the loop's own spectral radius
# and 1, so that the unsaturated vertex is feasible and E is strictly contractive.
CONTRACTION_SHARE = 0.5
# The polish (see certified_tilt) stops when two passes agree this closely (rad); measured:
# passes 2 and 3 agree to 1e-8 (2e-5 for the 6 V design), and 1e-5 relative changes of K move
# the polished tilt by about 1e-6.
POLISHED_AGREEMENT = 5.0e-5
MAX_PASSES = 4
# The reported resolution: the figure is floored to 1 mrad, 20 times the polished agreement.
RESOLUTION_RAD = 1.0e-3
ATTRACTION_LOOP = ('linear model sampled at {rate:g} Hz, zero-order hold, one sample of delay, '
                   'saturation at {u_max:g} V')


def certified_tilt(a: np.ndarray, b: np.ndarray, gain: np.ndarray, u_max: float,
                   rate_hz: float = 200.0) -> float:
    """
    Return the largest tilt from rest certified to recover under saturation (rad).

    The figure is floored to ``RESOLUTION_RAD``: still certified (a smaller tilt lies inside
    the same ellipsoid), and the same on any machine unless the polished optimum lies within
    ``POLISHED_AGREEMENT`` of a multiple of the resolution.
    """
    tilt, _ = certified_ellipsoid(a, b, gain, u_max, rate_hz)
    # round(): the floored multiple printed without binary noise (0.524, not 0.52400000001).
    return round(math.floor(tilt / RESOLUTION_RAD) * RESOLUTION_RAD, 9)


def certified_ellipsoid(a: np.ndarray, b: np.ndarray, gain: np.ndarray, u_max: float,
                        rate_hz: float = 200.0) -> tuple[float, np.ndarray]:
    """
    Return (polished tilt, S): the certified set is ``{xi : xi^T S^-1 xi <= 1}``.

    ``xi = [x, xdot, theta, thetadot, u_prev]``; the certificate is for the linear model
    (the nonlinear one is ``nonlinear_attraction``'s).
    """
    n = a.shape[0]
    ad, bd = discretise_zoh(a, b, rate_hz)
    f = np.zeros((n + 1, n + 1))
    f[:n, :n] = ad
    f[:n, n:] = bd
    g = np.zeros((n + 1, 1))
    g[n, 0] = 1.0
    kbar = np.append(np.asarray(gain, dtype=float), 0.0).reshape(1, -1)
    closed = f + g @ kbar
    radius = float(np.max(np.abs(np.linalg.eigvals(closed))))
    rho = radius + CONTRACTION_SHARE * (1.0 - radius)
    d = np.zeros((n + 1, 1))
    d[2, 0] = 1.0
    # First solver coordinates xi = T z with T = Pl^(-1/2), Pl the loop's own Lyapunov matrix
    # (Fc^T Pl Fc - Pl = -I). Every LMI is invariant under a congruence, only the conditioning
    # changes: from Pl alone Clarabel stops short ('optimal_inaccurate', the tilt 1 % low and
    # 1e-3 apart between CPUs), so each later pass re-centres on the ellipsoid just found
    # (T = S^(1/2) / beta: there S = I) and solves again, until two passes agree.
    lyapunov = solve_discrete_lyapunov(closed.T, np.eye(n + 1))
    to_xi = _inverse_root(lyapunov)
    tilt = -math.inf
    for _ in range(MAX_PASSES):
        previous = tilt
        tilt, s_xi = _solve_in(to_xi, f, g, kbar, d, rho, u_max)
        if abs(tilt - previous) <= POLISHED_AGREEMENT:
            break
        to_xi = _root(s_xi) / tilt
    else:
        raise SolverFailureError(
            f'region of attraction: the polished passes still differ by {abs(tilt - previous):.1e}'
            f' rad (> {POLISHED_AGREEMENT:g}): the figure would depend on the machine')
    return tilt, s_xi


def _solve_in(to_xi: np.ndarray, f: np.ndarray, g: np.ndarray, kbar: np.ndarray,
              d: np.ndarray, rho: float, u_max: float) -> tuple[float, np.ndarray]:
    """Solve in the coordinates xi = to_xi z; return the checked tilt and S in xi."""
    from_xi = np.linalg.inv(to_xi)
    f_z, g_z, kbar_z, d_z = from_xi @ f @ to_xi, from_xi @ g, kbar @ to_xi, from_xi @ d
    size = f.shape[0]
    s = cp.Variable((size, size), symmetric=True)
    y = cp.Variable((1, size))
    beta = cp.Variable()
    constraints = []
    for m in (f_z @ s + g_z @ kbar_z @ s, f_z @ s + g_z @ y):
        constraints.append(_sym(cp.bmat([[rho * s, m.T], [m, rho * s]])) >> 0)
    constraints += [
        _sym(cp.bmat([[np.array([[u_max ** 2]]), y], [y.T, s]])) >> 0,
        _sym(cp.bmat([[np.eye(1), beta * d_z.T], [beta * d_z, s]])) >> 0,
    ]
    problem = cp.Problem(cp.Maximize(beta), constraints)
    solve_checked(problem, 'region of attraction')
    s_value = s.value
    if s_value is None:
        raise SolverFailureError(f'region of attraction: solver status {problem.status!r}')
    tilt = _checked(f_z, g_z, kbar_z, s_value, solved(y, 'region of attraction'),
                    float(solved(beta, 'region of attraction')), rho, u_max, d_z)
    s_z = (s_value + s_value.T) / 2.0
    return tilt, to_xi @ s_z @ to_xi.T


def _root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(values)) @ vectors.T


def _inverse_root(matrix: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors / np.sqrt(values)) @ vectors.T


def _checked(f: np.ndarray, g: np.ndarray, kbar: np.ndarray, s: np.ndarray, y: np.ndarray,
             beta: float, rho: float, u_max: float, d: np.ndarray) -> float:
    """Check the certificate with the returned S, Y; return the tilt it certifies."""
    s = (s + s.T) / 2.0
    if np.min(np.linalg.eigvalsh(s)) <= 0.0:
        raise SolverFailureError('region of attraction: singular certificate')
    norm = float(np.linalg.norm(s, 2))
    for m in (f @ s + g @ kbar @ s, f @ s + g @ y):
        block = np.block([[rho * s, m.T], [m, rho * s]])
        if np.min(np.linalg.eigvalsh((block + block.T) / 2.0)) < -1.0e-7 * norm:
            raise SolverFailureError('region of attraction: invariance LMI does not hold '
                                     'with the returned S (inaccurate answer)')
    # |H xi| <= u_max on E: H S H^T <= u_max^2 with H = Y S^-1, i.e. Y S^-1 Y^T.
    if float((y @ np.linalg.solve(s, y.T))[0, 0]) > u_max ** 2 * (1.0 + 1.0e-6):
        raise SolverFailureError('region of attraction: E leaves the linear region of H')
    # The tilt actually inside E along the direction: 1 / sqrt(d^T S^-1 d), no solver word.
    inside = 1.0 / math.sqrt(float((d.T @ np.linalg.solve(s, d))[0, 0]))
    return min(beta, inside)


def _sym(matrix: cp.Expression) -> cp.Expression:
    return (matrix + matrix.T) / 2.0
