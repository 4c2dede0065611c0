"""The headless demo end to end: four nodes as processes, the scenario, the analysis."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from node_process import ros_env
import pytest

pytestmark = pytest.mark.ros

DEMO_TIMEOUT = 240.0  # s wall; the demo itself takes about 20 s here


@pytest.mark.timeout(300)
def test_demo_runs_every_step_and_analyses_the_bag(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, '-m', 'ipc_control.demo', '--out', str(tmp_path)],
                          capture_output=True, text=True, timeout=DEMO_TIMEOUT, env=ros_env())
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert 'DEMO OK' in done.stdout
    lines = [line.strip() for line in done.stdout.splitlines()]
    for step in ('recovered from the 0.1 rad tilt', 'settled at the 0.2 m set-point',
                 'live retune', 'must be refused', 'recovered from the push'):
        assert any(line.startswith('[ok]') and step in line for line in lines), step
    report = json.loads((tmp_path / 'report.json').read_text())
    kinds = [segment['kind'] for segment in report['segments']]
    assert kinds[:2] == ['tilt_recovery', 'cart_step'] and kinds[-1] == 'disturbance', kinds
    assert (tmp_path / 'response.png').stat().st_size > 0
