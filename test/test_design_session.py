"""The gain service's design session: propose, refuse, re-use, commit (pure, no ROS)."""
from __future__ import annotations

import array

from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.lmi import lqr_gain
from ipc_control.design.model import linearise
from ipc_control.design.session import DesignSession
from ipc_lmi.errors import DesignInputError
from ipc_lmi.physical import default_config_dir, load_physical_params
import numpy as np
import pytest

DEFAULTS = {
    'q': [100.0, 1.0, 2000.0, 1.0], 'q_full': [], 'r': 1.0, 'x0': [0.0, 0.0, 0.1, 0.0],
    'decay_rate': 0.0, 'v_max_bound': 0.0, 'robust_cart_mass': [], 'robust_rod_mass': [],
    'robust_rod_half_length': [], 'robust_motor_alpha': [], 'robust_motor_beta': [],
}
RATE_HZ = 200.0
# These designs are plain (no options): polished by Newton's method to the Riccati solution,
# they agree with SciPy's CARE to round-off (~1e-13 on any BLAS). 1e-4 is the CARE bar
# (test_lmi.CARE_TOLERANCE), not a property of the solver.
GAIN_RTOL = 1e-4


@pytest.fixture(scope='module')
def plant() -> tuple[np.ndarray, np.ndarray, object]:
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    a, b = linearise(params)
    return a, b, params


def session(plant, **changes: object) -> DesignSession:
    a, b, params = plant
    return DesignSession(a, b, params, RATE_HZ, {**DEFAULTS, **changes})


def test_start_up_design_is_the_lqr_gain(plant) -> None:
    a, b, _ = plant
    made = session(plant)
    expected = lqr_gain(a, b, np.diag(DEFAULTS['q']), 1.0)
    assert np.allclose(made.design.result.K, expected, rtol=GAIN_RTOL)
    assert made.accepted == 0 and made.rejected == 0


def test_a_refused_start_raises(plant) -> None:
    with pytest.raises(DesignInputError, match='all zeros'):
        session(plant, q=[0.0, 0.0, 0.0, 0.0])
    with pytest.raises(DesignInputError, match='missing: r'):
        DesignSession(*plant[:2], plant[2], RATE_HZ,
                      {k: v for k, v in DEFAULTS.items() if k != 'r'})


def test_proposal_applies_only_on_commit_and_reuses_the_problem(plant) -> None:
    a, b, _ = plant
    made = session(plant)
    first = made.design
    proposal = made.propose({'q': array.array('d', [400.0, 1.0, 2000.0, 1.0])})
    assert proposal.accepted and proposal.solved and 're-solved' in proposal.message
    assert made.design is first, 'a proposal must not apply before commit'
    committed = made.commit()
    assert committed is made.design and committed.designer is first.designer
    assert np.allclose(committed.result.K, lqr_gain(a, b, np.diag([400.0, 1.0, 2000.0, 1.0]),
                                                    1.0), rtol=GAIN_RTOL)
    assert made.values['q'] == [400.0, 1.0, 2000.0, 1.0] and made.accepted == 1
    assert made.commit() is None, 'one proposal commits once'


def test_changed_options_build_a_new_problem(plant) -> None:
    made = session(plant)
    first = made.design
    proposal = made.propose({'decay_rate': 1.5})
    assert proposal.accepted and 'new problem for changed options' in proposal.message
    design = made.commit()
    assert design.designer is not first.designer
    # Strict: the design asks for 1.5 (1 + 1e-3) + 1e-4 (lmi.DECAY_MARGIN_*), beyond the
    # solver's ~1e-5.
    assert max(design.result.eigenvalues.real) < -1.5


def test_equal_values_are_accepted_without_a_solve(plant) -> None:
    made = session(plant)
    first = made.design
    proposal = made.propose({'q': [100.0, 1.0, 2000.0, 1.0], 'robust_rod_mass': []})
    assert proposal.accepted and not proposal.solved and 'no new solve' in proposal.message
    assert made.commit() is None and made.design is first and made.accepted == 0


def test_a_refusal_names_what_was_asked_and_kept_and_changes_nothing(plant) -> None:
    made = session(plant)
    first = made.design
    made.propose({'q': [400.0, 1.0, 2000.0, 1.0]})  # a candidate, then a refused proposal
    proposal = made.propose({'r': 1.0, 'x0': [0.0, 0.1]})
    assert not proposal.accepted
    assert 'refused r=1, x0=[0, 0.1]' in proposal.message and '4 entries' in proposal.message
    assert 'kept r=1, x0=[0, 0, 0.1, 0]' in proposal.message and 'K=[' in proposal.message
    assert made.commit() is None, 'a refusal drops the earlier candidate'
    assert made.design is first and made.rejected == 1
    assert made.last_rejection == proposal.message


def test_infeasible_design_is_refused(plant) -> None:
    made = session(plant)
    proposal = made.propose({'v_max_bound': 0.5})
    assert not proposal.accepted and 'no gain satisfies' in proposal.message


def test_names_outside_the_design_are_ignored(plant) -> None:
    made = session(plant)
    proposal = made.propose({'rate_hz': 100.0, 'use_sim_time': True})
    assert proposal.accepted and not proposal.solved and made.commit() is None


# -- switching to a gain file (the spec-designed gain) and back ------------------------------
def test_gain_file_switches_the_published_gain_and_back(plant, tmp_path) -> None:
    made = session(plant)
    designed = made.design.result.K.copy()
    spec = read_gain_file(default_config_dir() / 'gain_spec.yaml').K
    proposal = made.propose({'gain_file': 'gain_spec.yaml'})
    assert proposal.accepted and 'gain_spec.yaml' in proposal.message
    assert np.array_equal(made.published_gain, designed), 'nothing applies before commit'
    made.commit()
    assert np.array_equal(made.published_gain, spec) and 'gain file' in made.source
    refused = made.propose({'q': [400.0, 1.0, 2000.0, 1.0]})
    assert not refused.accepted and "set gain_file to ''" in refused.message
    assert made.commit() is None and np.array_equal(made.published_gain, spec)
    back = made.propose({'gain_file': ''})
    assert back.accepted and made.commit() is not None
    assert np.array_equal(made.published_gain, designed) and made.file_gain is None


def test_a_bad_gain_file_is_refused_and_changes_nothing(plant, tmp_path) -> None:
    made = session(plant)
    designed = made.design.result.K.copy()
    unstable = tmp_path / 'unstable.yaml'
    unstable.write_text('K: [0.0, 0.0, 0.0, 0.0]\n')     # open loop: the rod falls
    for name, why in [(str(tmp_path / 'missing.yaml'), 'cannot read'),
                      (str(unstable), 'stab')]:
        proposal = made.propose({'gain_file': name})
        assert not proposal.accepted and why in proposal.message, proposal.message
        assert made.commit() is None
        assert np.array_equal(made.published_gain, designed) and made.file_gain is None
    assert made.rejected == 2


def test_an_unchanged_gain_file_value_changes_nothing(plant) -> None:
    made = session(plant)
    assert made.propose({'gain_file': ''}).accepted and made.commit() is None
    made.propose({'gain_file': 'gain_spec.yaml'})
    made.commit()
    again = made.propose({'gain_file': 'gain_spec.yaml'})
    assert again.accepted and 'no change' in again.message and made.commit() is None
    assert made.accepted == 1
