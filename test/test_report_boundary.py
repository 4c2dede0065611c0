"""
The report's boundary checks are computed in the run: the shipped certificates' runs, fresh.

``make report`` reruns, for each shipped certified gain file, ``CHECK_RUNS`` (>= 10,000)
nonlinear runs from the boundary of its nonlinear certificate and as many from its gain's
linear certificate (``attraction_check.check_gain_file``) and prints them with the seed and
the time taken. Here with few runs: the record says what ran, the nonlinear certificate's runs
all recover while the linear one's do not, the counts do not depend on the number of
processes, and the Markdown shows the fresh figures, not the gain file's stored ones.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

from ipc_control.cli import report as report_cli
from ipc_control.design.gain_file import read_gain_file
from ipc_control.study.attraction_check import check_gain_file, CHECK_RUNS
from ipc_control.study.report import render_markdown
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import default_config_dir, load_physical_params
import pytest

CONFIG = default_config_dir()
PARAMS = load_physical_params(CONFIG / 'physical.yaml')
DOCS_JSON = Path(__file__).resolve().parent.parent / 'docs' / 'reproduction.json'
RUNS = 600   # two chunks of 500 (the last one short)


@pytest.fixture(scope='module')
def check() -> dict:
    return check_gain_file(CONFIG / 'gain.yaml', 'config/gain.yaml', PARAMS, runs=RUNS,
                           workers=1)


def test_the_record_says_what_ran_and_the_certificates_differ(check: dict) -> None:
    assert (check['file'], check['runs'], check['seed'], check['computed']) == (
        'config/gain.yaml', RUNS, 0, 'in this run')
    assert check['nonlinear']['failures'] == 0
    assert check['nonlinear']['max_lyapunov_ratio'] <= 1.0 + 1e-9
    assert check['linear']['failures'] > RUNS // 10   # the linear certificate's set is wrong
    assert check['elapsed_s'] > 0.0


def test_two_processes_give_the_same_counts(check: dict) -> None:
    again = check_gain_file(CONFIG / 'gain.yaml', 'config/gain.yaml', PARAMS, runs=RUNS,
                            workers=2)
    assert again['executor'] == '2 local process(es)'
    for key in ('nonlinear', 'linear'):
        assert again[key] == check[key]


def test_a_file_without_a_certificate_is_refused(tmp_path: Path) -> None:
    stored = read_gain_file(CONFIG / 'gain.yaml')
    path = tmp_path / 'plain.yaml'
    path.write_text((CONFIG / 'gain.yaml').read_text().split('region_of_attraction:')[0])
    assert read_gain_file(path).K.tolist() == stored.K.tolist()
    with pytest.raises(ConfigError, match='region_of_attraction'):
        check_gain_file(path, 'plain.yaml', PARAMS, runs=10)


def test_the_report_shows_the_fresh_checks(check: dict) -> None:
    summary = json.loads(DOCS_JSON.read_text())
    fresh = copy.deepcopy(check)
    fresh['nonlinear']['failures'] = 0
    fresh['linear']['failures'] = 4321          # a figure no gain file stores
    summary['beyond']['boundary_checks'] = {'config/gain.yaml': fresh}
    markdown = render_markdown(summary)
    assert 'computed in this run' in markdown and f'seed {check["seed"]}' in markdown
    assert f'0 / 4321 of {RUNS:,} (this run)' in markdown
    assert f"{check['elapsed_s']:.1f} s" in markdown
    del summary['beyond']['boundary_checks']
    assert '(this run)' not in render_markdown(summary)


def test_the_command_runs_at_least_ten_thousand_by_default() -> None:
    assert CHECK_RUNS >= 10_000
    assert report_cli._parser().parse_args([]).boundary_runs == CHECK_RUNS
