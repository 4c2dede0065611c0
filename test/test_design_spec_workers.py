"""
The spec design's candidates give the same bits on 1 process, 2 local processes and Dask.

Each pole region is one task with its own LMI designer and its own pybullet robot
(``design.spec.design_candidate``), mapped by ``ipc_lmi.task_map.map_chunks`` and put back in
grid order; the candidates (gain, certificate, every measured line) and the written gain file
must therefore be identical whatever runs them. A small grid keeps it fast: the shipped
design's chosen region (5 1/s, 45 deg), a slower one, and one too fast for the supply (its LMI
is infeasible: the dropped path). Every robot is closed after its candidate.
"""
from __future__ import annotations

import functools
from pathlib import Path

from ipc_control.cli.design_spec import run_spec
from ipc_control.design.config import load_design_config
from ipc_control.design.spec import Candidate, parse_spec, spec_search, spec_with_overrides
from ipc_control.study.spec_verify import robot_verifier
from ipc_lmi.physical import load_physical_params
import numpy as np
import pybullet
import pytest

ROOT = Path(__file__).resolve().parent.parent
CONFIG = load_design_config(ROOT / 'config' / 'design_spec.yaml')
PARAMS = load_physical_params(ROOT / 'config' / 'physical.yaml')
GRID = ['search.decay_rates=[2.0, 5.0, 20.0]', 'search.sector_degs=[45.0]']
SPEC = parse_spec(spec_with_overrides(CONFIG.spec, GRID), 'test')
CLIENT_IDS = range(64)   # pybullet hands out the lowest free client id: a leak shows here


def _connected() -> list[int]:
    return [i for i in CLIENT_IDS if pybullet.isConnected(physicsClientId=i)]


def _search(**where: object) -> tuple[Candidate, ...]:
    verifier = functools.partial(robot_verifier, PARAMS, SPEC, CONFIG.rate_hz)
    return spec_search(SPEC, CONFIG.a, CONFIG.b, CONFIG.q, CONFIG.r, verifier, CONFIG.rate_hz,
                       **where).candidates


def _assert_identical(left: tuple[Candidate, ...], right: tuple[Candidate, ...]) -> None:
    assert len(left) == len(right) == len(SPEC.grid.regions())
    for one, other in zip(left, right):
        assert (one.region, one.dropped, one.lines) == (other.region, other.dropped,
                                                        other.lines)
        assert (one.result is None) == (other.result is None)
        if one.result is not None and other.result is not None:
            for name in ('K', 'P', 'eigenvalues'):
                assert np.array_equal(getattr(one.result, name), getattr(other.result, name))
            assert (one.result.gamma, one.result.status, one.result.worst_residual) == (
                other.result.gamma, other.result.status, other.result.worst_residual)


@pytest.fixture(scope='module')
def single() -> tuple[Candidate, ...]:
    before = _connected()
    candidates = _search(workers=1)
    assert _connected() == before          # every candidate's robot was closed
    return candidates


def test_the_small_grid_has_a_met_a_measured_and_a_dropped_candidate(
        single: tuple[Candidate, ...]) -> None:
    assert [c.dropped is None for c in single] == [True, True, False]
    assert single[1].met and single[2].dropped.startswith('LMI')


def test_two_local_processes_agree_bitwise(single: tuple[Candidate, ...]) -> None:
    _assert_identical(_search(workers=2), single)


def test_dask_local_cluster_agrees_bitwise(single: tuple[Candidate, ...]) -> None:
    distributed = pytest.importorskip('distributed')
    before = _connected()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            assert len(client.scheduler_info()['workers']) == 2
            candidates = _search(client=client)
    _assert_identical(candidates, single)
    assert _connected() == before          # the workers' robots (threads here) were closed


def test_written_gain_file_is_the_same_for_1_and_2_workers(tmp_path: Path) -> None:
    files = {}
    for workers in (1, 2):
        files[workers] = tmp_path / f'gain_{workers}.yaml'
        met, text = run_spec(CONFIG, GRID, files[workers], 'test', quiet=True, workers=workers)
        assert met, text
        assert f'on {workers} local process(es)' in text
    assert files[1].read_bytes() == files[2].read_bytes()
