"""
The gain service's design inputs, checked and converted once. No ROS in here.

A :class:`DesignRequest` is built from the values of the gain service's parameters (a mapping
of parameter names to plain Python values, as rclpy holds them). Every check names the
parameter and says what is wrong, before anything is solved. ``options_key`` tells whether two
requests can share one DPP problem (only ``q``, ``q_full``, ``r`` and ``x0`` differ) or need a
new one.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

from ipc_control.design.lmi import DesignOptions, vertices_from_ranges
from ipc_control.design.lmi_inputs import MAX_WEIGHT, MIN_INITIAL_STATE_NORM, MIN_R
from ipc_lmi.contract import N_STATES
from ipc_lmi.errors import DesignInputError
from ipc_lmi.physical import PhysicalParams
import numpy as np

# Parameters of the robust polytope: robust_<field> = [low, high] factors on a PhysicalParams
# field; an empty list leaves that field at its nominal value.
ROBUST_PREFIX = 'robust_'
ROBUST_FIELDS = ('cart_mass', 'rod_mass', 'rod_half_length', 'motor_alpha', 'motor_beta')
ROBUST_PARAMETERS = tuple(ROBUST_PREFIX + name for name in ROBUST_FIELDS)
COST_PARAMETERS = ('q', 'q_full', 'r', 'x0')
OPTION_PARAMETERS = ('decay_rate', 'v_max_bound', *ROBUST_PARAMETERS)
DESIGN_PARAMETERS = COST_PARAMETERS + OPTION_PARAMETERS
# A robust box wider than a factor of 10 either way is no longer a tolerance on this robot,
# and far beyond it the linearisation over- or underflows (a 1e-300 m rod).
MIN_ROBUST_FACTOR = 0.1
MAX_ROBUST_FACTOR = 10.0
# Plausible x0 for this robot, [x (m), xdot (m/s), theta (rad), thetadot (rad/s)]: a start the
# linear design describes at all (theta within a quarter turn of upright; speeds a 12 V motor
# and a falling rod reach; see docs/reliability.md).
X0_LIMITS = (10.0, 10.0, math.pi / 2.0, 50.0)


def _doubles(name: str, value: Any, length: int | None) -> tuple[float, ...]:
    """Return a list parameter as floats; ints, wrong lengths and non-finite entries fail."""
    if not isinstance(value, (list, tuple)) and not hasattr(value, 'tolist'):
        raise DesignInputError(f'{name} must be a list of doubles, got {value!r}')
    items = value.tolist() if hasattr(value, 'tolist') else list(value)
    if length is not None and len(items) != length:
        raise DesignInputError(f'{name} must have {length} entries, got {len(items)}')
    for item in items:
        if isinstance(item, bool) or not isinstance(item, float):
            raise DesignInputError(
                f'{name} must hold doubles (write 1.0, not 1), got {item!r} in {items}')
        if not math.isfinite(item):
            raise DesignInputError(f'{name} has a non-finite entry: {items}')
    return tuple(items)


def _double(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, float):
        raise DesignInputError(f'{name} must be a double (write 1.0, not 1), got {value!r}')
    if not math.isfinite(value):
        raise DesignInputError(f'{name} must be finite, got {value!r}')
    return value


def _fmt(values: tuple[float, ...]) -> str:
    return '[' + ', '.join(f'{v:g}' for v in values) + ']'


@dataclass(frozen=True)
class DesignRequest:
    """Checked inputs of one gain design."""

    q: tuple[float, ...]          # 4 diagonal entries of Q
    q_full: tuple[float, ...]     # 16 entries (row-major) of a full Q, or () for unused
    r: float
    x0: tuple[float, ...]
    decay_rate: float
    v_max_bound: float            # 0 = no input bound
    robust: tuple[tuple[str, float, float], ...]  # (field, low, high) factors

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> DesignRequest:
        """Check every design parameter of ``values``; raise DesignInputError naming one."""
        robust = []
        for field_name in ROBUST_FIELDS:
            bounds = check_robust(ROBUST_PREFIX + field_name, values[ROBUST_PREFIX + field_name])
            if bounds is not None:
                robust.append((field_name, *bounds))
        return cls(check_q(values['q']), check_q_full(values['q_full']), check_r(values['r']),
                   check_x0(values['x0']), check_decay_rate(values['decay_rate']),
                   check_v_max_bound(values['v_max_bound']), tuple(robust))

    @property
    def q_matrix(self) -> np.ndarray:
        """Return Q as the designer takes it: (4,) diagonal, or (4, 4) when q_full is set."""
        if self.q_full:
            return np.array(self.q_full).reshape(N_STATES, N_STATES)
        return np.array(self.q)

    def options_key(self) -> tuple[object, ...]:
        """Return what fixes the DPP problem's structure: equal keys share one designer."""
        return (self.decay_rate, self.v_max_bound, self.robust)

    def options(self, params: PhysicalParams) -> DesignOptions:
        """Return the LMI design options, the polytope built around ``params``."""
        vertices: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
        if self.robust:
            ranges = {name: (low, high) for name, low, high in self.robust}
            vertices = tuple(vertices_from_ranges(params, ranges))
        return DesignOptions(decay_rate=self.decay_rate,
                             v_max=self.v_max_bound if self.v_max_bound > 0.0 else None,
                             vertices=vertices)

    def describe(self) -> str:
        """Return a one-line summary for logs and rejection reasons."""
        parts = [f'q={_fmt(self.q)}']
        if self.q_full:
            parts.append(f'q_full={_fmt(self.q_full)}')
        parts += [f'r={self.r:g}', f'x0={_fmt(self.x0)}', f'decay_rate={self.decay_rate:g}',
                  f'v_max_bound={self.v_max_bound:g}']
        parts += [f'{ROBUST_PREFIX}{name}=[{low:g}, {high:g}]' for name, low, high in self.robust]
        return ', '.join(parts)


def _is_empty(value: Any) -> bool:
    """
    Return True for "unused": an empty list of any element type, or no value at all.

    ``[]`` has no type of its own (rclpy calls it a byte array), and a parameters file with
    ``[]`` leaves the parameter without a value (None).
    """
    if value is None:
        return True
    if isinstance(value, str):
        return False  # '' is a string, not an empty list: refused as not a list of doubles
    try:
        return len(value) == 0
    except TypeError:
        return False


# -- one check per design input: the gain service's parameters and the design config's fields
# (design/config.py) both go through these, so a value is refused with the same range and the
# same words wherever it is given. "Off" is spelled one way: 0 for a number, [] for a list.
def check_q(value: Any) -> tuple[float, ...]:
    """Return the diagonal of Q: 4 doubles >= 0, not all zero, within MAX_WEIGHT."""
    q = _doubles('q', value, N_STATES)
    if any(entry < 0.0 for entry in q):
        raise DesignInputError(f'q must have entries >= 0, got {_fmt(q)}')
    if not any(q):
        raise DesignInputError('q is all zeros: Q would not weigh any state')
    if max(q) > MAX_WEIGHT:
        raise DesignInputError(f'q = {_fmt(q)} is outside the plausible range '
                               f'0..{MAX_WEIGHT:g}')
    return q


def check_q_full(value: Any) -> tuple[float, ...]:
    """Return a full Q row-major (16 doubles), or () for off ([])."""
    if _is_empty(value):
        return ()
    q_full = _doubles('q_full', value, N_STATES * N_STATES)
    matrix = np.array(q_full).reshape(N_STATES, N_STATES)
    if not np.any(matrix):
        raise DesignInputError('q_full is all zeros: Q would not weigh any state')
    if np.any(np.diag(matrix) < 0.0):
        raise DesignInputError(f'q_full has negative diagonal entries: {np.diag(matrix)}')
    return q_full


def check_r(value: Any) -> float:
    """Return R: a double > 0 within MIN_R..MAX_WEIGHT."""
    r = _double('r', value)
    if r <= 0.0:
        raise DesignInputError(f'r must be > 0 (R positive definite), got {r:g}')
    if not MIN_R <= r <= MAX_WEIGHT:
        raise DesignInputError(f'r = {r:g} is outside the plausible range '
                               f'{MIN_R:g}..{MAX_WEIGHT:g}')
    return r


def check_x0(value: Any) -> tuple[float, ...]:
    """Return x0: 4 doubles, not all zero, each within X0_LIMITS."""
    x0 = _doubles('x0', value, N_STATES)
    if not any(x0):
        raise DesignInputError('x0 must not be all zeros: gamma bounds the cost from x0')
    if max(abs(entry) for entry in x0) < MIN_INITIAL_STATE_NORM:
        raise DesignInputError(f'x0 = {_fmt(x0)} is too small: the plausible range is a '
                               f'largest entry >= {MIN_INITIAL_STATE_NORM:g}')
    for index, (entry, limit) in enumerate(zip(x0, X0_LIMITS)):
        if abs(entry) > limit:
            raise DesignInputError(
                f'x0 entry {index} = {entry:g} is outside the plausible range '
                f'|x0| <= {_fmt(X0_LIMITS)} (m, m/s, rad, rad/s)')
    return x0


def check_decay_rate(value: Any) -> float:
    """Return the decay rate (1/s): a double >= 0 (0 = off)."""
    decay_rate = _double('decay_rate', value)
    if decay_rate < 0.0:
        raise DesignInputError(f'decay_rate must be >= 0 1/s, got {decay_rate:g}')
    return decay_rate


def check_v_max_bound(value: Any) -> float:
    """Return the input bound (V): a double >= 0 (0 = no input bound)."""
    v_max_bound = _double('v_max_bound', value)
    if v_max_bound < 0.0:
        raise DesignInputError(
            f'v_max_bound must be >= 0 V (0 = no input bound), got {v_max_bound:g}')
    return v_max_bound


def check_robust(name: str, value: Any) -> tuple[float, float] | None:
    """Return the [low, high] factors of ``robust_<field>``, or None for off ([])."""
    if _is_empty(value):
        return None
    low, high = _doubles(name, value, 2)
    if not 0.0 < low <= 1.0 <= high:
        raise DesignInputError(
            f'{name} must be [low, high] factors with 0 < low <= 1 <= high (the '
            f'nominal plant inside the box), got {_fmt((low, high))}')
    if not (MIN_ROBUST_FACTOR <= low and high <= MAX_ROBUST_FACTOR):
        raise DesignInputError(
            f'{name} = {_fmt((low, high))} is outside the plausible range of factors '
            f'[{MIN_ROBUST_FACTOR:g}, {MAX_ROBUST_FACTOR:g}]')
    return low, high
