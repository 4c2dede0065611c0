"""
Where the controller held a latched safety fault: from its own reports, never from silence.

Pure numpy. Definitions (``docs/metrics.md``, "Silent intervals"):

- The controller's ``/diagnostics`` say ``fault: <kind>`` (and ``fault_reason``) while a fault
  is latched and ``fault: none`` while armed. A run of reports with a fault is one **latched
  interval**; without such a report nothing is called latched.
- **Latched at**: the state answered by the latching cycle's command. A latched loop commands
  exactly 0 V (a few times on a timer, then nothing; every state in lockstep), so the latch is
  the first command of the run of exact 0 V commands just before (or at) the first report of
  the fault; with no such command, the state after the last command before that report.
- **Re-armed at**: the state answered by the first non-zero command received after the last
  report of the fault (the re-armed loop's first command); None when the bag ends latched.
- **Silent states**: the states in between that no command answers (a timer loop's deliberate
  silence; 0 in lockstep). They are no recording gap: the controller sent nothing.
- The commands from the latching one to the last before the re-arm (``latch_command``,
  ``rearm_command``) are the latched loop's: loop timing leaves their intervals out.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from ipc_control.bag.diagnostics import ControllerReport
from ipc_lmi.contract import NO_FAULT
import numpy as np


@dataclass(frozen=True)
class LatchedInterval:
    """A latched fault: from the latching state to the re-armed loop's first answered state."""

    i_latch: int
    i_rearm: int | None
    fault: str
    reason: str
    reports: int
    silent_states: int
    # Index of the latching command and of the re-armed loop's first (None: not re-armed).
    latch_command: int = 0
    rearm_command: int | None = None

    def contains(self, i_state: int) -> bool:
        """Tell whether a state lies after the latch and before the re-armed loop's first."""
        return self.i_latch < i_state and (self.i_rearm is None or i_state < self.i_rearm)


def _episodes(reports: Sequence[ControllerReport]) -> list[tuple[int, int]]:
    """Return the [first, last] report indices of each run of reports with a fault."""
    runs: list[tuple[int, int]] = []
    for n, report in enumerate(reports):
        if report.fault == NO_FAULT:
            continue
        if runs and runs[-1][1] == n - 1 and reports[n - 1].fault == report.fault:
            runs[-1] = (runs[-1][0], n)
        else:
            runs.append((n, n))
    return runs


def _latch_command(voltage: np.ndarray, before: int, floor: int) -> int | None:
    """Return the first of the exact 0 V commands ending at (or after) index ``before - 1``."""
    k = before - 1
    if k + 1 < voltage.size and (k < floor or voltage[k] != 0.0) and voltage[k + 1] == 0.0:
        return k + 1  # the report came between the latching cycle and its 0 V command
    if k < floor or voltage[k] != 0.0:
        return None
    while k - 1 >= floor and voltage[k - 1] == 0.0:
        k -= 1
    return k


def find_latched(reports: Sequence[ControllerReport], t_command: np.ndarray,
                 voltage: np.ndarray, answered: np.ndarray,
                 n_states: int) -> list[LatchedInterval]:
    """
    Return the latched intervals that the controller's reports prove, in order.

    ``t_command``, ``voltage``: receive times (s, the reports' clock) and values of the
    commands; ``answered``: the state index each command answered; ``n_states``: states in
    the bag.
    """
    t_command = np.asarray(t_command, dtype=float)
    voltage = np.asarray(voltage, dtype=float)
    answered = np.asarray(answered, dtype=int)
    out: list[LatchedInterval] = []
    floor = 0
    for first, last in _episodes(reports):
        before = int(np.searchsorted(t_command, reports[first].t_recv, side='right'))
        latch = _latch_command(voltage, before, floor)
        if latch is not None:
            i_latch = int(answered[latch])
        elif before > floor:
            latch = before
            i_latch = min(int(answered[before - 1]) + 1, n_states - 1)
        else:
            continue  # no command of this controller before its report: nothing to place
        after = int(np.searchsorted(t_command, reports[last].t_recv, side='right'))
        moving = np.flatnonzero(voltage[after:] != 0.0)
        rearm = after + int(moving[0]) if moving.size else None
        i_rearm = None if rearm is None else int(answered[rearm])
        end = n_states if i_rearm is None else i_rearm
        between = answered[latch:voltage.size if rearm is None else rearm]
        answered_inside = np.unique(between[(between > i_latch) & (between < end)]).size
        silent = max(end - i_latch - 1 - answered_inside, 0)
        floor = voltage.size if rearm is None else rearm
        out.append(LatchedInterval(i_latch, i_rearm, reports[first].fault,
                                   reports[first].reason, last - first + 1, silent, latch,
                                   rearm))
    return out
