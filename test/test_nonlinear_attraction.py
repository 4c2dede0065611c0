"""
The nonlinear region of attraction: exact model, a stored certificate that re-checks, runs.

No SDP is solved here (a certificate takes a minute or two: ``make gains``). Checked instead:
the quasi-LPV form is the nonlinear equations exactly (at random states, against the batch
simulator's accelerations) and its scheduling box holds every state of the slab; each shipped
gain file's ``region_of_attraction`` re-checks from its own numbers (every LMI rebuilt from the
file, smallest eigenvalue >= 0) and a perturbed copy does not; nonlinear runs from its
boundary (Runge-Kutta: the equations, not pybullet's integrator) all recover and keep the
promised contraction ``V(z_k) <= rho^k V(z_0)``; the linear certificate's do not.
"""
from __future__ import annotations

import copy
import itertools

from ipc_control.design.attraction import certified_ellipsoid
from ipc_control.design.gain_file import read_gain_file, set_metadata
from ipc_control.design.model import PAPER_A, PAPER_B
from ipc_control.design.nonlinear_attraction import (
    _scheduling_box, lpv_matrices, STATES, verify_document)
from ipc_control.study.attraction_check import boundary_check, CHUNK
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_sim.batch_loop import _accelerations, BatchPlants
from ipc_sim.closed_loop import LoopSettings
import numpy as np
import pytest

CONFIG = default_config_dir()
PARAMS = load_physical_params(CONFIG / 'physical.yaml')
LOOP = LoopSettings(delay_samples=1)
GAIN_FILES = ('gain.yaml', 'gain_spec.yaml')
RUNS = 300          # boundary runs per file here; make gains runs 10,000 (stored in the file)


def _region(name: str) -> tuple[np.ndarray, dict]:
    gain = read_gain_file(CONFIG / name)
    region = gain.metadata.get('region_of_attraction')
    assert isinstance(region, dict), f'{name} carries no region_of_attraction (make gains)'
    return gain.K, region


def _scheduling(theta: np.ndarray, thetadot: np.ndarray) -> np.ndarray:
    m, l, big_m = PARAMS.rod_mass, PARAMS.rod_half_length, PARAMS.cart_mass
    j = PARAMS.rod_inertia_about_pivot
    c = np.cos(theta)
    sigma = np.where(theta == 0.0, 1.0, np.sin(theta) / np.where(theta == 0.0, 1.0, theta))
    d = j * (big_m + m) - (m * l * c) ** 2
    q = np.sin(theta) * thetadot
    return np.array([1 / d, c / d, c * sigma / d, sigma / d, q / d, c * q / d])


def test_quasi_lpv_form_is_the_equations() -> None:
    rng = np.random.default_rng(1)
    states = rng.uniform([-1, -2, -0.5, -6], [1, 2, 0.5, 6], size=(200, 4))
    volts = rng.uniform(-10, 10, size=200)
    plants = BatchPlants.repeat(PARAMS, 200)
    xddot, thetaddot = _accelerations(plants, states[:, 1], states[:, 2], states[:, 3], volts,
                                      np.zeros(200))
    p = _scheduling(states[:, 2], states[:, 3])
    box = _scheduling_box(PARAMS, 0.5, 6.0)
    for row in range(200):
        a, b = lpv_matrices(PARAMS, p[:, row])
        rate = a @ states[row] + b[:, 0] * volts[row]
        assert np.allclose(rate[[1, 3]], [xddot[row], thetaddot[row]], rtol=1e-12, atol=1e-12)
        for value, (low, high) in zip(p[:, row], box):
            assert low - 1e-12 <= value <= high + 1e-12
    # the box's vertices are not one plant: the polytope is wider than the curve it covers
    assert len(list(itertools.product(*box))) == 64


@pytest.mark.parametrize('name', GAIN_FILES)
def test_stored_certificate_rechecks_from_the_file(name: str) -> None:
    gain, region = _region(name)
    assert region['states'] == list(STATES) and region['level'] > 0
    assert np.array(region['P']).shape == (5, 5)
    assert verify_document(PARAMS, gain, region, LOOP.v_max, LOOP.control_rate_hz) >= 0.0
    assert 0.0 < region['theta_max'] <= LOOP.theta_limit
    assert 0.0 < region['contraction_per_sample'] < 1.0
    bad = copy.deepcopy(region)
    bad['contraction_per_sample'] = 0.9          # a promise it cannot keep
    assert verify_document(PARAMS, gain, bad, LOOP.v_max, LOOP.control_rate_hz) < 0.0
    stored = region['boundary_check']
    assert stored['runs'] >= 10_000 and set(stored['failures'].values()) == {0}


@pytest.mark.parametrize('name', GAIN_FILES)
def test_runs_from_the_boundary_recover(name: str) -> None:
    gain, region = _region(name)
    p = np.array(region['P'])
    check = boundary_check(gain, PARAMS, p, region['level'], RUNS, LOOP, 6.0, seed=7,
                           integrator='rk4', contraction=region['contraction_per_sample'])
    assert check.failures == 0
    assert check.worst_ratio is not None and check.worst_ratio <= 1.0 + 1e-9
    # the tilt it states from rest is inside the set
    tilt = np.array([0.0, 0.0, region['tilt_from_rest'], 0.0, 0.0])
    assert tilt @ p @ tilt <= region['level']


def test_the_linear_certificate_fails_on_the_nonlinear_robot() -> None:
    gain = read_gain_file(CONFIG / 'gain.yaml').K
    _, s = certified_ellipsoid(PAPER_A, PAPER_B, gain, LOOP.v_max, LOOP.control_rate_hz)
    check = boundary_check(gain, PARAMS, np.linalg.inv(s), 1.0, RUNS, LOOP, 6.0, seed=7,
                           integrator='rk4')
    assert check.failures > RUNS // 10


def test_set_metadata_keeps_the_gain_and_refuses_k(tmp_path) -> None:
    path = tmp_path / 'gain.yaml'
    path.write_text((CONFIG / 'gain.yaml').read_text())
    before = read_gain_file(path)
    set_metadata(path, 'note', {'a': [1.0, 2.0]})
    after = read_gain_file(path)
    assert np.array_equal(after.K, before.K) and after.metadata['note'] == {'a': [1.0, 2.0]}
    with pytest.raises(ConfigError, match='does not change the gain K'):
        set_metadata(path, 'K', [0.0, 0.0, 0.0, 0.0])
    (tmp_path / 'bad.yaml').write_text('K: [1, 2]\n')
    with pytest.raises(ConfigError):
        set_metadata(tmp_path / 'bad.yaml', 'note', 1)
    assert (tmp_path / 'bad.yaml').read_text() == 'K: [1, 2]\n'


def test_boundary_runs_are_the_same_on_two_processes() -> None:
    """The boundary runs are mapped in fixed chunks like the sweep's: any executor, one answer."""
    gain, region = _region('gain.yaml')
    p = np.array(region['P'])
    args = (gain, PARAMS, p, region['level'], 2 * CHUNK + 10, LOOP, 1.0)
    one = boundary_check(*args, integrator='euler', contraction=0.9999)
    two = boundary_check(*args, integrator='euler', contraction=0.9999, workers=2)
    assert one == two
