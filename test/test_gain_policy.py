"""
One gain policy for the gain service and the controller (issue "One source of truth", item 1).

The service refuses what the controller would refuse.

The controller's margins (``min_decay_rate``, ``max_spectral_radius``) were its own parameters
while the service checked every design with the default margins: a gain the service accepted
could be refused by a controller with stricter margins. Both nodes now declare the margins from
the same entries (``gain_check.GAIN_POLICY_PARAMETERS``), build the same ``GainPolicy`` from
them and take their values from one shipped file (``config/gain_policy.yaml``).
"""
from __future__ import annotations

from pathlib import Path

from ipc_control.design.gain_check import (
    check_gain, DEFAULT_GAIN_LIMIT, DEFAULT_GAIN_POLICY, DEFAULT_MAX_SPECTRAL_RADIUS,
    DEFAULT_MIN_DECAY_RATE, gain_policy_from, GAIN_POLICY_PARAMETERS, GainPolicy)
from ipc_control.design.lmi import LmiDesigner
from ipc_control.design.model import linearise
from ipc_control.design.session import DesignSession
from ipc_control.nodes import controller, gain_service
from ipc_lmi.errors import ConfigError, GainRejectedError
from ipc_lmi.parameters import defaults
from ipc_lmi.physical import default_config_dir, load_physical_params
from node_process import run_executable
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
RATE_HZ = 200.0
DEFAULTS = {
    'q': [100.0, 1.0, 2000.0, 1.0], 'q_full': [], 'r': 1.0, 'x0': [0.0, 0.0, 0.1, 0.0],
    'decay_rate': 0.0, 'v_max_bound': 0.0, 'robust_cart_mass': [], 'robust_rod_mass': [],
    'robust_rod_half_length': [], 'robust_motor_alpha': [], 'robust_motor_beta': [],
}
# A lighter x weight: LQR's slowest pole is then about -0.22 1/s (the shipped design's is
# -1.17). Both pass the default margin of 0.1 1/s; the stricter controller below asks 0.5 1/s,
# halfway between, so neither figure is near the line (their digits do not matter).
SLOW_Q = [1.0, 1.0, 2000.0, 1.0]
STRICT_DECAY_RATE = 0.5
START_TIMEOUT = 60.0


@pytest.fixture(scope='module')
def plant() -> tuple[np.ndarray, np.ndarray, object]:
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    a, b = linearise(params)
    return a, b, params


def strict_controller_policy() -> GainPolicy:
    """Return the policy a controller builds with min_decay_rate:=STRICT_DECAY_RATE."""
    values = {**defaults(controller.PARAMETER_TABLE), 'min_decay_rate': STRICT_DECAY_RATE}
    return gain_policy_from(values.__getitem__)


def slow_gain(plant) -> np.ndarray:
    """Return the gain the default service designs for SLOW_Q."""
    a, b, _ = plant
    return LmiDesigner(a, b, rate_hz=RATE_HZ).solve(np.diag(SLOW_Q), 1.0, DEFAULTS['x0']).K


def test_both_nodes_declare_the_policy_from_the_same_entries() -> None:
    for spec in GAIN_POLICY_PARAMETERS:
        assert controller.PARAMETER_TABLE[spec.name] is spec
        assert gain_service.PARAMETER_TABLE[spec.name] is spec
        assert spec.read_only
    # Their defaults are the policy's, so both nodes start with the same one.
    for table in (controller.PARAMETER_TABLE, gain_service.PARAMETER_TABLE):
        assert gain_policy_from(defaults(table).__getitem__) == DEFAULT_GAIN_POLICY
    assert DEFAULT_GAIN_POLICY == GainPolicy(
        DEFAULT_GAIN_LIMIT, DEFAULT_MIN_DECAY_RATE, DEFAULT_MAX_SPECTRAL_RADIUS)


def test_the_shipped_policy_file_is_the_default_policy() -> None:
    values = yaml.safe_load((ROOT / 'config' / 'gain_policy.yaml').read_text())[
        '/**']['ros__parameters']
    assert gain_policy_from(values.__getitem__) == DEFAULT_GAIN_POLICY


def test_a_gain_the_default_service_accepts_a_strict_controller_refuses(plant) -> None:
    """The old gap: the default designer passes it, the controller's own check does not."""
    a, b, _ = plant
    gain = slow_gain(plant)
    check_gain(gain, a, b, RATE_HZ)   # the default policy: accepted
    with pytest.raises(GainRejectedError, match='min_decay_rate'):
        check_gain(gain, a, b, RATE_HZ, strict_controller_policy())


def test_a_designer_with_the_controllers_policy_refuses_that_gain(plant) -> None:
    a, b, _ = plant
    designer = LmiDesigner(a, b, rate_hz=RATE_HZ, policy=strict_controller_policy())
    assert designer.policy.min_decay_rate == STRICT_DECAY_RATE
    designer.solve(np.diag(DEFAULTS['q']), 1.0, DEFAULTS['x0'])   # -1.17 1/s: fine
    with pytest.raises(GainRejectedError, match='min_decay_rate'):
        designer.solve(np.diag(SLOW_Q), 1.0, DEFAULTS['x0'])


def test_a_session_with_the_controllers_policy_refuses_what_the_controller_would(
        plant, tmp_path: Path) -> None:
    a, b, params = plant
    relaxed = DesignSession(a, b, params, RATE_HZ, DEFAULTS)
    strict = DesignSession(a, b, params, RATE_HZ, DEFAULTS, strict_controller_policy())
    assert relaxed.policy == DEFAULT_GAIN_POLICY
    assert strict.policy == strict_controller_policy()
    # A design: the default session accepts it, the strict one refuses it and keeps its gain.
    assert relaxed.propose({'q': SLOW_Q}).accepted
    kept = strict.published_gain.copy()
    refused = strict.propose({'q': SLOW_Q})
    assert not refused.accepted and 'min_decay_rate' in refused.message, refused.message
    assert strict.commit() is None and np.array_equal(strict.published_gain, kept)
    # A gain file with that gain: the same.
    slow = tmp_path / 'slow.yaml'
    slow.write_text(f'K: {[float(k) for k in slow_gain(plant)]}\n')
    assert relaxed.propose({'gain_file': str(slow)}).accepted
    refused = strict.propose({'gain_file': str(slow)})
    assert not refused.accepted and 'min_decay_rate' in refused.message, refused.message
    assert strict.commit() is None and np.array_equal(strict.published_gain, kept)


@pytest.mark.parametrize('changes, message', [
    ({'min_decay_rate': -0.1}, 'min_decay_rate must be in'),
    ({'max_spectral_radius': 1.5}, 'max_spectral_radius must be in'),
    ({'gain_limit': 0.0}, 'gain_limit must be > 0'),
    ({'min_decay_rate': float('nan')}, 'finite number'),
])
def test_a_policy_out_of_range_is_refused(changes: dict[str, float], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        GainPolicy(**changes)


@pytest.mark.ros
def test_both_nodes_given_one_policy_file_refuse_the_same_gain(plant, tmp_path: Path) -> None:
    """A stricter policy file given to both: each refuses the slow gain file at start-up."""
    slow = tmp_path / 'slow.yaml'
    slow.write_text(f'K: {[float(k) for k in slow_gain(plant)]}\n')
    policy = tmp_path / 'gain_policy.yaml'
    policy.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'min_decay_rate': STRICT_DECAY_RATE, 'max_spectral_radius': 0.9999}}}))
    for node in ('controller', 'gain_service'):
        result = run_executable(node, [
            '--ros-args', '--params-file', str(policy), '-p', f'gain_file:={slow}'],
            timeout=START_TIMEOUT)
        output = result.stdout + result.stderr
        assert result.returncode == 1, f'{node} accepted the slow gain:\n{output[-2000:]}'
        assert 'min_decay_rate' in output and 'slower than the margin -0.5' in output, (
            output[-2000:])
