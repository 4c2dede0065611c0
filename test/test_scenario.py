"""The demo scenario's judgements, on states with known answers."""
from __future__ import annotations

import math

from ipc_control.demo.scenario import (
    BalanceCheck, default_scenario, judge_balance, judge_throughout, ScenarioLog)
import numpy as np


def test_default_scenario_covers_every_step_of_the_issue() -> None:
    scenario = default_scenario()
    kinds = [a.kind for a in scenario.actions]
    assert {'set_x_ref', 'retune', 'bad_retune', 'push'} <= set(kinds)
    assert abs(scenario.initial_state[2]) > 0.0
    assert 15.0 <= scenario.duration <= 25.0
    times = [a.time for a in scenario.actions] + [c.time for c in scenario.checks]
    assert max(times) < scenario.duration


def test_balance_check_uses_both_tolerances() -> None:
    check = BalanceCheck(5.0, x_ref=0.2)
    assert judge_balance(check, np.array([0.2, 0.0, 0.0, 0.0]))[0]
    assert not judge_balance(check, np.array([0.23, 0.0, 0.0, 0.0]))[0]
    assert not judge_balance(check, np.array([0.2, 0.0, math.radians(0.6), 0.0]))[0]


def test_throughout_sees_a_single_excursion() -> None:
    thetas = np.zeros(100)
    assert judge_throughout(thetas, 0.35)[0]
    thetas[40] = -0.4
    assert not judge_throughout(thetas, 0.35)[0]
    assert not judge_throughout(np.array([]), 0.35)[0]


def test_log_is_ok_only_when_every_entry_is() -> None:
    log = ScenarioLog()
    assert not log.all_ok
    log.record('a', True, '')
    assert log.all_ok
    log.record('b', False, '')
    assert not log.all_ok
