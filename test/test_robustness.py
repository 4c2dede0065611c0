"""The Monte-Carlo robustness sweep against cases with known answers."""
from __future__ import annotations

from pathlib import Path

from ipc_control.design.model import PAPER_K
from ipc_control.design.robustness import (
    DEFAULT_SPREAD, is_stabilised, robustness_sweep, sample_plants)
from ipc_lmi.physical import load_physical_params
import numpy as np
import pytest

CONFIG = Path(__file__).resolve().parent.parent / 'config'
PARAMS = load_physical_params(CONFIG / 'physical.yaml')


def test_zero_gain_never_stabilises_the_unstable_pendulum() -> None:
    result = robustness_sweep({'zero': np.zeros(4)}, PARAMS, n_samples=50)
    assert result.stabilised['zero'] == 0


def test_paper_gain_stabilises_every_plant_of_a_zero_width_box() -> None:
    spread = {name: 0.0 for name in DEFAULT_SPREAD}
    result = robustness_sweep({'paper': PAPER_K}, PARAMS, n_samples=20, spread=spread)
    assert result.share('paper') == 1.0


def test_destabilising_gain_is_caught() -> None:
    flipped = PAPER_K * np.array([1.0, 1.0, -1.0, 1.0])  # wrong sign on theta: unstable
    a, b = sample_plants(PARAMS, 1, {'rod_mass': 0.0}, seed=0)[0]
    assert is_stabilised(PAPER_K, a, b, 200.0)
    assert not is_stabilised(flipped, a, b, 200.0)


def test_samples_stay_in_the_box_and_repeat_with_the_seed() -> None:
    first = sample_plants(PARAMS, 30, {'rod_mass': 0.2}, seed=7)
    again = sample_plants(PARAMS, 30, {'rod_mass': 0.2}, seed=7)
    other = sample_plants(PARAMS, 30, {'rod_mass': 0.2}, seed=8)
    assert all(np.array_equal(a1, a2) for (a1, _), (a2, _) in zip(first, again))
    assert not all(np.array_equal(a1, a2) for (a1, _), (a2, _) in zip(first, other))
    lo = [sample_plants(PARAMS.scaled(rod_mass=f), 1, {}, 0)[0][0][3, 2] for f in (0.8, 1.2)]
    values = [a[3, 2] for a, _ in first]
    assert min(lo) - 1e-9 <= min(values) and max(values) <= max(lo) + 1e-9


@pytest.mark.parametrize('spread', [0.9, 0.95])
def test_wider_boxes_are_harder(spread: float) -> None:
    """
    The paper's gain holds every plant of a +-10 % box and loses some of a much wider one.

    Measured with these 200 samples (seed 1): all of them up to +-70 % on rod mass and motor
    force constant, 91 % at +-90 %, 88 % at +-95 %. A sweep that never reported a loss, or
    always one, fails here.
    """
    box = {name: spread for name in ('rod_mass', 'motor_alpha')}
    narrow = robustness_sweep({'k': PAPER_K}, PARAMS, 200,
                              {name: 0.1 for name in box}, seed=1).share('k')
    wide = robustness_sweep({'k': PAPER_K}, PARAMS, 200, box, seed=1).share('k')
    assert narrow == 1.0
    assert 0.5 < wide < narrow
