"""The installed ``design`` executable, run the way ``ros2 run ipc_lmi design`` runs it."""
from __future__ import annotations

from pathlib import Path
import subprocess

from ipc_lmi.exit_status import EXIT_FAILED, EXIT_USAGE
from node_process import run_executable
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.ros

PAPER_K = [9.9998, 16.5573, 64.5656, 9.2759]
CONFIG_DIR = Path(__file__).resolve().parent.parent / 'config'
EXIT_DESIGN_FAILED = EXIT_FAILED
EXIT_BAD_CONFIG = EXIT_USAGE
TIMEOUT = 60.0


def design(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return run_executable('design', list(args), timeout=TIMEOUT, cwd=cwd)


def write_config(folder: Path, **changes: object) -> Path:
    data = yaml.safe_load((CONFIG_DIR / 'design.yaml').read_text())
    data.update(changes)
    path = folder / 'config.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def assert_clean_refusal(run: subprocess.CompletedProcess[str], status: int, text: str,
                         folder: Path, config: Path | None = None) -> None:
    assert run.returncode == status, run.stdout + run.stderr
    assert text in run.stderr
    assert 'Traceback' not in run.stdout + run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    leftovers = sorted(p.name for p in folder.iterdir() if config is None or p != config)
    assert leftovers == [], f'files written on error: {leftovers}'


def test_default_run_reproduces_the_paper(tmp_path: Path) -> None:
    run = design(cwd=tmp_path)    # default config, default output ./runs/gain.yaml
    assert run.returncode == 0, run.stderr
    data = yaml.safe_load((tmp_path / 'runs' / 'gain.yaml').read_text())
    np.testing.assert_allclose(data['K'], PAPER_K, rtol=1e-3)
    np.testing.assert_allclose(data['K'], data['lqr_K'], rtol=1e-4)
    assert data['status'] == 'optimal' and data['solver'] == 'CLARABEL'
    for key in ('gamma', 'Q', 'R', 'x0', 'eigenvalues', 'sampled_spectral_radius', 'P',
                'accuracy', 'plant', 'config', 'options'):
        assert key in data, key
    assert data['config'].endswith('(default)')
    for text in ('K ', 'LQR', 'max relative difference', 'gamma', 'closed-loop poles',
                 'spectral radius', 'solve time', 'wrote runs/gain.yaml'):
        assert text in run.stdout, text
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob('*')) == [
        'runs', 'runs/gain.yaml']


def test_physical_plant_with_options(tmp_path: Path) -> None:
    config = write_config(
        tmp_path, plant={'physical_params_file': str(CONFIG_DIR / 'physical.yaml')},
        options={'decay_rate': 1.0, 'v_max_bound': 12.0, 'robust_rod_mass': [0.8, 1.2]})
    run = design('--config', str(config), '--output', 'robust.yaml', cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    data = yaml.safe_load((tmp_path / 'robust.yaml').read_text())
    assert data['options'] == {'decay_rate': 1.0, 'v_max': 12.0, 'n_vertices': 2}
    assert max(re for re, _ in data['eigenvalues']) < -1.0
    assert 'a difference is expected' in run.stdout


def test_missing_config(tmp_path: Path) -> None:
    run = design('--config', str(tmp_path / 'nope.yaml'), '--output', 'g.yaml', cwd=tmp_path)
    assert_clean_refusal(run, EXIT_BAD_CONFIG, 'nope.yaml', tmp_path)


def test_malformed_yaml(tmp_path: Path) -> None:
    config = tmp_path / 'bad.yaml'
    config.write_text('q: [1, 2\n  ::: [[[')
    run = design('--config', str(config), '--output', 'g.yaml', cwd=tmp_path)
    assert_clean_refusal(run, EXIT_BAD_CONFIG, 'not valid YAML', tmp_path, config)


@pytest.mark.parametrize('changes, field', [
    ({'r': -1.0}, "field 'r'"),
    ({'q': [100.0, 1.0, 2000.0]}, "field 'q'"),
    ({'options': {'v_max_bound': -3.0}}, "field 'options.v_max_bound'"),
    ({'options': {'v_max': 12.0}}, "field 'options.v_max': renamed: write v_max_bound"),
])
def test_bad_field_is_named(tmp_path: Path, changes: dict, field: str) -> None:
    config = write_config(tmp_path, **changes)
    run = design('--config', str(config), '--output', 'g.yaml', cwd=tmp_path)
    assert_clean_refusal(run, EXIT_BAD_CONFIG, field, tmp_path, config)


def test_infeasible_design_writes_nothing(tmp_path: Path) -> None:
    config = write_config(tmp_path, options={'v_max_bound': 0.5})
    run = design('--config', str(config), '--output', 'g.yaml', cwd=tmp_path)
    assert_clean_refusal(run, EXIT_DESIGN_FAILED, 'no gain satisfies', tmp_path, config)


def test_unwritable_output(tmp_path: Path) -> None:
    run = design('--output', str(tmp_path / 'absent' / 'g.yaml'), cwd=tmp_path)
    assert_clean_refusal(run, EXIT_BAD_CONFIG, 'cannot write gain file', tmp_path)


ROOT = CONFIG_DIR.parent
# Printed lines of `design` that are machine-independent by construction (polished K, rounded
# figures); the solve time is not among them.
REPRODUCIBLE_PREFIXES = ('K ', 'LQR ', 'max relative difference', 'gamma (', 'closed-loop poles',
                         'sampled loop', 'certificate ')
# The committed gain file's K is the polished Riccati solution: equal to round-off of CARE.
COMMITTED_GAIN_TOLERANCE = 1.0e-9


def test_readme_and_committed_gain_file_equal_a_fresh_design(tmp_path: Path) -> None:
    run = design(cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    readme = (ROOT / 'README.md').read_text()
    printed = [line for line in run.stdout.splitlines()
               if line.startswith(REPRODUCIBLE_PREFIXES)]
    assert len(printed) == len(REPRODUCIBLE_PREFIXES), run.stdout
    for line in printed:
        assert line in readme, f'README does not show what design prints: {line!r}'
    fresh = yaml.safe_load((tmp_path / 'runs' / 'gain.yaml').read_text())
    committed = yaml.safe_load((CONFIG_DIR / 'gain.yaml').read_text())
    np.testing.assert_allclose(committed['K'], fresh['K'], rtol=COMMITTED_GAIN_TOLERANCE)
    assert committed['certificate']['holds'] and fresh['certificate']['holds']
