"""Design to a specification: the lines' measures, the regional LMI, the search, the CLI."""
from __future__ import annotations

from contextlib import nullcontext
import math
from pathlib import Path

from ipc_control.design.gain_check import check_gain
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_Q
from ipc_control.design.regional import Region, region_residuals, RegionalDesigner
from ipc_control.design.spec import (
    Candidate, choose, measure_lines, parse_spec, Run, spec_search, spec_with_overrides,
    Specification)
from ipc_lmi.errors import ConfigError, DesignInfeasibleError
from node_process import run_executable
import numpy as np
import pytest
import yaml

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'design_spec.yaml'
SPEC = Specification()
RATE_HZ = 200.0
# The paper's spec with 12 V completes in under 2 minutes here (issue 13); the CLI test
# allows for a loaded machine.
CLI_TIMEOUT_S = 240.0


def _exponential_runs(rate: float, fell: bool = False) -> tuple[Run, Run]:
    """Return a tilt decaying like exp(-rate t), a cart approaching 0.1 m like 1 - exp(-rate t)."""
    t = np.arange(0.0, 10.0, 1.0 / RATE_HZ)
    decay = np.exp(-rate * t)
    tilt = Run(t, np.zeros_like(t), SPEC.tilt_rad * decay, 2.0 * decay, fell)
    cart = Run(t, SPEC.step_m * (1.0 - decay), 0.01 * decay, 3.0 * decay, False)
    return tilt, cart


def test_lines_of_a_known_response() -> None:
    rate = 6.0
    lines = {(line.case[:4], line.metric): line for line in measure_lines(
        SPEC, *_exponential_runs(rate))}
    assert len(lines) == 8
    # theta within 2 % of theta0: exp(-rate t) = 0.02; rise 0.9 -> 0.1: ln(9) / rate.
    assert lines['tilt', 'settling time'].value == pytest.approx(math.log(50.0) / rate,
                                                                 abs=1e-3)
    assert lines['tilt', 'rise time'].value == pytest.approx(math.log(9.0) / rate, abs=1e-3)
    assert lines['tilt', 'overshoot'].value == pytest.approx(0.0, abs=1e-9)
    assert lines['cart', 'rise time'].value == pytest.approx(math.log(9.0) / rate, abs=1e-3)
    assert lines['cart', 'peak tilt'].value == pytest.approx(math.degrees(0.01), rel=1e-9)
    assert lines['tilt', 'peak |V|'].value == pytest.approx(2.0)
    assert all(line.met for line in lines.values())
    slow = {(line.case[:4], line.metric): line for line in measure_lines(
        SPEC, *_exponential_runs(1.0))}
    assert not slow['tilt', 'rise time'].met   # ln 9 = 2.2 s > 0.5 s
    assert not slow['cart', 'rise time'].met


def test_a_fallen_run_meets_no_timing_line() -> None:
    lines = measure_lines(SPEC, *_exponential_runs(6.0, fell=True))
    tilt_lines = [line for line in lines if line.case.startswith('tilt') and line.unit != 'V']
    assert tilt_lines and all(line.value is None and not line.met for line in tilt_lines)


def test_regional_gain_has_its_poles_in_the_region_and_a_checked_certificate() -> None:
    designer = RegionalDesigner(PAPER_A, PAPER_B, np.diag(PAPER_Q), 1.0, SPEC.test_states(),
                                SPEC.supply_voltage)
    region = Region(3.0, 60.0, 60.0)
    result = designer.solve(region)
    poles = np.linalg.eigvals(PAPER_A + PAPER_B @ result.K.reshape(1, -1))
    assert np.max(poles.real) < -region.decay_rate
    assert np.all(np.abs(poles.imag) <= math.tan(math.radians(60.0)) * np.abs(poles.real))
    assert np.max(np.abs(poles)) < region.max_pole_magnitude
    assert result.worst_residual[1] > -1e-7
    # |K x| <= 12 V on the ellipsoid, hence at each test state.
    for state in SPEC.test_states():
        assert abs(float(result.K @ state)) <= SPEC.supply_voltage
    check_gain(result.K, PAPER_A, PAPER_B, RATE_HZ)
    # The region check can fail: this gain's complex poles lie outside a 10-degree sector.
    narrow = region_residuals(PAPER_A, PAPER_B, result.K, result.P, Region(3.0, 10.0, 60.0))
    assert narrow['sector 10 deg'] < 0.0


def test_too_fast_a_region_is_infeasible_within_the_supply() -> None:
    designer = RegionalDesigner(PAPER_A, PAPER_B, np.diag(PAPER_Q), 1.0, SPEC.test_states(),
                                SPEC.supply_voltage)
    with pytest.raises(DesignInfeasibleError):
        designer.solve(Region(15.0, 60.0, 60.0))


def test_search_picks_the_candidate_with_the_largest_margin() -> None:
    """A fake verifier (exponential responses) isolates the choice from the robot."""
    spec = parse_spec({'search': {'decay_rates': [2.0, 3.0], 'sector_degs': [60.0]}}, 'test')
    seen: list[float] = []

    def verify(gain: np.ndarray) -> tuple[Run, Run]:
        seen.append(float(gain[0]))
        return _exponential_runs(3.0 * len(seen))   # the second candidate is faster
    outcome = spec_search(spec, PAPER_A, PAPER_B, np.diag(PAPER_Q), 1.0,
                          lambda: nullcontext(verify))
    assert len(seen) == 2 and outcome.met
    assert outcome.chosen.region.decay_rate == 3.0


def test_nothing_met_names_the_lines_and_the_best_compromise() -> None:
    spec = parse_spec({'cart_step': {'rise_time_s': 0.01},
                       'search': {'decay_rates': [2.0, 15.0], 'sector_degs': [60.0]}}, 'test')
    outcome = spec_search(spec, PAPER_A, PAPER_B, np.diag(PAPER_Q), 1.0,
                          lambda: nullcontext(lambda gain: _exponential_runs(6.0)))
    assert not outcome.met
    assert [line.metric for line in outcome.unmet] == ['rise time']
    assert 'cart step' in outcome.explanation and 'rise time' in outcome.explanation
    assert 'infeasible' in outcome.explanation   # the 15 1/s region: not within 12 V
    assert outcome.chosen.region.decay_rate == 2.0


def test_choose_with_every_candidate_dropped_explains() -> None:
    outcome = choose(SPEC, (Candidate(Region(1.0, 45.0, 60.0), None, dropped='LMI: x'),))
    assert outcome.chosen is None and not outcome.met and 'LMI: x' in outcome.explanation


@pytest.mark.parametrize('spec, field', [
    ({'supply_voltage': -1.0}, 'spec.supply_voltage'),
    ({'tilt_recovery': {'rise_time_s': 'fast'}}, 'spec.tilt_recovery.rise_time_s'),
    ({'cart_step': {'overshoot': 1.0}}, 'spec.cart_step.overshoot'),
    ({'search': {'decay_rates': []}}, 'spec.search.decay_rates'),
    ({'delay_samples': 1.5}, 'spec.delay_samples'),
])
def test_bad_spec_field_is_named(spec: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace('.', r'\.')):
        parse_spec(spec, 'cfg.yaml')


def test_command_line_overrides() -> None:
    data = spec_with_overrides({'cart_step': {'rise_time_s': 0.5}},
                               ['cart_step.rise_time_s=0.4', 'supply_voltage=10.0'])
    spec = parse_spec(data, 'cli')
    assert spec.cart.rise_time_s == 0.4 and spec.supply_voltage == 10.0
    with pytest.raises(ConfigError, match='KEY=VALUE'):
        spec_with_overrides(None, ['rise_time_s'])


# -- the executable on the nonlinear robot ----------------------------------------------------
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.ros
def test_paper_spec_with_12_v_is_met_on_the_robot(tmp_path: Path) -> None:
    # The README's command, from the repository root as written, output to a named path.
    run = run_executable('design', ['--config', 'config/design_spec.yaml', '--output',
                                    str(tmp_path / 'spec.yaml'), '--quiet'],
                         timeout=CLI_TIMEOUT_S, cwd=CONFIG.parent.parent)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'every line met' in run.stdout
    data = yaml.safe_load((tmp_path / 'spec.yaml').read_text())
    assert data['spec']['met'] is True
    lines = data['spec']['lines']
    assert len(lines) == 8 and all(line['met'] for line in lines)
    assert all(line['value'] < line['limit'] or (line['unit'] == 'V' and
                                                 line['value'] <= line['limit'])
               for line in lines)
    loops = {cert['loop'] for cert in data['spec']['certificates']}
    assert any('continuous' in loop for loop in loops)
    assert any('nonlinear pybullet robot' in loop and '1 sample(s) of delay' in loop
               for loop in loops)
    assert_same_as_committed(data, yaml.safe_load(COMMITTED_SPEC_GAIN.read_text()))


COMMITTED_SPEC_GAIN = CONFIG.parent / 'gain_spec.yaml'
# The certificate of the rounded K (P, gamma) comes from one more SDP solve: accurate to the
# solver's feasibility and gap tolerances (1e-8), i.e. about 1e-7 relative after the
# scaling; measured 1.3e-8 apart between OpenBLAS kernels (OPENBLAS_CORETYPE=Prescott vs this
# machine's). Everything else in the file is exact on any machine (design_spec.ACCURACY_NOTE).
CERTIFICATE_RELATIVE = 1.0e-6


def assert_same_as_committed(fresh: dict, committed: dict) -> None:
    """Assert a fresh spec design equals the committed file (P, gamma to their accuracy)."""
    assert fresh['K'] == committed['K'] and fresh['status'] == committed['status'] == 'optimal'
    for key in ('gamma', 'P'):
        np.testing.assert_allclose(fresh[key], committed[key], rtol=CERTIFICATE_RELATIVE,
                                   err_msg=key)
    exact = {key: value for key, value in fresh.items() if key not in ('gamma', 'P')}
    # `make gains` adds the nonlinear region of attraction after the design (a minute of SDPs
    # and 30,000 runs; test_nonlinear_attraction.py re-checks it from the file).
    assert exact == {key: value for key, value in committed.items()
                     if key not in ('gamma', 'P', 'region_of_attraction')}


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.ros
def test_unreachable_spec_names_the_line_and_writes_nothing(tmp_path: Path) -> None:
    run = run_executable('design', ['--config', str(CONFIG), '--output', 'spec.yaml',
                                    '--quiet', '--spec', 'cart_step.rise_time_s=0.05',
                                    '--spec', 'search.decay_rates=[2.0, 4.0, 20.0]',
                                    '--spec', 'search.sector_degs=[60.0]'],
                         timeout=CLI_TIMEOUT_S, cwd=tmp_path)
    assert run.returncode == 1, run.stdout + run.stderr
    assert 'NOT MET' in run.stdout and 'rise time' in run.stdout
    assert 'best compromise' in run.stdout
    assert not (tmp_path / 'spec.yaml').exists()


def test_verified_loop_applies_each_command_one_period_late() -> None:
    """delay_samples = 1: the command from x_k is applied over [t_k+1, t_k+2]."""
    from ipc_control.study.spec_verify import spec_loop
    from ipc_lmi.physical import load_physical_params
    from ipc_sim.closed_loop import ClosedLoopSimulator

    params = load_physical_params(CONFIG.parent / 'physical.yaml')
    gain = np.array([46.7, 26.4, 62.7, 12.5])
    with ClosedLoopSimulator(params, spec_loop(SPEC)) as sim:
        run = sim.run(gain, [0.0, 0.0, 0.1, 0.0], 0.05)
    assert run.voltage[0] == 0.0
    np.testing.assert_allclose(run.voltage[1:], run.states[:-1] @ gain, rtol=1e-12)
