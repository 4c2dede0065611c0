"""
The one control law of the project: ``V = clip(K (x - x_ref), -v_max, v_max)`` and its latch.

What a cycle of the loop decides from a state, in one pure module (standard library only;
``cycle_batch`` imports numpy when it is called):

- the state feedback ``K (x - x_ref)``, summed in one fixed order (``feedback``);
- the saturation to ``[-v_max, v_max]``, and 0 V for a non-finite result (``control_voltage``);
- the safety latch: a pendulum beyond ``theta_limit`` or a cart beyond ``x_limit`` latches a
  fault, and a latched loop commands 0 V (``limit_violation``, ``gate``);
- a whole cycle of a loop that answers each fresh state: the latch, then the law (``cycle``),
  and the same cycle for N loops at once on arrays (``cycle_batch``, the batch simulator's).

It lives in the base so that both sides run this code and not a copy of it: the controller
(``ipc_control.loop.control_law`` and ``safety``, which the ``controller`` node calls each
cycle) and the offline simulator (``ipc_sim.closed_loop``, which the reproduction report, the
spec check and the robustness and attraction figures use). ``ipc_sim`` may not import
``ipc_control`` (docs/architecture.md); both may import ``ipc_lmi``.
``test/test_one_loop.py`` runs the nodes in lockstep and the offline simulator from the same
state and checks that their commands agree sample by sample.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence, TYPE_CHECKING

if TYPE_CHECKING:  # the batch form's arrays (numpy is imported by cycle_batch alone)
    from numpy import ndarray

# Fault kinds of the limit latch, as reported in logs and diagnostics.
FAULT_THETA = 'theta_limit'
FAULT_X = 'x_limit'

# (kind, message) of a broken limit.
Violation = tuple[str, str]


@dataclass(frozen=True)
class LawOutput:
    """The voltage of one cycle, the value before clipping, and whether it was clipped."""

    voltage: float
    unsaturated: float
    saturated: bool


@dataclass(frozen=True)
class Gate:
    """Whether a cycle may command, and the limit its state broke (latched now), if any."""

    commands: bool
    fault: Violation | None = None


@dataclass(frozen=True)
class Cycle:
    """One cycle: the voltage sent, the law's output (None at 0 V by the latch), the latch."""

    voltage: float
    law: LawOutput | None
    latched: bool
    fault: Violation | None = None  # the limit this cycle's state broke, None otherwise


def feedback(gain: Sequence[float], state: Sequence[float], x_ref: float) -> float:
    """
    Return ``K (x - x_ref)`` for the state ``[x, xdot, theta, thetadot]``.

    ``x_ref`` is the cart set-point; it shifts only the cart position (the set-points of the
    velocities and of the angle are zero). The four products are summed left to right, so
    every caller gets the same float, to the last bit.
    """
    k0, k1, k2, k3 = gain
    return k0 * (state[0] - x_ref) + k1 * state[1] + k2 * state[2] + k3 * state[3]


def saturate(voltage: float, v_max: float) -> float:
    """Clip ``voltage`` to ``[-v_max, v_max]``."""
    return min(max(voltage, -v_max), v_max)


def control_voltage(gain: Sequence[float], state: Sequence[float], x_ref: float,
                    v_max: float) -> LawOutput:
    """
    Return the saturated voltage ``clip(K (x - x_ref), v_max)`` of one cycle.

    A non-finite result (impossible for a checked gain and a validated state) gives 0 V,
    never a NaN on the wire; it counts as saturated.
    """
    unsaturated = feedback(gain, state, x_ref)
    if not math.isfinite(unsaturated):
        return LawOutput(0.0, unsaturated, True)
    voltage = saturate(unsaturated, v_max)
    return LawOutput(voltage, unsaturated, voltage != unsaturated)


def limit_violation(state: Sequence[float], theta_limit: float,
                    x_limit: float) -> Violation | None:
    """Return (kind, message) of the first limit the state breaks, None if it is inside."""
    if abs(state[2]) > theta_limit:
        return FAULT_THETA, (f'pendulum angle {state[2]:+.3f} rad beyond theta_limit '
                             f'{theta_limit:.3f} rad')
    if abs(state[0]) > x_limit:
        return FAULT_X, f'cart position {state[0]:+.3f} m beyond x_limit {x_limit:.3f} m'
    return None


def gate(state: Sequence[float], theta_limit: float, x_limit: float, latched: bool) -> Gate:
    """
    Return whether the loop may command from ``state``: the limit latch of one cycle.

    A latched loop never commands; a state beyond a limit latches (``fault``) and gives 0 V
    in the cycle that saw it already.
    """
    if latched:
        return Gate(False)
    found = limit_violation(state, theta_limit, x_limit)
    return Gate(found is None, found)


def cycle(gain: Sequence[float], state: Sequence[float], x_ref: float, v_max: float,
          theta_limit: float, x_limit: float, latched: bool = False) -> Cycle:
    """
    Return one cycle of a loop that answers each fresh state: the latch, then the law.

    This is the controller's cycle in lockstep (every state answered, none stale): its
    ``SafetyMonitor.check`` is ``gate`` plus the staleness rules, which never act on a state
    of age 0, and its ``compute_command`` is ``control_voltage``. ``latched`` is the latch
    before the cycle; the returned ``latched`` is the latch after it.
    """
    passed = gate(state, theta_limit, x_limit, latched)
    if not passed.commands:
        return Cycle(0.0, None, True, passed.fault)
    law = control_voltage(gain, state, x_ref, v_max)
    return Cycle(law.voltage, law, False)


def cycle_batch(gain: Sequence[float], states: ndarray, x_ref: float, v_max: float,
                theta_limit: float, x_limit: float, latched: ndarray) -> tuple[ndarray, ndarray]:
    """
    Return ``cycle`` for N loops at once: (voltages, latches after), each of shape (N,).

    ``states`` is (N, 4), ``latched`` (N,) bool, the latch before the cycle. The sum is
    ``feedback`` itself (numpy's elementwise products and sums are the same IEEE operations
    in the same order, so every voltage is the scalar cycle's to the bit; the batch simulator
    ``ipc_sim.batch_loop`` runs this, ``test/test_batch_loop.py`` checks it against ``cycle``
    state by state). numpy is imported here only: the controller's path stays standard library.
    """
    import numpy as np

    columns = states.T
    unsaturated = feedback(gain, columns, x_ref)  # type: ignore[arg-type]
    after = latched | (np.abs(columns[2]) > theta_limit) | (np.abs(columns[0]) > x_limit)
    voltage = np.where(np.isfinite(unsaturated), np.clip(unsaturated, -v_max, v_max), 0.0)
    return np.where(after, 0.0, voltage), after
