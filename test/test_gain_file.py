"""The gain file: written atomically with its metadata, read back with every defect named."""
from __future__ import annotations

from pathlib import Path

from ipc_control.design.gain_file import read_gain_file, write_gain_file
from ipc_control.design.lmi import DesignOptions, DesignResult, LmiDesigner
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_Q
from ipc_lmi.errors import ConfigError
import numpy as np
import pytest
import yaml

SHIPPED_GAIN = Path(__file__).resolve().parent.parent / 'config' / 'gain.yaml'


@pytest.fixture(scope='module')
def result() -> DesignResult:
    return LmiDesigner(PAPER_A, PAPER_B).solve(PAPER_Q, 1.0, [0.0, 0.0, 0.1, 0.0])


def test_round_trip(tmp_path: Path, result: DesignResult) -> None:
    path = write_gain_file(tmp_path / 'gain.yaml', result, {'plant': 'preset paper'})
    read = read_gain_file(path)
    np.testing.assert_array_equal(read.K, result.K)   # full precision survives
    meta = read.metadata
    assert meta['gamma'] == result.gamma
    assert meta['status'] == 'optimal' and meta['solver'] == 'CLARABEL'
    np.testing.assert_array_equal(meta['Q'], result.Q)
    np.testing.assert_array_equal(meta['x0'], result.x0)
    eigenvalues = [complex(re, im) for re, im in meta['eigenvalues']]
    # Written at full precision: YAML floats round-trip exactly (allclose's 1e-7 is slack).
    np.testing.assert_allclose(np.sort_complex(eigenvalues), np.sort_complex(result.eigenvalues))
    assert meta['plant'] == 'preset paper'
    assert meta['options'] == {'decay_rate': 0.0, 'v_max': None, 'n_vertices': 0}
    assert list(tmp_path.iterdir()) == [path], 'no temporary file left behind'


def test_shipped_gain_file_is_a_design_of_the_paper() -> None:
    read = read_gain_file(SHIPPED_GAIN)
    assert read.metadata['status'] == 'optimal'
    # The 1e-3 per entry of the paper's printed K (which is 2e-5 off the LQR gain).
    np.testing.assert_allclose(read.K, [9.9998, 16.5573, 64.5656, 9.2759], rtol=1e-3)
    # The plain design is polished to the Riccati solution: both are stored to 10 digits and
    # agree to their rounding (5e-10); 1e-4 is the CARE bar, not their last digits.
    np.testing.assert_allclose(read.K, read.metadata['lqr_K'], rtol=1e-4)


def test_metadata_cannot_overwrite_the_result(tmp_path: Path, result: DesignResult) -> None:
    with pytest.raises(ValueError, match='overwrite'):
        write_gain_file(tmp_path / 'gain.yaml', result, {'K': [0, 0, 0, 0]})
    assert not list(tmp_path.iterdir())


def test_unwritable_folder_is_a_config_error(tmp_path: Path, result: DesignResult) -> None:
    with pytest.raises(ConfigError, match='cannot write gain file'):
        write_gain_file(tmp_path / 'absent' / 'gain.yaml', result)


def test_options_are_recorded(tmp_path: Path) -> None:
    designer = LmiDesigner(PAPER_A, PAPER_B, DesignOptions(decay_rate=1.5, v_max=12.0))
    result = designer.solve(PAPER_Q, 1.0, [0.0, 0.0, 0.1, 0.0])
    meta = read_gain_file(write_gain_file(tmp_path / 'g.yaml', result)).metadata
    assert meta['options'] == {'decay_rate': 1.5, 'v_max': 12.0, 'n_vertices': 0}


@pytest.mark.parametrize('text, reason', [
    ('K: [1, 2\n ::: [[[', 'not valid YAML'),
    ('- 1\n- 2\n', 'expected a mapping'),
    ('gamma: 2.0\n', 'no key K'),
    ('K: [1.0, 2.0, 3.0]\n', 'list of 4 numbers'),
    ('K: 5.0\n', 'list of 4 numbers'),
    ('K: [1.0, 2.0, .nan, 4.0]\n', 'finite numbers'),
    ('K: [1.0, two, 3.0, 4.0]\n', 'finite numbers'),
    ('K: [1.0, true, 3.0, 4.0]\n', 'finite numbers'),
])
def test_malformed_files_are_refused(tmp_path: Path, text: str, reason: str) -> None:
    path = tmp_path / 'gain.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=reason):
        read_gain_file(path)


def test_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='cannot read gain file'):
        read_gain_file(tmp_path / 'absent.yaml')


def test_minimal_file_reads(tmp_path: Path) -> None:
    path = tmp_path / 'gain.yaml'
    path.write_text(yaml.safe_dump({'K': [1, 2.5, 3, 4]}))
    read = read_gain_file(path)
    np.testing.assert_array_equal(read.K, [1.0, 2.5, 3.0, 4.0])
    assert read.metadata == {} and read.path == path
