"""The design configuration: the shipped file is the paper's case; every bad field is named."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ipc_control.design.config import load_design_config, parse_design_config
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_Q
from ipc_control.design.request import DesignRequest, ROBUST_FIELDS, ROBUST_PREFIX
from ipc_lmi.errors import ConfigError, DesignInputError
import numpy as np
import pytest
import yaml

CONFIG_DIR = Path(__file__).resolve().parent.parent / 'config'
VALID = {
    'plant': {'preset': 'paper'},
    'q': [100.0, 1.0, 2000.0, 1.0],
    'r': 1.0,
    'x0': [0.0, 0.0, 0.1, 0.0],
}


def parse(data: Any) -> Any:
    return parse_design_config(data, 'test.yaml', CONFIG_DIR)


def test_shipped_config_is_the_papers_case() -> None:
    config = load_design_config(CONFIG_DIR / 'design.yaml')
    np.testing.assert_array_equal(config.a, PAPER_A)
    np.testing.assert_array_equal(config.b, PAPER_B)
    np.testing.assert_array_equal(config.q, PAPER_Q)
    assert config.r == 1.0
    np.testing.assert_array_equal(config.x0, [0.0, 0.0, 0.1, 0.0])
    assert config.rate_hz == 200.0
    assert config.options.decay_rate == 0.0 and config.options.v_max is None
    assert config.options.vertices == ()


def test_physical_plant_file_relative_to_the_config() -> None:
    config = parse({**VALID, 'plant': {'physical_params_file': 'physical.yaml'}})
    # The 0.5 % per entry of the paper's A (test_model.py; 0.035 % measured).
    np.testing.assert_allclose(config.a, PAPER_A, rtol=5e-3, atol=1e-12)
    assert 'physical.yaml' in config.plant


def test_inline_physical_plant_with_robust_ranges() -> None:
    inline = yaml.safe_load((CONFIG_DIR / 'physical.yaml').read_text())
    config = parse({**VALID, 'plant': {'physical_params': inline},
                    'options': {'robust_rod_mass': [0.8, 1.2], 'robust_motor_alpha': [0.9, 1.1],
                                'decay_rate': 0.5, 'v_max_bound': 12}})
    assert len(config.options.vertices) == 4
    assert config.options.v_max == 12.0 and config.options.decay_rate == 0.5
    assert config.robust_ranges == {'rod_mass': (0.8, 1.2), 'motor_alpha': (0.9, 1.1)}


def test_full_q_matrix_is_accepted() -> None:
    config = parse({**VALID, 'q': PAPER_Q.tolist()})
    np.testing.assert_array_equal(config.q, PAPER_Q)


@pytest.mark.parametrize('change, field', [
    ({'q': [1.0, 2.0, 3.0]}, "'q'"),
    ({'q': [1.0, 2.0, 'x', 4.0]}, "'q'"),
    ({'q': [1.0, -2.0, 3.0, 4.0]}, "'q'"),
    ({'q': [[1.0, 2.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0]]}, "'q'"),
    ({'r': -1.0}, "'r'"),
    ({'r': '1e3'}, "'r'.*write 1000.0 or 1.0e\\+3"),
    ({'r': True}, "'r'"),
    ({'x0': [0.0, 0.0, 0.0, 0.0]}, "'x0'"),
    ({'x0': [0.0, 0.1]}, "'x0'"),
    ({'rate_hz': 0.0}, "'rate_hz'"),
    ({'plant': {'preset': 'moon'}}, "'plant.preset'"),
    ({'plant': {}}, "'plant'"),
    ({'plant': {'preset': 'paper', 'physical_params_file': 'physical.yaml'}}, "'plant'"),
    ({'plant': {'physical_params_file': 'absent.yaml'}}, "'plant.physical_params_file'"),
    ({'plant': {'physical_params': {'rod_mass': 1.0}}}, "'plant.physical_params'"),
    ({'plant': {'flavour': 'paper'}}, "'plant.flavour'"),
    ({'options': {'decay_rate': -1.0}}, "'options.decay_rate'"),
    ({'options': {'v_max': 12.0}}, "'options.v_max': renamed: write v_max_bound"),
    ({'options': {'robust_ranges': {}}}, "'options.robust_ranges': renamed: write robust_"),
    ({'options': {'v_max_bound': -1.0}}, "'options.v_max_bound'"),
    ({'options': {'v_max_bound': None}}, "'options.v_max_bound'"),
    ({'options': {'colour': 1}}, "'options.colour'"),
    ({'options': {'robust_rod_mass': [1.2, 0.8]}}, "'options.robust_rod_mass'"),
    ({'options': {'robust_rod_mass': [0.8, 1.2]}}, "'options.robust_rod_mass': scales"),
    ({'options': {'robust_wheel': [0.8, 1.2]}}, "'options.robust_wheel'"),
    ({'options': {'robust_rod_mass': [0.01, 1.2]}}, "'options.robust_rod_mass'.*plausible"),
    ({'gain': 3}, "'gain'"),
])
def test_bad_field_is_named(change: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=f'field {field}'):
        parse({**VALID, **change})


@pytest.mark.parametrize('missing', ['plant', 'q', 'r', 'x0'])
def test_missing_field_is_named(missing: str) -> None:
    data = {key: value for key, value in VALID.items() if key != missing}
    with pytest.raises(ConfigError, match=f"field '{missing}': missing"):
        parse(data)


def test_not_a_mapping() -> None:
    with pytest.raises(ConfigError, match='top level'):
        parse([1, 2, 3])


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='cannot read design config'):
        load_design_config(tmp_path / 'absent.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('q: [1, 2\n  ::: [[[')
    with pytest.raises(ConfigError, match='not valid YAML') as caught:
        load_design_config(bad)
    assert '\n' not in str(caught.value)


@pytest.mark.parametrize('name, good, bad', [
    ('r', 1.0, 1.0e13), ('r', 1.0, 1.0e-13), ('decay_rate', 0.0, -0.5),
    ('v_max_bound', 0.0, -2.0), ('x0', [0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 2.0, 0.0]),
    ('q', [100.0, 1.0, 2000.0, 1.0], [1.0e13, 1.0, 1.0, 1.0]),
    ('robust_rod_mass', [], [0.8, 20.0]),
])
def test_the_config_and_the_gain_service_refuse_alike(name: str, good: Any, bad: Any) -> None:
    """One check per input: the same value is refused with the same words both ways."""
    parameters = {'q': [100.0, 1.0, 2000.0, 1.0], 'q_full': [], 'r': 1.0,
                  'x0': [0.0, 0.0, 0.1, 0.0], 'decay_rate': 0.0, 'v_max_bound': 0.0,
                  **{ROBUST_PREFIX + field: [] for field in ROBUST_FIELDS}}
    DesignRequest.from_parameters({**parameters, name: good})
    with pytest.raises(DesignInputError) as by_parameter:
        DesignRequest.from_parameters({**parameters, name: bad})
    inline = yaml.safe_load((CONFIG_DIR / 'physical.yaml').read_text())
    data = {**VALID, 'plant': {'physical_params': inline}}
    if name in ('r', 'x0', 'q'):
        data[name] = bad
    else:
        data['options'] = {name: bad}
    with pytest.raises(ConfigError) as by_config:
        parse(data)
    assert str(by_parameter.value) in str(by_config.value)
