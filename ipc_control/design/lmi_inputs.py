"""
Validation of LMI design inputs: every check runs before anything is solved.

Each function converts one input once, at the boundary, to a float array of the expected shape
and raises DesignInputError with a message that names the input and says what is wrong.
"""
from __future__ import annotations

from typing import Any

from ipc_lmi.errors import DesignInputError
from ipc_lmi.physical import PhysicalParams
import numpy as np

# Relative tolerance for symmetry and semi-definiteness of Q (entries of order 1e3 in the paper).
SYMMETRY_TOLERANCE = 1.0e-9
PSD_TOLERANCE = 1.0e-10
# A mode counts as uncontrollable (or unobservable) when the smallest singular value of the
# PBH matrix is below this fraction of the data's norm.
PBH_TOLERANCE = 1.0e-9
# Eigenvalues with real part above -this (relative to ||A||) count as unstable or marginal.
MARGINAL_TOLERANCE = 1.0e-9
# Magnitude ranges checked before any arithmetic. Beyond them an input is no quantity of a
# lab-scale plant in SI units, and the LMI data would leave the solver's accuracy or overflow
# (x0 x0^T with an entry of 1e154 is inf; a norm of 1e-300 squared is 0).
MAX_INITIAL_STATE_ENTRY = 1.0e6
MIN_INITIAL_STATE_NORM = 1.0e-6
MAX_WEIGHT = 1.0e12          # largest |Q| entry and R
MIN_R = 1.0e-12              # smallest R
# Physical parameters a design may be made for (SI units): a robot from a 1 g, 1 mm toy to a
# one-tonne, 100 m crane. Outside, the linearisation itself under- or overflows.
PLAUSIBLE_PHYSICAL_RANGES = {
    'cart_mass': (1.0e-3, 1.0e3),          # kg
    'rod_mass': (1.0e-3, 1.0e3),           # kg
    'rod_half_length': (1.0e-3, 1.0e2),    # m
    'motor_alpha': (1.0e-3, 1.0e3),        # N/V
    'motor_beta': (1.0e-3, 1.0e4),         # N s/m
    'gravity': (1.0e-1, 1.0e2),            # m/s^2
}


def as_array(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a float array, or raise DesignInputError naming the input."""
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise DesignInputError(f'{name} must be numeric, got {value!r}') from err


def as_matrix(value: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a finite float array of ``shape``; a vector of n also fits (n, 1)."""
    array = as_array(value, name)
    if array.ndim == 1 and shape[1] == 1 and array.shape[0] == shape[0]:
        array = array.reshape(shape)
    if array.shape != shape:
        raise DesignInputError(f'{name} must have shape {shape}, got {array.shape}')
    if not np.all(np.isfinite(array)):
        raise DesignInputError(f'{name} has non-finite entries')
    return array


def plant_matrices(a: Any, b: Any, name: str = 'A, B') -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of a single-input plant: A square (n, n), B (n, 1)."""
    a_array = as_array(a, f'{name}: A')
    if a_array.ndim != 2 or a_array.shape[0] != a_array.shape[1] or a_array.shape[0] < 1:
        raise DesignInputError(f'{name}: A must be a square matrix, got shape {a_array.shape}')
    n = a_array.shape[0]
    return as_matrix(a_array, f'{name}: A', (n, n)), as_matrix(b, f'{name}: B', (n, 1))


def cost_matrices(q: Any, r: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return Q (n, n) symmetric PSD from its diagonal or full form, and R (1, 1) > 0."""
    q_array = as_array(q, 'Q')
    if q_array.ndim == 1:
        q_matrix = np.diag(as_matrix(q_array, 'Q (diagonal)', (n, 1)).ravel())
    else:
        q_matrix = as_matrix(q_array, 'Q', (n, n))
    largest = float(np.max(np.abs(q_matrix)))
    if largest > MAX_WEIGHT:
        raise DesignInputError(f'Q has an entry of magnitude {largest:.3g}; the plausible '
                               f'range is |Q_ij| <= {MAX_WEIGHT:g}')
    scale = max(1.0, largest)
    if np.max(np.abs(q_matrix - q_matrix.T)) > SYMMETRY_TOLERANCE * scale:
        raise DesignInputError('Q must be symmetric')
    q_matrix = (q_matrix + q_matrix.T) / 2.0
    smallest = float(np.min(np.linalg.eigvalsh(q_matrix)))
    if smallest < -PSD_TOLERANCE * scale:
        raise DesignInputError(
            f'Q must be positive semi-definite; its smallest eigenvalue is {smallest:.4g}')
    r_array = as_array(r, 'R')
    if r_array.size != 1:
        raise DesignInputError(
            f'R must be a scalar or 1x1 (one input), got shape {r_array.shape}')
    r_matrix = as_matrix(r_array.reshape(1, 1), 'R', (1, 1))
    if r_matrix[0, 0] <= 0.0:
        raise DesignInputError(f'R must be positive definite (> 0), got {r_matrix[0, 0]:.4g}')
    if not MIN_R <= r_matrix[0, 0] <= MAX_WEIGHT:
        raise DesignInputError(f'R = {r_matrix[0, 0]:.4g} is outside the plausible range '
                               f'[{MIN_R:g}, {MAX_WEIGHT:g}]')
    return q_matrix, r_matrix


def initial_state(x0: Any, n: int) -> np.ndarray:
    """Return x0 as a finite, non-zero vector of n entries."""
    vector = as_matrix(x0, 'x0', (n, 1)).ravel()
    if not np.any(vector):
        raise DesignInputError('x0 must not be zero: the bound gamma >= x0^T P x0 needs a start')
    largest = float(np.max(np.abs(vector)))
    if largest > MAX_INITIAL_STATE_ENTRY:
        raise DesignInputError(f'x0 has an entry of magnitude {largest:.3g}; the plausible '
                               f'range is |x0_i| <= {MAX_INITIAL_STATE_ENTRY:g}')
    # The largest entry bounds the norm within a factor sqrt(n), so no square is formed here.
    if largest < MIN_INITIAL_STATE_NORM:
        raise DesignInputError(f'x0 is too small (largest entry {largest:.3g}); the plausible '
                               f'range is a norm >= {MIN_INITIAL_STATE_NORM:g}')
    return vector


def check_plausible_params(params: PhysicalParams, what: str = 'physical parameters') -> None:
    """Raise DesignInputError unless every field is inside PLAUSIBLE_PHYSICAL_RANGES."""
    for name, (low, high) in PLAUSIBLE_PHYSICAL_RANGES.items():
        value = getattr(params, name)
        if not low <= value <= high:
            raise DesignInputError(f'{what}: {name} = {value:.4g} is outside the plausible '
                                   f'range [{low:g}, {high:g}]')


def _smallest_singular_value(matrix: np.ndarray) -> float:
    return float(np.linalg.svd(matrix, compute_uv=False)[-1])


def check_stabilisable(a: np.ndarray, b: np.ndarray, name: str = '(A, B)') -> None:
    """PBH test: rank [A - lambda I, B] = n for every eigenvalue with Re(lambda) >= 0."""
    n = a.shape[0]
    scale = max(1.0, float(np.linalg.norm(np.hstack([a, b]))))
    for value in np.linalg.eigvals(a):
        if value.real < -MARGINAL_TOLERANCE * scale:
            continue
        pbh = np.hstack([a - value * np.eye(n), b])
        if _smallest_singular_value(pbh) <= PBH_TOLERANCE * scale:
            raise DesignInputError(
                f'{name} is not stabilisable: the mode at eigenvalue {value:.4g} of A cannot '
                'be moved by the input')


def check_weighted_on_axis(a: np.ndarray, q: np.ndarray) -> None:
    """
    Require that Q weighs every mode of A on the imaginary axis.

    A mode of A with Re(lambda) = 0 that Q does not see costs nothing, so the minimum of gamma
    would leave it where it is: the optimum is not attained by a stabilising gain.
    """
    n = a.shape[0]
    scale = max(1.0, float(np.linalg.norm(a)), float(np.linalg.norm(q)))
    for value in np.linalg.eigvals(a):
        if abs(value.real) > MARGINAL_TOLERANCE * scale:
            continue
        pbh = np.vstack([a - value * np.eye(n), q])
        if _smallest_singular_value(pbh) <= PBH_TOLERANCE * scale:
            raise DesignInputError(
                f'Q gives no weight to the mode of A at eigenvalue {value:.4g} (on the '
                'imaginary axis), so no stabilising optimum exists; weight that state in Q')
