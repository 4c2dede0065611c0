"""The reproduction report: the command regenerates the committed docs; designs keep promises."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import subprocess
import sys
from typing import Any

from ipc_control.design.lmi import lqr_gain
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K, PAPER_Q, PAPER_R
from ipc_control.study.figures import FIGURE_NAMES
from ipc_control.study.report import FIGURES_FOLDER, JSON_NAME, MARKDOWN_NAME, render_markdown
from ipc_control.study.reproduction import (
    decay_ratio, design_all, observed_decay_rate, quadratic_cost, relative_difference,
    ReproductionSettings, two_second_claim)
from ipc_lmi.physical import load_physical_params
from ipc_sim.closed_loop import ClosedLoopSimulator, Trajectory
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'
PARAMS = load_physical_params(ROOT / 'config' / 'physical.yaml')
SETTINGS = ReproductionSettings()
COMMAND_TIMEOUT_S = 240.0
# The run is deterministic; the tolerance only absorbs round-off of another BLAS build.
RELATIVE_TOLERANCE = 1.0e-6
ABSOLUTE_TOLERANCE = 1.0e-9
SAME_GAIN = 1.0e-4
VOLTAGE_TOLERANCE = 1.0e-6
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Run the report command into a fresh folder, as a user would; return the folder."""
    out = tmp_path_factory.mktemp('report')
    # One BLAS thread: the report is many tiny matrices, and threads only fight on 2 cores.
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': '1'}
    done = subprocess.run(
        [sys.executable, '-m', 'ipc_control.cli.report', '--out', str(out), '--quiet'],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f'report: {out / MARKDOWN_NAME}' in done.stdout
    return out


@pytest.fixture(scope='module')
def designs() -> dict[str, Any]:
    return design_all(PARAMS, SETTINGS)


@pytest.fixture(scope='module')
def simulator() -> ClosedLoopSimulator:
    with ClosedLoopSimulator(PARAMS, SETTINGS.loop) as sim:
        yield sim


def _assert_same(actual: Any, expected: Any, where: str = 'json') -> None:
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), where
        for key in expected:
            _assert_same(actual[key], expected[key], f'{where}.{key}')
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected)):
            _assert_same(a, e, f'{where}[{i}]')
    elif isinstance(expected, float) and not isinstance(actual, bool):
        assert actual == pytest.approx(expected, rel=RELATIVE_TOLERANCE,
                                       abs=ABSOLUTE_TOLERANCE), where
    else:
        assert actual == expected, where


def _tilted(tilt: float) -> list[float]:
    return [0.0, 0.0, tilt, 0.0]


# -- the command and the committed files ------------------------------------------------------
def test_command_writes_report_json_and_every_figure(generated: Path) -> None:
    markdown = (generated / MARKDOWN_NAME).read_text()
    summary = json.loads((generated / JSON_NAME).read_text())
    assert set(summary['figures']) == set(FIGURE_NAMES)
    for relative in summary['figures'].values():
        assert (generated / relative).read_bytes().startswith(PNG_SIGNATURE)
        assert f']({relative})' in markdown
    for design in summary['designs'].values():
        assert design['label'] in markdown


def test_generated_numbers_equal_the_committed_report(generated: Path) -> None:
    committed = json.loads((DOCS / JSON_NAME).read_text())
    _assert_same(json.loads((generated / JSON_NAME).read_text()), committed)


def test_committed_markdown_and_figures_come_from_the_committed_json() -> None:
    committed = json.loads((DOCS / JSON_NAME).read_text())
    assert (DOCS / MARKDOWN_NAME).read_text() == render_markdown(committed)
    for name in FIGURE_NAMES.values():
        assert (DOCS / FIGURES_FOLDER / name).read_bytes().startswith(PNG_SIGNATURE)


# -- the designs and their promises on the nonlinear robot ------------------------------------
def test_lmi_of_eq19_and_lqr_coincide(designs: dict[str, Any]) -> None:
    lqr = lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    assert relative_difference(designs['lmi'].K, lqr) < SAME_GAIN
    assert relative_difference(designs['lqr'].K, lqr) == 0.0
    assert relative_difference(PAPER_K, lqr) < SAME_GAIN
    assert relative_difference(designs['vmax_6'].K, lqr) > 0.1  # a different design


@pytest.mark.parametrize('bound', SETTINGS.input_bounds_v)
def test_input_bound_holds_on_the_nonlinear_robot(designs: dict[str, Any],
                                                  simulator: ClosedLoopSimulator,
                                                  bound: float) -> None:
    tilt = _tilted(SETTINGS.bound_tilt_rad)
    run = simulator.run(designs[f'vmax_{bound:g}'].K, tilt, SETTINGS.duration_s)
    assert run.recovered()
    assert np.max(np.abs(run.voltage)) <= bound + VOLTAGE_TOLERANCE
    # The check can fail: the paper's gain asks for more than the bound from the same tilt
    # (its demand K x before the controller's own v_max saturation).
    paper = simulator.run(PAPER_K, tilt, SETTINGS.duration_s)
    assert np.max(np.abs(paper.states @ PAPER_K)) > bound


def test_decay_rate_holds_on_the_nonlinear_robot(designs: dict[str, Any],
                                                 simulator: ClosedLoopSimulator) -> None:
    design = designs[f'decay_{SETTINGS.decay_rate:g}']
    run = simulator.run(design.K, _tilted(SETTINGS.tilt_rad), SETTINGS.duration_s)
    assert decay_ratio(run, design.result.P, SETTINGS.decay_rate) <= 1.0 + 1.0e-3
    assert observed_decay_rate(run, design.result.P) >= SETTINGS.decay_rate
    assert np.max(design.result.eigenvalues.real) < -SETTINGS.decay_rate
    paper_poles = np.linalg.eigvals(PAPER_A + PAPER_B @ PAPER_K.reshape(1, -1))
    assert np.max(paper_poles.real) > -SETTINGS.decay_rate  # the paper's gain is slower


def test_robust_design_recovers_at_every_corner_plant(designs: dict[str, Any]) -> None:
    gain = designs['robust'].K
    for rod in SETTINGS.robust_ranges['rod_mass']:
        for motor in SETTINGS.robust_ranges['motor_alpha']:
            corner = PARAMS.scaled(rod_mass=rod, motor_alpha=motor)
            with ClosedLoopSimulator(corner, SETTINGS.loop) as sim:
                run = sim.run(gain, _tilted(SETTINGS.bound_tilt_rad), SETTINGS.duration_s)
            assert run.recovered(), (rod, motor)


def test_bisected_tilt_is_recovered_and_a_slightly_larger_one_is_not(
        simulator: ClosedLoopSimulator) -> None:
    tolerance = SETTINGS.bisection_tolerance_rad
    tilt = simulator.largest_recoverable_tilt(
        PAPER_K, SETTINGS.duration_s, SETTINGS.bisection_upper_rad, tolerance)
    assert 0.1 < tilt < SETTINGS.bisection_upper_rad
    assert simulator.run(PAPER_K, _tilted(tilt), SETTINGS.duration_s).recovered()
    assert not simulator.run(PAPER_K, _tilted(tilt + tolerance),
                             SETTINGS.duration_s).recovered()
    committed = json.loads((DOCS / JSON_NAME).read_text())
    assert committed['evaluation']['paper']['max_recoverable_tilt_rad'] == pytest.approx(tilt)


# -- the measures on known answers -------------------------------------------------------------
def _exponential_tilt(theta0: float, rate: float, duration: float) -> Trajectory:
    t = np.arange(0.0, duration, 1.0 / SETTINGS.loop.control_rate_hz)
    states = np.zeros((t.size, 4))
    states[:, 2] = theta0 * np.exp(-rate * t)
    return Trajectory(t, states, np.zeros(t.size), fell=False)


def test_two_second_claim_uses_the_stated_bands() -> None:
    run = _exponential_tilt(0.1, 1.0, 10.0)
    times = {d['name']: d['time_s'] for d in two_second_claim(run, 0.1)['definitions']}
    assert times['theta_2pct'] == pytest.approx(math.log(50.0), abs=1e-3)
    assert times['theta_5pct'] == pytest.approx(math.log(20.0), abs=1e-3)
    assert times['whole_state'] == pytest.approx(math.log(50.0), abs=1e-3)
    fast = two_second_claim(_exponential_tilt(0.1, 3.0, 10.0), 0.1)['definitions']
    assert all(d['holds'] for d in fast)  # ln(50) / 3 = 1.3 s < 2 s


def test_quadratic_cost_of_a_known_decay() -> None:
    theta0, rate, duration = 0.1, 2.0, 10.0
    run = _exponential_tilt(theta0, rate, duration)
    expected = PAPER_Q[2, 2] * theta0 ** 2 / (2.0 * rate) * (1.0 - math.exp(
        -2.0 * rate * run.t[-1]))
    assert quadratic_cost(run, PAPER_Q, 1.0) == pytest.approx(expected, rel=1e-4)


def test_observed_decay_rate_of_a_known_decay() -> None:
    run = _exponential_tilt(0.1, 1.5, 5.0)
    certificate = np.eye(4)
    assert observed_decay_rate(run, certificate) == pytest.approx(1.5, rel=1e-9)
    assert decay_ratio(run, certificate, 1.5) == pytest.approx(1.0, rel=1e-9)
    assert decay_ratio(run, certificate, 2.0) > 1.0
