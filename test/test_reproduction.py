"""The reproduction report: the command regenerates the committed docs; designs keep promises."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import subprocess
import sys
from typing import Any

from ipc_control.design.attraction import POLISHED_AGREEMENT, RESOLUTION_RAD
from ipc_control.design.lmi import lqr_gain
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K, PAPER_Q, PAPER_R
from ipc_control.study.beyond import CERTIFIED_GAIN_FILES
from ipc_control.study.figures import FIGURE_NAMES
from ipc_control.study.report import FIGURES_FOLDER, JSON_NAME, MARKDOWN_NAME, render_markdown
from ipc_control.study.reproduction import (
    decay_ratio, design_all, observed_decay_rate, quadratic_cost, relative_difference,
    ReproductionSettings, two_second_claim)
from ipc_lmi.physical import load_physical_params
from ipc_sim.closed_loop import ClosedLoopSimulator, Trajectory
import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'
PARAMS = load_physical_params(ROOT / 'config' / 'physical.yaml')
SETTINGS = ReproductionSettings()
# The report (designs with the spec search, every run on the robot, sweeps) takes about 80 s
# on an idle machine here; the limit allows for two busy loops beside it.
COMMAND_TIMEOUT_S = 480.0
# pytest-timeout counts the module fixture's setup against the first test that needs it.
REPORT_TEST_TIMEOUT_S = 600
SAME_GAIN = 1.0e-4
VOLTAGE_TOLERANCE = 1.0e-6
# Tolerances of the comparison with the committed report, each from the accuracy of what
# produced the number (issue 9: never the last digits one CPU printed).
# Gains fixed without an SDP (the paper's, LQR from CARE) and the plain LMI's, polished by
# Newton's method to the Riccati solution (1e-12 of CARE): every run from them is deterministic
# up to another CPU's or BLAS's round-off, amplified by the 2000-step simulation.
EXACT_RELATIVE = 1.0e-6
EXACT_ABSOLUTE = 1.0e-9
# Gains from a constrained SDP (input bound, decay rate, polytope): Clarabel's K moves by up to
# 6e-5 (relative) between its tolerance tiers 1e-9 and 1e-8 and by about 1e-5 between CPUs at
# one tier (measured with design_all at each tier); K is compared to 1e-4.
SOLVED_GAIN_RELATIVE = 1.0e-4
# A 1e-4 change of such a K moves the nonlinear runs' metrics by at most 4e-4 (relative) and
# tiny quantities (a 0.01 % cart overshoot) by at most 2e-4 in their own unit (measured by
# perturbing each constrained K by 1e-4 and re-running evaluate()): 1e-3 relative, 1e-3 abs.
SOLVED_METRIC_RELATIVE = 1.0e-3
SOLVED_METRIC_ABSOLUTE = 1.0e-3
# A perturbed plant whose sampled spectral radius lies within 1e-5 of 1 may flip between
# stabilised and not with such a K: a count may differ by a few of the sweep's 2000 samples.
SOLVED_SWEEP_COUNT = 3
# The bisection stops within its tolerance; a K that moved may end one step to either side.
BISECTION_KEYS = ('max_recoverable_tilt_rad', 'tilt_rad', 'measured_rad')
# The sampled loop's input-bound certificate, an SDP computed for any gain: repeated solves
# agree to 5e-5 (relative); 1e-3 here.
SDP_CERTIFICATE_KEYS = ('peak_input_v',)
SDP_CERTIFICATE_RELATIVE = 1.0e-3
# The certified region of attraction (attraction.certified_tilt): the polished optimum is
# floored to RESOLUTION_RAD. Two machines whose optima differ by up to POLISHED_AGREEMENT can
# floor to neighbouring multiples: one resolution step plus the agreement. (Before the polish
# the unpolished figure differed by 8.1e-4 rad between two CPUs, 0.553239 vs 0.552428: inside
# this tolerance too.)
ATTRACTION_KEYS = ('certified_rad',)
ATTRACTION_ABSOLUTE = RESOLUTION_RAD + POLISHED_AGREEMENT
BISECTION_DEGREES_KEYS = ('max_recoverable_tilt_deg',)
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
# The report's fresh boundary runs per certificate (its default is CHECK_RUNS = 10,000; the
# suite's run checks that they happen and fail as they should, with fewer).
BOUNDARY_RUNS = 1000


@pytest.fixture(scope='module')
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Run the report command into a fresh folder, as a user would; return the folder."""
    out = tmp_path_factory.mktemp('report')
    # One BLAS thread: the report is many tiny matrices, and threads only fight on 2 cores.
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': '1'}
    done = subprocess.run(
        [sys.executable, '-m', 'ipc_control.cli.report', '--out', str(out), '--quiet',
         '--boundary-runs', str(BOUNDARY_RUNS)],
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


def _solved_designs(summary: dict[str, Any]) -> set[str]:
    """Return the names of the designs whose gain came from a constrained SDP."""
    return {name for name, design in summary['designs'].items() if design['sdp']}


def _tolerance(path: tuple[str, ...], solved: set[str], n_samples: int) -> dict[str, float]:
    """Return pytest.approx's rel and abs for the number at ``path`` (see the constants)."""
    if path[-1] in ATTRACTION_KEYS:
        return {'rel': 0.0, 'abs': ATTRACTION_ABSOLUTE}
    if path[-1] in SDP_CERTIFICATE_KEYS:
        return {'rel': SDP_CERTIFICATE_RELATIVE, 'abs': 0.0}
    if not solved.intersection(path):
        return {'rel': EXACT_RELATIVE, 'abs': EXACT_ABSOLUTE}
    if 'K' in path:
        return {'rel': SOLVED_GAIN_RELATIVE, 'abs': 0.0}
    if 'stabilised' in path:
        return {'rel': 0.0, 'abs': SOLVED_SWEEP_COUNT}
    if 'share' in path:
        return {'rel': 0.0, 'abs': SOLVED_SWEEP_COUNT / n_samples}
    if path[-1] in BISECTION_KEYS:
        return {'rel': 0.0, 'abs': SETTINGS.bisection_tolerance_rad * (1.0 + 1e-9)}
    if path[-1] in BISECTION_DEGREES_KEYS:
        return {'rel': 0.0, 'abs': math.degrees(SETTINGS.bisection_tolerance_rad) * (1 + 1e-9)}
    return {'rel': SOLVED_METRIC_RELATIVE, 'abs': SOLVED_METRIC_ABSOLUTE}


def _assert_same(actual: Any, expected: Any, solved: set[str], n_samples: int,
                 path: tuple[str, ...] = ('json',)) -> None:
    where = '.'.join(path)
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), where
        for key in expected:
            _assert_same(actual[key], expected[key], solved, n_samples, path + (key,))
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected)):
            _assert_same(a, e, solved, n_samples, path + (str(i),))
    elif isinstance(expected, (int, float)) and not isinstance(expected, bool) and \
            not isinstance(actual, bool):
        assert actual == pytest.approx(expected, **_tolerance(path, solved, n_samples)), where
    else:
        assert actual == expected, where


def _tilted(tilt: float) -> list[float]:
    return [0.0, 0.0, tilt, 0.0]


# -- the command and the committed files ------------------------------------------------------
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(REPORT_TEST_TIMEOUT_S)
def test_command_writes_report_json_and_every_figure(generated: Path) -> None:
    markdown = (generated / MARKDOWN_NAME).read_text()
    summary = json.loads((generated / JSON_NAME).read_text())
    assert set(summary['figures']) == set(FIGURE_NAMES)
    for relative in summary['figures'].values():
        assert (generated / relative).read_bytes().startswith(PNG_SIGNATURE)
        assert f']({relative})' in markdown
    for design in summary['designs'].values():
        assert design['label'] in markdown


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(REPORT_TEST_TIMEOUT_S)
def test_generated_numbers_equal_the_committed_report(generated: Path) -> None:
    committed = json.loads((DOCS / JSON_NAME).read_text())
    fresh = json.loads((generated / JSON_NAME).read_text())
    # The boundary checks are computed in each run (times, executor, run count differ): they
    # are judged on their own below, everything else against the committed report.
    checks = fresh['beyond'].pop('boundary_checks')
    committed['beyond'].pop('boundary_checks')
    _assert_same(fresh, committed, _solved_designs(committed),
                 committed['settings']['sweep_samples'])
    assert sorted(checks) == sorted(f'config/{name}' for name in CERTIFIED_GAIN_FILES)
    for label, check in checks.items():
        assert check['runs'] == BOUNDARY_RUNS and check['computed'] == 'in this run', label
        assert check['nonlinear']['failures'] == 0, (label, check['nonlinear'])
        # The linear certificate is not valid for the nonlinear robot: its boundary fails.
        assert check['linear']['failures'] > 0, (label, check['linear'])


def test_committed_markdown_and_figures_come_from_the_committed_json() -> None:
    committed = json.loads((DOCS / JSON_NAME).read_text())
    assert (DOCS / MARKDOWN_NAME).read_text() == render_markdown(committed)
    for name in FIGURE_NAMES.values():
        assert (DOCS / FIGURES_FOLDER / name).read_bytes().startswith(PNG_SIGNATURE)


# -- the designs and their promises on the nonlinear robot ------------------------------------
def _kleinman_optimum(iterations: int = 30) -> np.ndarray:
    """
    Return the LQR optimum without CARE: Kleinman's iteration from the paper's K.

    Each step solves the Lyapunov equation of the closed loop, (A+BK)^T P + P (A+BK) + Q +
    K^T R K = 0, and takes K = -R^-1 B^T P; it converges quadratically to the optimum.
    """
    a, b = np.asarray(PAPER_A, float), np.asarray(PAPER_B, float).reshape(-1, 1)
    q = np.asarray(PAPER_Q, float)
    q = np.diag(q) if q.ndim == 1 else q
    r = np.atleast_2d(np.asarray(PAPER_R, float))
    k = np.asarray(PAPER_K, float).reshape(1, -1)
    for _ in range(iterations):
        closed = a + b @ k
        p = solve_continuous_lyapunov(closed.T, -(q + k.T @ r @ k))
        k = -np.linalg.solve(r, b.T @ p)
    return k.ravel()


# CARE (Schur method) and the Kleinman iteration agree to round-off on this well-conditioned
# 4x4 problem (measured 9e-15 relative); 1e-9 leaves room for other BLAS builds.
INDEPENDENT_LQR_RELATIVE = 1.0e-9
# design.md prints the exact optimum to 4 decimals: half a unit of the last digit.
PRINTED_OPTIMUM = [10.0000, 16.5574, 64.5663, 9.2761]
PRINTED_HALF_UNIT = 0.5e-4


def test_lmi_of_eq19_and_lqr_coincide(designs: dict[str, Any]) -> None:
    optimum = _kleinman_optimum()
    assert np.allclose(optimum, PRINTED_OPTIMUM, rtol=0.0, atol=PRINTED_HALF_UNIT)
    lqr = lqr_gain(PAPER_A, PAPER_B, PAPER_Q, PAPER_R)
    assert relative_difference(lqr, optimum) < INDEPENDENT_LQR_RELATIVE
    assert relative_difference(designs['lqr'].K, optimum) < INDEPENDENT_LQR_RELATIVE
    assert relative_difference(designs['lmi'].K, optimum) < SAME_GAIN
    assert relative_difference(PAPER_K, optimum) < SAME_GAIN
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


def test_default_output_is_an_ignored_run_folder() -> None:
    """`make report` writes runs/report/ (ignored); only `make docs` rewrites docs/."""
    from ipc_control.cli import report
    assert report.DEFAULT_OUT == ROOT / 'runs' / 'report'
    ignored = subprocess.run(['git', 'check-ignore', '-q', str(report.DEFAULT_OUT / 'x.md')],
                             cwd=ROOT, check=False)
    assert ignored.returncode == 0, 'runs/report/ is not ignored by git'
    makefile = (ROOT / 'Makefile').read_text()
    assert 'ipc_control.cli.report --out docs' in makefile


def test_attraction_tolerance_admits_the_two_cpus_of_issue_19() -> None:
    """The figure that differed between two CPUs before the polish passes this comparison."""
    path = ('json', 'beyond', 'attraction', 'vmax_6', 'certified_rad')
    tolerance = _tolerance(path, {'vmax_6'}, 2000)
    assert 0.553239370856854 == pytest.approx(0.5524280026268358, **tolerance)
    assert not 0.5545 == pytest.approx(0.5524280026268358, **tolerance)


def test_certified_tilt_is_the_same_for_a_gain_a_solver_moved() -> None:
    """A 1e-5 change of K (what CPUs give a constrained design) leaves the figure as it is."""
    from ipc_control.design.attraction import certified_tilt
    rng = np.random.default_rng(19)
    base = certified_tilt(PAPER_A, PAPER_B, PAPER_K, SETTINGS.loop.v_max)
    assert round(base / RESOLUTION_RAD) * RESOLUTION_RAD == pytest.approx(base, abs=1e-12)
    for _ in range(2):
        moved = PAPER_K * (1.0 + 1.0e-5 * rng.standard_normal(PAPER_K.size))
        assert certified_tilt(PAPER_A, PAPER_B, moved, SETTINGS.loop.v_max) == base
