"""
The state-feedback law ``u = K (x - x_ref)``, voltage saturation, and the live gain holder.

The law and the saturation themselves are ``ipc_lmi.loop_law`` (``control_voltage``,
``saturate``), the one copy the offline simulator (``ipc_sim.closed_loop``) runs too; this
module adds the gain's version to each command. The controller's loop reads one immutable
:class:`GainSnapshot` (gain and version) per cycle from a :class:`GainHolder`; a new gain
replaces the snapshot reference in one assignment, so a cycle computes with either the old gain
or the new one, never a mix of both.
"""
from __future__ import annotations

from dataclasses import dataclass
import threading
from typing import Sequence

from ipc_control.design.gain_check import as_gain_row
from ipc_lmi.contract import N_STATES
# saturate is this module's name too (bench/, tests): re-exported from the one law.
from ipc_lmi.loop_law import control_voltage, saturate  # noqa: F401


@dataclass(frozen=True)
class GainSnapshot:
    """One gain as the loop uses it: ``K`` as plain floats, its version and its origin."""

    gain: tuple[float, float, float, float]
    version: int
    source: str


@dataclass(frozen=True)
class Command:
    """The voltage of one cycle, whether it was clipped, and the gain version it used."""

    voltage: float
    unsaturated: float
    saturated: bool
    gain_version: int


def gain_tuple(gain: object) -> tuple[float, float, float, float]:
    """Return ``gain`` as four plain floats (GainRejectedError if it is not four numbers)."""
    row = as_gain_row(gain, N_STATES)
    return (float(row[0]), float(row[1]), float(row[2]), float(row[3]))


class GainHolder:
    """
    Hold the active gain; swap it for a new one as a whole.

    ``snapshot()`` is what the loop calls once per cycle. ``swap()`` may be called from another
    callback or thread; its lock only orders concurrent swaps (versions stay unique and
    increasing), the loop never waits for it.
    """

    def __init__(self, gain: object, source: str, first_version: int = 0) -> None:
        self._lock = threading.Lock()
        self._snapshot = GainSnapshot(gain_tuple(gain), first_version, source)

    def snapshot(self) -> GainSnapshot:
        """Return the current gain with its version (one reference read)."""
        return self._snapshot

    def swap(self, gain: object, source: str) -> GainSnapshot:
        """Install ``gain`` as the next version and return its snapshot."""
        row = gain_tuple(gain)
        with self._lock:
            new = GainSnapshot(row, self._snapshot.version + 1, source)
            self._snapshot = new
        return new


def compute_command(snapshot: GainSnapshot, state: Sequence[float], x_ref: float,
                    v_max: float) -> Command:
    """
    Return the saturated voltage ``clip(K (x - x_ref), v_max)`` of one cycle.

    ``x_ref`` is the cart set-point; it shifts only the cart position (the set-points of the
    velocities and of the angle are zero). A non-finite result (impossible for a checked gain
    and a validated state) gives 0 V, never a NaN on the wire. The law is
    ``ipc_lmi.loop_law.control_voltage``, the offline simulator's too.
    """
    law = control_voltage(snapshot.gain, state, x_ref, v_max)
    return Command(law.voltage, law.unsaturated, law.saturated, snapshot.version)
