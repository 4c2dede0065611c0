"""
The plant's health report: level, one-line message and key/value pairs for /diagnostics.

Pure: it reads a ``PlantCore`` and the rates of the last window; the node turns the result
into a ``diagnostic_msgs/DiagnosticStatus``. Levels follow diagnostic_msgs (OK, WARN, ERROR).
"""
from __future__ import annotations

from dataclasses import dataclass

from ipc_lmi.contract import (
    DIAG_ERROR, DIAG_LAST_PUSH_FORCE, DIAG_LAST_PUSH_STAMP, DIAG_MODE, DIAG_OK, DIAG_SIM_TIME,
    DIAG_WARN, LOCKSTEP_MODE)
from ipc_sim.plant.core import PlantCore
from ipc_sim.plant.pacing import Rates

OK = DIAG_OK
WARN = DIAG_WARN
ERROR = DIAG_ERROR

# Counters whose growth during a window makes the report a warning.
WARN_ON_GROWTH = ('dropped', 'clipped', 'timeouts', 'lockstep_misses', 'deadline_misses',
                  'disturbances_dropped')
# A paced window whose sim time ran this much slower than asked is reported as slipping.
SLIP_TOLERANCE = 0.05


@dataclass(frozen=True)
class Health:
    """One report."""

    level: int
    message: str
    values: list[tuple[str, str]]
    slip: str | None = None   # set when paced sim time fell behind wall time in the window


def slip_message(requested_factor: float | None, rates: Rates) -> str | None:
    """Say how much a paced run slipped in the window, or None when it kept up (or unpaced)."""
    if requested_factor is None or requested_factor <= 0.0:
        return None
    if rates.real_time_factor >= requested_factor * (1.0 - SLIP_TOLERANCE):
        return None
    return (f'slipping: real-time factor {rates.real_time_factor:.3f} achieved of '
            f'{requested_factor:g} requested over {rates.wall_seconds:.2f} s (the machine is '
            f'busy: sim time waits for the controller instead of rushing)')


def mode_name(lockstep: bool, real_time_factor: float) -> str:
    """Describe the stepping mode in words."""
    if lockstep:
        return LOCKSTEP_MODE
    if real_time_factor > 0.0:
        return f'real time x{real_time_factor:g}'
    return 'as fast as possible'


def plant_health(core: PlantCore, rates: Rates, mode: str,
                 previous: dict[str, int], requested_factor: float | None = None) -> Health:
    """
    Return the report; ``previous`` holds the counters of the last report.

    ``requested_factor`` is the real-time factor the plant was paced at in the window (None
    in lockstep or unpaced); a window that fell short of it is a warning that says so.
    """
    counters = core.counters.as_dict()
    grown = [name for name in WARN_ON_GROWTH if counters[name] > previous.get(name, 0)]
    problems = []
    level = OK
    if core.fallen:
        level = ERROR
        problems.append('pendulum fallen')
    if core.at_limit:
        level = max(level, WARN)
        problems.append('cart at its travel limit')
    if core.timed_out and not core.holding:
        level = max(level, WARN)
        problems.append('motor_voltage timed out: 0 V applied')
    if grown:
        level = max(level, WARN)
        problems.append('new ' + ', '.join(grown))
    slip = slip_message(requested_factor, rates)
    if slip is not None:
        level = max(level, WARN)
        problems.append(slip)
    if core.holding:
        summary = 'holding the initial state until the first motor_voltage'
    else:
        summary = 'running'
    message = '; '.join([f'{summary} ({mode})', *problems])
    x, xdot, theta, thetadot = core.state
    values = [
        (DIAG_MODE, mode),
        ('holding', str(core.holding)),
        (DIAG_SIM_TIME, f'{core.sim_time:.6f}'),
        ('real_time_factor_achieved', f'{rates.real_time_factor:.3f}'),
        ('publish_rate_hz_achieved', f'{rates.publish_rate_hz:.1f}'),
        ('window_wall_s', f'{rates.wall_seconds:.3f}'),
        ('publish_period_s', f'{core.period:.6g}'),
        ('physics_rate_hz', f'{1.0 / core.time_step:.6g}'),
        ('voltage_held_v', f'{core.voltage:.6g}'),
        ('applied_force_n', f'{core.applied_force:.6g}'),
        ('timed_out', str(core.timed_out)),
        ('at_limit', str(core.at_limit)),
        ('fallen', str(core.fallen)),
        ('disturbance_active', str(core.disturbance_active)),
        ('x_m', f'{x:.6g}'), ('xdot_m_s', f'{xdot:.6g}'),
        ('theta_rad', f'{theta:.6g}'), ('thetadot_rad_s', f'{thetadot:.6g}'),
    ]
    values += [(name, str(count)) for name, count in counters.items()]
    if core.last_push is not None:
        stamp_ns, force = core.last_push
        values += [(DIAG_LAST_PUSH_STAMP, str(stamp_ns)), (DIAG_LAST_PUSH_FORCE, repr(force))]
    return Health(level, message, values, slip)
