"""The model: config/physical.yaml linearises to the paper's A and B; bad parameters fail."""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ipc_control.design.model import linearise, PAPER_A, PAPER_B
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import load_physical_params, PhysicalParams
import numpy as np
import pytest

PHYSICAL_FILE = Path(__file__).resolve().parent.parent / 'config' / 'physical.yaml'
# The 0.5% per entry; measured 0.035 % on A, 0.037 % on B (the paper's rounding).
RELATIVE_TOLERANCE = 5e-3
# 1/s, of the paper's A, printed to two decimals (rounding <= 0.005): abs 0.01 below. The
# paper's A gives 5.1008, config/physical.yaml's 5.0997.
PAPER_UNSTABLE_POLE = 5.10


@pytest.fixture
def params() -> PhysicalParams:
    return load_physical_params(PHYSICAL_FILE)


def test_physical_file_reproduces_paper_a_and_b(params: PhysicalParams) -> None:
    a, b = linearise(params)
    for name, ours, paper in (('A', a, PAPER_A), ('B', b, PAPER_B)):
        assert ours.shape == paper.shape
        zero = paper == 0.0
        assert np.all(ours[zero] == 0.0), f'{name}: structural zeros differ'
        relative = np.abs(ours[~zero] - paper[~zero]) / np.abs(paper[~zero])
        assert np.max(relative) < RELATIVE_TOLERANCE, f'{name} off by {relative.max():.2e}'


def test_paper_model_has_the_unstable_pole_of_the_design_notes(params: PhysicalParams) -> None:
    for a in (PAPER_A, linearise(params)[0]):
        assert np.max(np.linalg.eigvals(a).real) == pytest.approx(PAPER_UNSTABLE_POLE, abs=0.01)


def test_only_ratios_matter(params: PhysicalParams) -> None:
    """Scaling every mass and the motor constants together leaves A and B unchanged."""
    factor = 3.0
    scaled = params.scaled(cart_mass=factor, rod_mass=factor, motor_alpha=factor,
                           motor_beta=factor)
    for ours, theirs in zip(linearise(params), linearise(scaled)):
        # The same ratios in floating point: equal to round-off (1e-16), hence 1e-12.
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)


def test_sign_convention(params: PhysicalParams) -> None:
    """+V accelerates the cart to +x and tips thetaddot negative (design notes, section 2)."""
    _, b = linearise(params)
    assert b[1, 0] > 0.0 and b[3, 0] < 0.0


def test_rod_inertia_about_pivot(params: PhysicalParams) -> None:
    expected = 4.0 / 3.0 * params.rod_mass * params.rod_half_length ** 2
    assert params.rod_inertia_about_pivot == pytest.approx(expected)


def test_scaled_multiplies_the_named_fields(params: PhysicalParams) -> None:
    scaled = params.scaled(rod_mass=1.2)
    assert scaled.rod_mass == pytest.approx(1.2 * params.rod_mass)
    assert scaled.cart_mass == params.cart_mass
    with pytest.raises(ConfigError, match='unknown physical parameter'):
        params.scaled(wheel_radius=2.0)


@pytest.mark.parametrize('field, value', [
    ('rod_mass', -0.23), ('rod_mass', 0.0), ('cart_mass', float('nan')),
    ('motor_alpha', float('inf')), ('motor_beta', '8.4'), ('gravity', True)])
def test_invalid_parameter_values_are_refused(params: PhysicalParams, field: str,
                                              value: object) -> None:
    values = asdict(params)
    values[field] = value
    with pytest.raises(ConfigError, match=field):
        PhysicalParams(**values)


def test_from_mapping_names_unknown_and_missing_fields(params: PhysicalParams) -> None:
    values = asdict(params)
    with pytest.raises(ConfigError, match='unknown field.*wheel_radius'):
        PhysicalParams.from_mapping({**values, 'wheel_radius': 0.03})
    del values['rod_mass']
    with pytest.raises(ConfigError, match='missing field.*rod_mass'):
        PhysicalParams.from_mapping(values)
    with pytest.raises(ConfigError, match='expected a mapping'):
        PhysicalParams.from_mapping([1.0, 2.0])


def test_gravity_defaults_when_omitted(params: PhysicalParams) -> None:
    values = asdict(params)
    del values['gravity']
    assert PhysicalParams.from_mapping(values).gravity == pytest.approx(9.81)


def test_load_reports_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='cannot read'):
        load_physical_params(tmp_path / 'absent.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('rod_mass: [1, 2\n  ::: [[[')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_physical_params(bad)
