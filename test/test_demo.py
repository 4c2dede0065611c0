"""The headless demo end to end: four nodes as processes, the scenario, the analysis, twice."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from node_process import ros_env
import pytest

# Two demo runs: process tests, about 40 s of wall time.
pytestmark = [pytest.mark.ros, pytest.mark.slow]

DEMO_TIMEOUT = 240.0  # s wall; one short demo takes about 15 s here


def _demo(out: Path) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(
        [sys.executable, '-m', 'ipc_control.demo', '--out', str(out), '--scenario', 'short'],
        capture_output=True, text=True, timeout=DEMO_TIMEOUT, env=ros_env())
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert 'DEMO OK' in done.stdout
    return done


def _ok(stdout: str, step: str) -> bool:
    return any(line.strip().startswith('[ok]') and step in line for line in stdout.splitlines())


@pytest.mark.timeout(2 * DEMO_TIMEOUT + 60)
def test_two_demo_runs_are_identical_and_act_at_exact_plant_times(tmp_path: Path) -> None:
    first = _demo(tmp_path)
    for step in ('recovered from the 0.1 rad tilt', 'live retune', 'must be refused',
                 'balanced throughout', 'nothing lost in the recording'):
        assert _ok(first.stdout, step), step
    # Every action at its scripted plant time, and the analysis places it there.
    for at in ('at plant time 3.000 s', 'at plant time 4.000 s', 'at plant time 5.500 s'):
        assert _ok(first.stdout, at), at
    report = json.loads((tmp_path / 'report.json').read_text())
    starts = [(s['kind'], s['t_start_s']) for s in report['segments']]
    assert starts == [('tilt_recovery', 0.0), ('cart_step', 3.0), ('tilt_recovery', 4.0),
                      ('disturbance', 5.5)], starts
    assert report['recording']['lossless']
    # Every gain is in the bag: the start-up one and the retune (a recorder matched late to the
    # latched topic would hold only the newest).
    assert report['bag']['topics']['/gain']['count'] == 2
    # The demo prints the analysis's own peak tilt.
    peak = report['run_extremes']['max_abs_theta_deg']
    assert f'max |theta| = {peak:.2f} deg' in first.stdout
    fingerprint = json.loads((tmp_path / 'fingerprint.json').read_text())
    second = _demo(tmp_path)
    assert _ok(second.stdout, 'identical to the previous run'), second.stdout[-3000:]
    assert json.loads((tmp_path / 'fingerprint.json').read_text()) == fingerprint
