"""
Never trust a solver's word alone: check the returned certificate itself, and polish it.

After every solve the design evaluates each LMI it asked for **with the returned P and K** (in
the paper's coordinates, not the solver's) and takes its smallest eigenvalue, relative to the
size of the terms that make the LMI up, so that round-off of a correct answer reads about 1e-12
and a violated LMI reads negative. The plain problem (no options, one plant) has a known exact
answer, the stabilising solution of the Riccati equation (docs/maths.md section 3); its
answer is polished by Newton's method on that equation (Kleinman's iteration, which converges
quadratically from any stabilising gain), and its distance to SciPy's CARE is reported.
No ROS, no cvxpy here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

from ipc_lmi.errors import SolverFailureError
import numpy as np
from scipy.linalg import solve_continuous_lyapunov

# A certificate LMI counts as holding when its smallest eigenvalue is >= -this, relative to
# the size of its terms. Round-off of a correct certificate is about 1e-12 relative; Clarabel's
# feasibility tolerance (1e-11 .. 1e-8, lmi_problem.SOLVER_TOLERANCES) moves it by about that much.
RESIDUAL_TOLERANCE = 1.0e-7
# Newton (Kleinman) iteration: stop when K changes by less than this relative amount, or when
# the change stops shrinking (round-off reached; quadratic convergence gets there in a few).
POLISH_TOLERANCE = 1.0e-12
POLISH_MAX_STEPS = 30
# The solver's plain-problem answer further than this from the polished one is reported as
# inaccurate (it is still replaced by the polished, checked answer).
SOLVER_ACCURACY_WARNING = 1.0e-4


@dataclass(frozen=True)
class CertificateCheck:
    """The LMIs evaluated with the returned P and K: name -> relative smallest eigenvalue."""

    residuals: dict[str, float]
    loop: str                                  # which loop the certificate speaks about
    care_distance: float | None = None         # plain problem: max_i |K_i - K_care,i| / |..|
    solver_care_distance: float | None = None  # the same for the solver's K, before polishing
    polish_steps: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)

    def worst(self) -> tuple[str, float]:
        """Return the LMI with the smallest relative eigenvalue and that value."""
        name = min(self.residuals, key=lambda key: self.residuals[key])
        return name, self.residuals[name]

    def holds(self, tolerance: float = RESIDUAL_TOLERANCE) -> bool:
        """Return whether every LMI holds to ``tolerance`` (relative)."""
        return self.worst()[1] >= -tolerance


def _relative_min_eigenvalue(matrix: np.ndarray, scale: float) -> float:
    symmetric = (matrix + matrix.T) / 2.0
    return float(np.min(np.linalg.eigvalsh(symmetric))) / max(scale, np.finfo(float).tiny)


def continuous_residuals(plants: Sequence[tuple[np.ndarray, np.ndarray]], q: np.ndarray,
                         r: np.ndarray, x0: np.ndarray, gain: np.ndarray, p: np.ndarray,
                         gamma: float, decay_rate: float = 0.0,
                         v_max: float | None = None) -> dict[str, float]:
    """
    Return the relative smallest eigenvalue of each continuous-time certificate LMI.

    (15) at every plant: ``-(Acl^T P + P Acl + Q + K^T R K) >= 0``; P > 0;
    ``gamma - x0^T P x0 >= 0``; with a decay rate ``-(Acl^T P + P Acl + 2 alpha P) >= 0``;
    with an input bound ``v_max^2 - gamma K P^-1 K^T >= 0`` (|K x| <= v_max on
    ``x^T P x <= gamma``).
    """
    k = gain.reshape(1, -1)
    residuals = {}
    norm_p = float(np.linalg.norm(p, 2))
    residuals['P > 0'] = _relative_min_eigenvalue(p, norm_p)
    for index, (a, b) in enumerate(plants):
        closed = a + b @ k
        lyapunov = closed.T @ p + p @ closed
        cost = q + k.T @ r @ k
        where = 'nominal' if index == 0 else f'vertex {index - 1}'
        scale = 2.0 * float(np.linalg.norm(closed.T @ p, 2)) + float(np.linalg.norm(cost, 2))
        residuals[f'(15) at {where}'] = _relative_min_eigenvalue(-(lyapunov + cost), scale)
        if decay_rate > 0.0:
            decay = lyapunov + 2.0 * decay_rate * p
            scale = 2.0 * float(np.linalg.norm(closed.T @ p, 2)) + 2.0 * decay_rate * norm_p
            residuals[f'decay {decay_rate:g} 1/s at {where}'] = _relative_min_eigenvalue(
                -decay, scale)
    residuals['gamma >= x0^T P x0'] = (gamma - float(x0 @ p @ x0)) / gamma
    if v_max is not None:
        peak_squared = gamma * float(gain @ np.linalg.solve(p, gain))
        residuals[f'|K x| <= {v_max:g} V on the ellipsoid'] = (
            v_max ** 2 - peak_squared) / v_max ** 2
    return residuals


def relative_distance(gain: np.ndarray, reference: np.ndarray) -> float:
    """Return max_i |K_i - Kref_i| / |Kref_i| (entries of Kref near 0 count as 1)."""
    return float(np.max(np.abs(gain - reference) / np.maximum(np.abs(reference), 1e-12)))


def kleinman_polish(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                    gain: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """
    Refine a stabilising gain to the Riccati solution by Newton's method (Kleinman 1968).

    Each step solves ``Acl^T P + P Acl + Q + K^T R K = 0`` for the current K, then sets
    ``K = -R^-1 B^T P``; from a stabilising K every iterate is stabilising and P converges
    quadratically to the stabilising Riccati solution. Returns (K, P, steps).
    """
    k = gain.reshape(1, -1).copy()
    previous = math.inf
    for step in range(1, POLISH_MAX_STEPS + 1):
        closed = a + b @ k
        if np.max(np.linalg.eigvals(closed).real) >= 0.0:
            raise SolverFailureError(
                'cannot polish the solution: its gain does not make A + B K Hurwitz '
                f'(Newton step {step})')
        p = solve_continuous_lyapunov(closed.T, -(q + k.T @ r @ k))
        p = (p + p.T) / 2.0
        new = -np.linalg.solve(r, b.T @ p)
        change = relative_distance(new.ravel(), k.ravel())
        if change >= previous and change < SOLVER_ACCURACY_WARNING:
            break  # round-off: this step did not improve on the last one; keep the last K
        k, previous = new, change
        if change < POLISH_TOLERANCE:
            break
    closed = a + b @ k
    p = solve_continuous_lyapunov(closed.T, -(q + k.T @ r @ k))
    return k.ravel(), (p + p.T) / 2.0, step


def describe(check: CertificateCheck) -> str:
    """Return one line: the worst LMI, its relative eigenvalue, and which loop it covers."""
    name, value = check.worst()
    verdict = 'holds' if check.holds() else 'VIOLATED'
    return (f'certificate {verdict} for the {check.loop}: worst LMI {name}, relative min '
            f'eigenvalue {format_residual(value)} (tolerance -{RESIDUAL_TOLERANCE:.0e})')


def format_residual(value: float) -> str:
    """Return a residual rounded to the digits that reproduce between machines."""
    if abs(value) < 1.0e-6:
        # Round-off and the solver's tolerance live here; their digits differ between CPUs.
        return '0 (|.| < 1e-6)'
    return f'{value:.1e}'
