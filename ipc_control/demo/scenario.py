"""
The demo's scripted scenario as data: what happens when (in simulated seconds) and what must hold.

Pure logic, no ROS: the demo node feeds it the state stream and carries out the actions it
returns; the checks here decide whether each step behaved as expected.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Action:
    """One scripted event: at plant time ``time`` (s) do ``kind`` with ``value``."""

    time: float
    kind: str          # 'set_x_ref' | 'retune' | 'bad_retune' | 'push' | 'check'
    value: Any
    label: str


@dataclass(frozen=True)
class BalanceCheck:
    """
    At ``time``: |theta| below ``theta_tol`` and the cart within ``x_tol`` of ``x_ref``.

    Judged on the last state before ``time`` (the plant stops before publishing that one).
    """

    time: float
    x_ref: float
    theta_tol: float = 0.5 * DEG
    x_tol: float = 0.02
    label: str = ''


@dataclass(frozen=True)
class Scenario:
    """A timeline of actions and the balance checks that judge it."""

    initial_state: tuple[float, float, float, float]
    duration: float
    actions: tuple[Action, ...]
    checks: tuple[BalanceCheck, ...]
    # rad: |theta| beyond this at any time and the robot did not balance throughout; the
    # paper's 10 degree overshoot limit.
    fall_limit: float = 10.0 * DEG

    def stops(self) -> tuple[float, ...]:
        """Return the plant times at which the demo stops: every action, check and the end."""
        times = {a.time for a in self.actions} | {c.time for c in self.checks} | {self.duration}
        return tuple(sorted(times))


def short_scenario() -> Scenario:
    """About 9 s, every kind of action once (the determinism test runs it twice)."""
    return Scenario(
        initial_state=(0.0, 0.0, 0.1, 0.0),
        duration=9.0,
        actions=(
            Action(3.0, 'set_x_ref', 0.1, 'cart set-point step 0 -> 0.1 m'),
            Action(4.0, 'retune', {'q': [400.0, 1.0, 2000.0, 1.0]},
                   'live retune q = diag(400, 1, 2000, 1)'),
            Action(4.5, 'bad_retune', {'r': 0.0}, 'bad parameter r = 0 (must be refused)'),
            Action(5.5, 'push', 1.2, 'push: 1.2 N on the rod for 0.1 s'),
        ),
        checks=(BalanceCheck(2.9, 0.0, label='recovered from the 0.1 rad tilt'),),
    )


def default_scenario() -> Scenario:
    """About 20 s: tilt recovery, a set-point step, a live retune, a bad set, a push."""
    retuned_q = [400.0, 1.0, 2000.0, 1.0]
    return Scenario(
        initial_state=(0.0, 0.0, 0.1, 0.0),
        duration=21.0,
        actions=(
            Action(6.0, 'set_x_ref', 0.2, 'cart set-point step 0 -> 0.2 m'),
            Action(12.0, 'retune', {'q': retuned_q}, 'live retune q = diag(400, 1, 2000, 1)'),
            Action(13.0, 'bad_retune', {'r': 0.0}, 'bad parameter r = 0 (must be refused)'),
            Action(14.0, 'push', 1.2, 'push: 1.2 N on the rod for 0.1 s'),
        ),
        checks=(
            BalanceCheck(5.9, 0.0, label='recovered from the 0.1 rad tilt'),
            BalanceCheck(11.9, 0.2, label='settled at the 0.2 m set-point'),
            BalanceCheck(20.9, 0.2, label='recovered from the push'),
        ),
    )


SCENARIOS = {'default': default_scenario, 'short': short_scenario}


@dataclass
class ScenarioLog:
    """What happened: the outcome of every action and check, in order."""

    entries: list[tuple[str, bool, str]] = field(default_factory=list)

    def record(self, label: str, ok: bool, detail: str) -> None:
        self.entries.append((label, ok, detail))

    @property
    def all_ok(self) -> bool:
        return bool(self.entries) and all(ok for _, ok, _ in self.entries)


def judge_balance(check: BalanceCheck, state: np.ndarray) -> tuple[bool, str]:
    """Return whether ``state`` satisfies ``check``, with the figures."""
    x_error = state[0] - check.x_ref
    ok = abs(state[2]) < check.theta_tol and abs(x_error) < check.x_tol
    detail = (f'theta = {state[2] / DEG:+.3f} deg (tol {check.theta_tol / DEG:.2f}), '
              f'x - x_ref = {x_error * 100:+.2f} cm (tol {check.x_tol * 100:.1f})')
    return ok, detail


def judge_throughout(thetas: np.ndarray, limit: float) -> tuple[bool, str]:
    """Balanced throughout: |theta| stayed below ``limit`` for the whole run."""
    peak = float(np.max(np.abs(thetas))) if thetas.size else math.inf
    return peak < limit, f'max |theta| = {peak / DEG:.2f} deg (limit {limit / DEG:.1f})'
