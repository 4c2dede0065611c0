"""The gain service's design inputs: checks, conversion and DPP re-use (pure, no ROS)."""
from __future__ import annotations

import math

from ipc_control.design.model import PAPER_Q
from ipc_control.design.request import DESIGN_PARAMETERS, DesignRequest
from ipc_lmi.errors import DesignInputError
from ipc_lmi.physical import default_config_dir, load_physical_params
import numpy as np
import pytest

DEFAULTS = {
    'q': [100.0, 1.0, 2000.0, 1.0], 'q_full': [], 'r': 1.0, 'x0': [0.0, 0.0, 0.1, 0.0],
    'decay_rate': 0.0, 'v_max_bound': 0.0, 'robust_cart_mass': [], 'robust_rod_mass': [],
    'robust_rod_half_length': [], 'robust_motor_alpha': [], 'robust_motor_beta': [],
}


def request(**changes: object) -> DesignRequest:
    return DesignRequest.from_parameters({**DEFAULTS, **changes})


def test_defaults_are_the_papers_problem() -> None:
    assert set(DEFAULTS) == set(DESIGN_PARAMETERS)
    made = request()
    assert np.array_equal(made.q_matrix, PAPER_Q.diagonal())
    assert made.q_matrix.shape == (4,) and made.r == 1.0
    options = made.options(load_physical_params(default_config_dir() / 'physical.yaml'))
    assert options.decay_rate == 0.0 and options.v_max is None and options.vertices == ()


@pytest.mark.parametrize('changes, message', [
    ({'q': [-1.0, 1.0, 1.0, 1.0]}, 'entries >= 0'),
    ({'q': [math.nan, 1.0, 1.0, 1.0]}, 'non-finite'),
    ({'q': [1.0, 1.0]}, '4 entries'),
    ({'q': [1, 1, 1, 1]}, 'write 1.0, not 1'),
    ({'q': [0.0, 0.0, 0.0, 0.0]}, 'all zeros'),
    ({'q_full': [1.0] * 15}, '16 entries'),
    ({'q_full': [0.0] * 16}, 'all zeros'),
    ({'r': 0.0}, 'r must be > 0'),
    ({'r': 1}, 'write 1.0, not 1'),
    ({'r': math.inf}, 'finite'),
    ({'x0': [0.0, 0.0, 0.0, 0.0]}, 'x0 must not be all zeros'),
    ({'decay_rate': -0.5}, 'decay_rate must be >= 0'),
    ({'v_max_bound': -1.0}, 'v_max_bound must be >= 0'),
    ({'robust_rod_mass': [0.8]}, '2 entries'),
    ({'robust_rod_mass': [1.1, 1.2]}, '0 < low <= 1 <= high'),
    ({'robust_motor_alpha': [0.0, 1.2]}, '0 < low <= 1 <= high'),
    # Issue 14 item 2/3: values that crashed the gain service or were accepted.
    ({'robust_rod_mass': [0.5, 1e160]}, 'plausible range of factors'),
    ({'robust_rod_mass': [0.5, 1e300]}, 'plausible range of factors'),
    ({'robust_rod_half_length': [0.5, 1e300]}, 'plausible range of factors'),
    ({'robust_rod_half_length': [1e-300, 1.0]}, 'plausible range of factors'),
    ({'robust_rod_mass': [1e-300, 1.0]}, 'plausible range of factors'),
    ({'robust_cart_mass': [1e-300, 1.0]}, 'plausible range of factors'),
    ({'x0': [0.0, 0.0, 1e300, 0.0]}, 'x0 entry 2'),
    ({'x0': [0.0, 0.0, 1e154, 0.0]}, 'x0 entry 2'),
    ({'x0': [11.0, 0.0, 0.0, 0.0]}, 'x0 entry 0'),
    ({'x0': [1e-300, 0.0, 0.0, 0.0]}, 'too small'),
    ({'q': [1e300, 1.0, 1.0, 1.0]}, 'plausible range'),
    ({'r': 1e300}, 'plausible range'),
    ({'q_full': ''}, 'list of doubles'),
])
def test_bad_inputs_name_the_parameter(changes, message) -> None:
    with pytest.raises(DesignInputError, match=message.replace('.', r'\.')):
        request(**changes)


def test_empty_list_and_missing_value_mean_unused() -> None:
    assert request(q_full=None, robust_rod_mass=None).robust == ()
    assert request(q_full=b'').q_full == ()


def test_full_q_replaces_the_diagonal() -> None:
    full = np.diag([400.0, 1.0, 2000.0, 1.0])
    made = request(q_full=full.ravel().tolist())
    assert np.array_equal(made.q_matrix, full)


def test_options_key_separates_re_solves_from_rebuilds() -> None:
    base = request()
    assert request(q=[400.0, 1.0, 2000.0, 1.0], r=2.0).options_key() == base.options_key()
    assert request(decay_rate=1.0).options_key() != base.options_key()
    assert request(v_max_bound=12.0).options_key() != base.options_key()
    assert request(robust_rod_mass=[0.8, 1.2]).options_key() != base.options_key()


def test_robust_ranges_make_a_polytope_and_bound_an_input() -> None:
    made = request(robust_rod_mass=[0.8, 1.2], robust_motor_alpha=[0.9, 1.1], v_max_bound=12.0)
    options = made.options(load_physical_params(default_config_dir() / 'physical.yaml'))
    assert len(options.vertices) == 4 and options.v_max == 12.0
    assert 'robust_rod_mass=[0.8, 1.2]' in made.describe()


def test_plausible_robust_factors_are_accepted() -> None:
    """The edges of the plausible range are factors a user may mean (a 10x heavier rod)."""
    assert request(robust_rod_mass=[0.1, 10.0]).robust == (('rod_mass', 0.1, 10.0),)
