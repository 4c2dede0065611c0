"""
``sweep``: the config is validated, runs are seeded by index, and every executor agrees bitwise.

The same sweep on 1 process, 2 local processes and a two-worker Dask ``LocalCluster`` must
give the same rows exactly (each run has its own stream; the chunks are fixed by the config),
and a run rerun alone (``--first I --runs 1``) must be the same row again.
"""
from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path

from ipc_control.cli import sweep as sweep_cli
from ipc_control.design.gain_file import read_gain_file
from ipc_control.study.sweep import column, run_sweep, wilson_interval
from ipc_control.study.sweep_config import load_config, parse_config
from ipc_lmi.errors import ConfigError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_USAGE
from ipc_lmi.physical import default_config_dir, load_physical_params
import numpy as np
import pytest
import yaml

CONFIG = default_config_dir()
SHIPPED = load_config(CONFIG / 'sweep.yaml')
PARAMS = load_physical_params(CONFIG / 'physical.yaml')
GAIN = [float(k) for k in read_gain_file(CONFIG / 'gain.yaml').K]
# Small and short, with every spread on; 3 chunks of 8 (the last one short).
SMALL = replace(SHIPPED, runs=20, chunk_size=8, duration=1.0,
                push=replace(SHIPPED.push, start=(0.2, 0.5)))


@pytest.fixture(scope='module')
def single() -> np.ndarray:
    return run_sweep(SMALL, GAIN, PARAMS, workers=1)


def test_two_local_processes_agree_bitwise(single: np.ndarray) -> None:
    assert np.array_equal(run_sweep(SMALL, GAIN, PARAMS, workers=2), single)


def test_dask_local_cluster_agrees_bitwise(single: np.ndarray) -> None:
    distributed = pytest.importorskip('distributed')
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            assert len(client.scheduler_info()['workers']) == 2
            rows = run_sweep(SMALL, GAIN, PARAMS, client=client)
    assert np.array_equal(rows, single)


def test_a_run_alone_is_the_same_run(single: np.ndarray) -> None:
    alone = run_sweep(replace(SMALL, runs=1), GAIN, PARAMS, first=13)
    assert np.array_equal(alone[0], single[13])
    # and the draws really differ between runs (the spreads are on)
    assert len(np.unique(column(single, 'initial_theta'))) == len(single)


def test_wilson_interval_known_values() -> None:
    low, high = wilson_interval(50, 100)
    assert (round(low, 4), round(high, 4)) == (0.4038, 0.5962)
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and round(low, 4) == 0.7225
    assert wilson_interval(0, 10)[0] == 0.0


@pytest.mark.parametrize('patch, words', [
    ({'runz': 3}, 'unknown key'),
    ({'runs': 0}, 'runs'),
    ({'parameters': {'rod_mass': [1.2, 0.8]}}, 'low 1.2 > high 0.8'),
    ({'parameters': {'wheel_mass': [0.9, 1.1]}}, 'unknown key'),
    ({'initial_state': {'theta': 0.1}}, 'list [low, high]'),
    ({'loop': {'v_max': 15.0}}, 'exceeds loop.supply_voltage'),
    ({'loop': {'physics_rate_hz': 1001.0}}, 'whole multiple'),
    ({'push': {'probability': 1.5}}, 'push.probability'),
    ({'noise': {'theta': -0.1}}, 'noise.theta'),
])
def test_bad_config_is_refused_with_its_key(patch: dict, words: str) -> None:
    data = yaml.safe_load((CONFIG / 'sweep.yaml').read_text())
    data.update(patch)
    with pytest.raises(ConfigError, match=words.replace('[', r'\[')):
        parse_config(data)


def test_cli_writes_the_table_and_reruns(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    config = tmp_path / 'sweep.yaml'
    data = yaml.safe_load((CONFIG / 'sweep.yaml').read_text())
    data.update(duration=1.0, chunk_size=4, gain_file=str(CONFIG / 'gain.yaml'))
    data['push']['start'] = [0.2, 0.5]
    config.write_text(yaml.safe_dump(data))
    out = tmp_path / 'out'
    args = ['--config', str(config), '--runs', '6', '--workers', '1', '--quiet', '--out',
            str(out)]
    assert sweep_cli.main(args) == EXIT_DONE
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['runs'] == 6 and len(summary['worst']) == 5
    assert (out / 'table.md').read_text().startswith('# Sweep on the nonlinear robot')
    assert (out / 'sweep.png').stat().st_size > 0
    rows = np.loadtxt(out / 'runs.csv', delimiter=',', skiprows=1)
    worst = summary['worst'][0]
    rerun = worst['rerun'].split('sweep ', 1)[1].split()
    assert sweep_cli.main([*rerun, '--quiet', '--no-plots', '--out', str(tmp_path / 'one')]
                          ) == EXIT_DONE
    again = np.loadtxt(tmp_path / 'one' / 'runs.csv', delimiter=',', skiprows=1)
    assert np.array_equal(again, rows[worst['index']])
    capsys.readouterr()
    bad = tmp_path / 'bad.yaml'
    bad.write_text('runs: -1\n')
    assert sweep_cli.main(['--config', str(bad), '--out', str(tmp_path / 'x')]) == EXIT_USAGE
    assert 'runs must be a whole number' in capsys.readouterr().err
    assert not (tmp_path / 'x').exists()
