"""
A region of attraction certified for the nonlinear robot, with saturation and one-sample delay.

The loop as it runs (docs/maths.md section 9): at each sample ``t_k`` the controller reads
``x_k`` and computes ``u_k = sat(K x_k)``, applied from ``t_(k+1)`` for one period ``T``
(zero-order hold, one sample of delay); between samples the cart-pendulum follows its
nonlinear equations. The sampled state is ``z_k = [x_k, u_(k-1)]``, ``u_(k-1)`` the command
held over ``[t_k, t_(k+1)]``. Between samples the hybrid state is ``zeta = [x, v, w]`` (v the
held command, w the pending one), flowing by ``xdot = f(x, v)``; at a sample ``v <- w``,
``w <- sat(K x)``.

Three ingredients, each exact on a set the certificate then proves the motion never leaves:

1. **Quasi-LPV form of the equations.** With ``s = sin(theta) = sigma(theta) theta``,
   ``s thetadot^2 = q thetadot`` (``q = s thetadot``) and ``D = J (M + m) - (m l cos)^2``,
   ``f(x, v) = A(p) x + B(p) v`` exactly, ``p = (1/D, cos/D, cos sigma/D, sigma/D, q/D,
   cos q/D)``; for ``|theta| <= theta_max``, ``|thetadot| <= thetadot_max`` each entry of p
   lies in an interval (the functions are monotone in |theta|), so ``(A, B)`` is in the box's
   image: affine in p, 2^6 vertices.
2. **Saturation** (Hu & Lin): ``sat(K x) in co{K x, H z}`` wherever ``|H z| <= u_max``.
3. **A time-varying quadratic function** over the period, ``V(tau, zeta) = zeta^T P(tau)
   zeta``, ``P(tau) = P0 + tau/T (PT - P0)``, and ``V5(z) = z^T P5 z`` at the samples:

       flow:   (PT - P0)/T + He(P(tau) Acal_i) <= 0     at tau in {0, T}, every vertex i
       jump:   R_j^T P0 R_j <= P5  (j: K and H),   Pi^T P5 Pi <= rho PT
       region: |theta| <= theta_max, |thetadot| <= thetadot_max, |x| <= x_max on
               {V(tau, .) <= 1} at tau in {0, T};  |H z| <= u_max and |u_prev| <= u_max on
               {V5 <= 1}

   ``d/dt V`` is multi-affine in (tau, p), so its sign at the vertices of the box holds on
   the whole box. Hence from ``V5(z_0) <= 1``: V does not increase between samples, the motion
   stays in the slab (so the LPV form and the Hu-Lin polytope hold), and ``V5(z_(k+1)) <= rho
   V5(z_k)``: the state converges, never reaching the controller's limits or the rail.

For fixed ``H``, ``rho``, ``theta_max``, ``thetadot_max`` every condition is an LMI in
(P0, PT, P5); the tilt from rest ``1/sqrt(P5[2, 2])`` is maximised. The slab is searched on a
grid with ``H = 0.5 K``; at the best slab H and P are improved by alternating the two convex
steps of the bilinear jump condition (H free with P0 fixed, then P free with H fixed); rho is
chosen by bisection: the fastest contraction whose tilt keeps ``RHO_TILT_SHARE`` of the best.
Every answer is checked with the matrices found (each LMI's smallest eigenvalue >= 0 in the
solver's units, no solver word) before it is kept.
"""
from __future__ import annotations

from dataclasses import dataclass
import itertools
import math
from typing import Any, Callable, Iterable

import cvxpy as cp
from ipc_control.design.lmi_problem import solve_checked
from ipc_lmi.errors import SolverFailureError
from ipc_lmi.physical import PhysicalParams
import numpy as np

STATES = ('x', 'xdot', 'theta', 'thetadot', 'u_prev')
METHOD = ('quasi-LPV polytope of the nonlinear equations over |theta| <= theta_max, '
          '|thetadot| <= thetadot_max (2^6 vertices); Hu-Lin saturation polytope; '
          'time-varying quadratic Lyapunov function over the hold period with one sample of '
          'delay; contraction rho per sample chosen by bisection')
# Margin of every LMI in the solve (times the identity, in the solver's units), so that the
# check with the returned matrices finds them >= 0 outright despite the solver's tolerance.
MARGIN = 1.0e-5
RHO_TILT_SHARE = 0.99      # rho: the fastest contraction keeping 99 % of the best tilt
RHO_BISECTIONS = 6
RHO_FLOOR = 0.98           # below the loop's own contraction (0.9941^2 for the paper's gain)
RHO_NEAR_ONE = 1.0 - 1.0e-6
H_SHARE = 0.5              # first saturation vertex H = 0.5 K, then improved by alternation
ALTERNATIONS = 2
THETA_SHARES = (0.2, 0.4, 0.6, 0.8, 0.9)  # of the controller's theta_limit
THETADOT_MAX = (2.0, 4.0, 8.0)            # rad/s
SCALE = (0.5, 1.0, 0.3, 2.0, 10.0)        # solver units of z (m, m/s, rad, rad/s, V)
RESOLUTION_RAD = 1.0e-3


@dataclass(frozen=True)
class NonlinearRegion:
    """A certified set {z : z^T P z <= level}, z = [x, xdot, theta, thetadot, u_prev]."""

    P: np.ndarray
    level: float
    tilt: float               # largest tilt from rest inside it (rad, floored to 1 mrad)
    theta_max: float
    thetadot_max: float
    x_max: float
    contraction: float        # rho: V5 shrinks at least by this factor per sample
    h_share: float            # unused (H is free after the alternation): nan
    worst_residual: float     # smallest scaled eigenvalue of every LMI (>= 0)
    limit: str                # what bounds the tilt
    H: np.ndarray             # the saturation vertex row, u = H z (1 x 5)
    P_hold: tuple[np.ndarray, np.ndarray]  # P(0), P(T) over [x, v, w] (6 x 6)

    def document(self, digits: int = 10) -> dict[str, object]:
        """Return the gain file's ``region_of_attraction`` entry."""
        def fig(value: float) -> float:
            return float(f'{value:.{digits}g}')
        return {
            'states': list(STATES),
            'P': [[fig(v) for v in row] for row in self.P],
            'level': self.level,
            'theta_max': fig(self.theta_max),
            'thetadot_max': fig(self.thetadot_max),
            'x_max': fig(self.x_max),
            'tilt_from_rest': self.tilt,
            'contraction_per_sample': fig(self.contraction),
            'saturation_H': [fig(v) for v in self.H],
            'P_hold': {'states': ['x', 'xdot', 'theta', 'thetadot', 'u_applied', 'u_pending'],
                       'tau_0': [[fig(v) for v in row] for row in self.P_hold[0]],
                       'tau_T': [[fig(v) for v in row] for row in self.P_hold[1]]},
            'limited_by': self.limit,
            'method': METHOD,
            'model': ('nonlinear cart-pendulum equations (config/physical.yaml), sampled at '
                      'the control rate, zero-order hold, one sample of delay, saturation'),
        }


def _scheduling_box(params: PhysicalParams, theta_max: float,
                    thetadot_max: float) -> list[tuple[float, float]]:
    """Intervals of p = (1/D, c/D, c sigma/D, sigma/D, q/D, c q/D) on the slab."""
    m, l, big_m = params.rod_mass, params.rod_half_length, params.cart_mass
    j = params.rod_inertia_about_pivot
    c_min, s_max = math.cos(theta_max), math.sin(theta_max)
    sigma_min = s_max / theta_max
    d_min = j * (big_m + m) - (m * l) ** 2
    d_max = j * (big_m + m) - (m * l * c_min) ** 2
    q_max = s_max * thetadot_max / d_min
    return [(1.0 / d_max, 1.0 / d_min), (c_min / d_max, 1.0 / d_min),
            (c_min * sigma_min / d_max, 1.0 / d_min), (sigma_min / d_max, 1.0 / d_min),
            (-q_max, q_max), (-q_max, q_max)]


def lpv_matrices(params: PhysicalParams, p: Iterable[float]) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of the quasi-LPV form at scheduling values ``p`` (module docstring)."""
    a_, b_, e_, h_, r_, t_ = p
    m, l, big_m = params.rod_mass, params.rod_half_length, params.cart_mass
    alpha, beta, g = params.motor_alpha, params.motor_beta, params.gravity
    j = params.rod_inertia_about_pivot
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1, 1], a[1, 2], a[1, 3] = -j * beta * a_, -(m * l) ** 2 * g * e_, j * m * l * r_
    a[3, 1], a[3, 2], a[3, 3] = m * l * beta * b_, (big_m + m) * m * g * l * h_, -(m * l) ** 2 * t_
    b = np.array([[0.0], [j * alpha * a_], [0.0], [-m * l * alpha * b_]])
    return a, b


@dataclass(frozen=True)
class _Setting:
    theta_max: float
    thetadot_max: float
    h_share: float
    rho: float


class _Problem:
    """The LMIs for one gain, loop and slab; solved for a tilt at given (H, rho)."""

    def __init__(self, params: PhysicalParams, gain: np.ndarray, u_max: float, rate_hz: float,
                 x_max: float, scale: np.ndarray) -> None:
        self.params, self.gain, self.u_max = params, np.asarray(gain, float), u_max
        self.period, self.x_max = 1.0 / rate_hz, x_max
        # Solver coordinates z = diag(scale) y: entries of P of order 1.
        self.scale5 = np.asarray(scale, float)
        self.scale6 = np.append(self.scale5, self.scale5[-1])

    def blocks(self, setting: _Setting) -> dict[str, Any]:
        """Return the constant matrices of the LMIs (scaled) for one setting."""
        n = 4
        k = self.gain.reshape(1, n)
        h = setting.h_share * k
        flows = []
        box = _scheduling_box(self.params, setting.theta_max, setting.thetadot_max)
        d6 = np.diag(self.scale6)
        d6i = np.diag(1.0 / self.scale6)
        for corner in itertools.product(*box):
            a, b = lpv_matrices(self.params, corner)
            cal = np.zeros((6, 6))
            cal[:4, :4], cal[:4, 4:5] = a, b
            flows.append(d6i @ cal @ d6)
        jumps = []
        for row in (k, h):
            r = np.zeros((6, 5))
            r[:5, :5] = np.eye(5)
            r[5, :4] = row
            jumps.append(np.diag(1.0 / self.scale6) @ r @ np.diag(self.scale5))
        pi = np.zeros((5, 6))
        pi[:4, :4] = np.eye(4)
        pi[4, 5] = 1.0
        pi = np.diag(1.0 / self.scale5) @ pi @ d6
        h5 = np.append(h, 0.0).reshape(1, 5) @ np.diag(self.scale5)
        return {'flows': flows, 'jumps': jumps, 'pi': pi, 'h5': h5}

    def _rows(self, setting: _Setting) -> list[tuple[np.ndarray, float, str]]:
        """Region rows e (scaled, for zeta) and bounds."""
        rows = []
        for index, bound in ((2, setting.theta_max), (3, setting.thetadot_max),
                             (0, self.x_max)):
            e = np.zeros(6)
            e[index] = self.scale6[index]
            rows.append((e, bound, ('theta', 'thetadot', 'x')[(2, 3, 0).index(index)]))
        return rows

    def solve(self, setting: _Setting, h_row: np.ndarray | None = None,
              p0_fixed: np.ndarray | None = None
              ) -> tuple[float, dict[str, Any]] | None:
        """
        Return (tilt, scaled matrices) or None if infeasible.

        Two convex steps of one bilinear problem: with ``H`` fixed (``h_row``, scaled; default
        ``h_share K``) the variables are P0, PT, P5; with ``p0_fixed`` they are PT, P5 and H.
        """
        mats = self.blocks(setting)
        if h_row is not None:
            mats['h5'] = h_row
            mats['jumps'][1] = self._jump(h_row)
        p0: Any = cp.Variable((6, 6), symmetric=True) if p0_fixed is None else p0_fixed
        pt = cp.Variable((6, 6), symmetric=True)
        p5 = cp.Variable((5, 5), symmetric=True)
        h_var = cp.Variable((1, 5)) if p0_fixed is not None else None
        eye6, eye5 = MARGIN * np.eye(6), MARGIN * np.eye(5)
        cons = []
        rate = (pt - p0) / self.period
        for cal in mats['flows']:
            for p in (p0, pt):
                cons.append(_sym(-(rate + cal.T @ p + p @ cal)) >> eye6)
        cons.append(_sym(p5 - mats['jumps'][0].T @ p0 @ mats['jumps'][0]) >> eye5)
        if h_var is None:
            r = mats['jumps'][1]
            cons.append(_sym(p5 - r.T @ p0 @ r) >> eye5)
            row: Any = mats['h5']
        else:
            # P5 - R_H^T P0 R_H >= 0 by a Schur complement, R_H = [I5 (scaled); H]
            r_h = cp.vstack([cp.Constant(self._jump(np.zeros((1, 5)))[:5, :]),
                             h_var / self.scale6[5]])
            cons.append(_sym(cp.bmat([[p5 - eye5, r_h.T @ p0], [p0 @ r_h, p0]])) >> 0)
            row = h_var
        cons.append(_sym(setting.rho * pt - mats['pi'].T @ p5 @ mats['pi']) >> eye6)
        for e, bound, _ in self._rows(setting):
            for p in (p0, pt):
                cons.append(_sym(cp.bmat([[np.array([[bound ** 2]]), e.reshape(1, 6)],
                                          [e.reshape(6, 1), p]])) >> MARGIN * np.eye(7))
        cons.append(_sym(cp.bmat([[np.array([[self.u_max ** 2]]), row], [row.T, p5]]))
                    >> MARGIN * np.eye(6))
        problem = cp.Problem(cp.Minimize(p5[2, 2]), cons)
        try:
            solve_checked(problem, 'nonlinear region of attraction')
        except SolverFailureError:
            return None
        if problem.status not in ('optimal', 'optimal_inaccurate') or p5.value is None:
            return None
        values: dict[str, Any] = {'P0': p0 if p0_fixed is not None else p0.value,
                                  'PT': pt.value, 'P5': p5.value}
        h_found: Any = mats['h5'] if h_var is None else h_var.value
        mats['h5'], mats['jumps'][1] = h_found, self._jump(h_found)
        residual = self.check(setting, mats, values)
        tilt = float(self.scale5[2] / math.sqrt(float(values['P5'][2, 2])))
        return tilt, {**values, 'H': h_found, 'residual': np.array(residual)}

    def _jump(self, h_row: np.ndarray) -> np.ndarray:
        """R = [I5; H] in scaled coordinates for a scaled H row (1 x 5)."""
        r = np.zeros((6, 5))
        r[:5, :5] = np.diag(self.scale5) / self.scale6[:5, None]
        r[5, :] = np.asarray(h_row, float).reshape(5) / self.scale6[5]
        return r

    def check(self, setting: _Setting, mats: dict[str, Any], values: dict[str, Any]) -> float:
        """Smallest eigenvalue over every LMI with the returned matrices (scaled)."""
        p0, pt, p5 = ((values[k] + values[k].T) / 2.0 for k in ('P0', 'PT', 'P5'))
        worst = math.inf

        def low(matrix: np.ndarray) -> float:
            return float(np.min(np.linalg.eigvalsh((matrix + matrix.T) / 2.0)))
        rate = (pt - p0) / self.period
        for cal in mats['flows']:
            for p in (p0, pt):
                worst = min(worst, low(-(rate + cal.T @ p + p @ cal)))
        for r in mats['jumps']:
            worst = min(worst, low(p5 - r.T @ p0 @ r))
        worst = min(worst, low(setting.rho * pt - mats['pi'].T @ p5 @ mats['pi']))
        for e, bound, _ in self._rows(setting):
            for p in (p0, pt):
                worst = min(worst, low(np.block([[np.array([[bound ** 2]]), e.reshape(1, 6)],
                                                 [e.reshape(6, 1), p]])))
        row = mats['h5']
        worst = min(worst, low(np.block([[np.array([[self.u_max ** 2]]), row], [row.T, p5]])))
        return worst


def _sym(matrix: cp.Expression) -> cp.Expression:
    return (matrix + matrix.T) / 2.0


def _best(problem: _Problem, setting: _Setting, h_row: np.ndarray | None = None
          ) -> tuple[float, dict[str, Any]] | None:
    """Solve at ``setting`` and alternate (H step, P step); the best checked answer."""
    found = problem.solve(setting, h_row=h_row)
    best = found if found is not None and float(found[1]['residual']) >= 0.0 else None
    for _ in range(ALTERNATIONS):
        if found is None:
            break
        step = problem.solve(setting, p0_fixed=found[1]['P0'])
        if step is None:
            break
        found = problem.solve(setting, h_row=step[1]['H'])
        if found is None:
            break
        if float(found[1]['residual']) >= 0.0 and (best is None or found[0] > best[0]):
            best = found
    return best


def certify_nonlinear(params: PhysicalParams, gain: np.ndarray, u_max: float,
                      rate_hz: float, theta_limit: float, x_limit: float,
                      progress: Callable[[str], None] = lambda line: None) -> NonlinearRegion:
    """
    Return the certified region of the gain on the nonlinear loop (module docstring).

    ``x_limit`` is the smaller of the controller's x limit and the rail's stop. Raises
    SolverFailureError when no grid point gives a checked certificate.
    """
    problem = _Problem(params, gain, u_max, rate_hz, x_limit, np.array(SCALE))
    candidates = []
    for share, thetadot_max in itertools.product(THETA_SHARES, THETADOT_MAX):
        setting = _Setting(share * theta_limit, thetadot_max, H_SHARE, RHO_NEAR_ONE)
        found = problem.solve(setting)
        if found is not None and float(found[1]['residual']) >= 0.0:
            candidates.append((found[0], setting))
            progress(f'theta_max {setting.theta_max:.3f}, thetadot_max {thetadot_max:g}: '
                     f'tilt {found[0]:.4f}')
    if not candidates:
        raise SolverFailureError('nonlinear region of attraction: no slab gave a checked '
                                 'certificate')
    setting = max(candidates, key=lambda item: item[0])[1]
    best = _best(problem, setting)
    if best is None:
        raise SolverFailureError('nonlinear region of attraction: the alternation lost the '
                                 'certificate')
    h_row = best[1]['H']
    target = RHO_TILT_SHARE * best[0]
    # Bisect log(1 - rho) for the fastest contraction whose tilt keeps RHO_TILT_SHARE.
    low, high = math.log(1.0 - RHO_NEAR_ONE), math.log(1.0 - RHO_FLOOR)
    chosen = (RHO_NEAR_ONE, best)
    for _ in range(RHO_BISECTIONS):
        middle = 0.5 * (low + high)
        rho = 1.0 - math.exp(middle)
        found = problem.solve(_Setting(setting.theta_max, setting.thetadot_max, H_SHARE, rho),
                              h_row=h_row)
        if found is not None and float(found[1]['residual']) >= 0.0 and found[0] >= target:
            chosen, low = (rho, found), middle
        else:
            high = middle
        progress(f'rho {rho:.6f}: {"kept" if low == middle else "lost"} the tilt')
    rho, (tilt, values) = chosen
    d5 = np.diag(1.0 / np.array(SCALE))
    p5 = d5 @ ((values['P5'] + values['P5'].T) / 2.0) @ d5
    limit = _limit(problem, setting, values)
    return NonlinearRegion(
        P=p5, level=1.0, tilt=round(math.floor(tilt / RESOLUTION_RAD) * RESOLUTION_RAD, 9),
        theta_max=setting.theta_max, thetadot_max=setting.thetadot_max, x_max=x_limit,
        contraction=rho, h_share=float('nan'), worst_residual=float(values['residual']),
        limit=limit, H=(np.asarray(values['H']).reshape(5) / np.array(SCALE)),
        P_hold=tuple(np.diag(1.0 / problem.scale6) @ ((values[k] + values[k].T) / 2.0)
                     @ np.diag(1.0 / problem.scale6) for k in ('P0', 'PT')))


def _limit(problem: _Problem, setting: _Setting, values: dict[str, Any]) -> str:
    """Name the bound the certified set touches (the region rows and the saturation)."""
    touching = []
    for e, bound, name in problem._rows(setting):
        for key in ('P0', 'PT'):
            extent = math.sqrt(float(e @ np.linalg.solve(values[key], e)))
            if extent >= 0.98 * bound:
                touching.append(f'{name} <= {bound:g}')
                break
    return ('the slab of the polytopic model: ' + ', '.join(touching) if touching
            else 'saturation and balance (no slab bound active)')


def verify_document(params: PhysicalParams, gain: np.ndarray, document: dict[str, Any],
                    u_max: float, rate_hz: float) -> float:
    """
    Re-check a stored ``region_of_attraction`` from its own numbers; return the worst LMI.

    Every LMI of the module docstring is rebuilt from the document (P, P_hold, saturation_H,
    the slab, the contraction) and this gain; the smallest eigenvalue over all of them (in
    the solver's units) is returned: >= 0 means the stored certificate holds.
    """
    problem = _Problem(params, gain, u_max, rate_hz, float(document['x_max']), np.array(SCALE))
    setting = _Setting(float(document['theta_max']), float(document['thetadot_max']), H_SHARE,
                       float(document['contraction_per_sample']))
    d5, d6 = np.diag(SCALE), np.diag(problem.scale6)
    hold = document['P_hold']
    values = {'P5': d5 @ np.array(document['P']) @ d5 / float(document['level']),
              'P0': d6 @ np.array(hold['tau_0']) @ d6, 'PT': d6 @ np.array(hold['tau_T']) @ d6}
    mats = problem.blocks(setting)
    h_row = np.array(document['saturation_H'], dtype=float).reshape(1, 5) @ d5
    mats['h5'], mats['jumps'][1] = h_row, problem._jump(h_row)
    return problem.check(setting, mats, values)
