"""docs/architecture.md's path of ``q`` is the one ``python -m bench.trace_q`` records."""
from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess
import sys

from node_process import ros_env
import pytest

ROOT = Path(__file__).resolve().parent.parent
ARCHITECTURE = ROOT / 'docs' / 'architecture.md'
TIMEOUT_S = 180.0

pytestmark = pytest.mark.ros


def documented_path() -> list[str]:
    """Return the file each numbered step of the documented path starts with."""
    section = ARCHITECTURE.read_text().split('## Following `q`')[1].split('\n## ')[0]
    return re.findall(r'^\s*\d+\. `([^`]+\.py)`', section, re.MULTILINE)


def traced(tmp_path: Path) -> dict[str, dict[str, object]]:
    out = tmp_path / 'trace_q.json'
    done = subprocess.run([sys.executable, '-m', 'bench.trace_q', '--out', str(out)],
                          capture_output=True, text=True, timeout=TIMEOUT_S, cwd=ROOT,
                          env=ros_env())
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return json.loads(out.read_text())


def test_the_documented_path_is_the_traced_one_in_its_order(tmp_path: Path) -> None:
    steps = documented_path()
    assert len(steps) >= 8, steps
    phases = list(traced(tmp_path).values())
    # Both phases in order: q to the gain in force, then the next state to the command.
    files = [entry['file'] for phase in phases for entry in phase['path']]  # type: ignore
    positions = [files.index(step) for step in steps if step in files]
    missing = [step for step in steps if step not in files]
    assert missing == [], f'documented but not on the traced path: {missing}'
    assert positions == sorted(positions), f'documented order differs: {steps} vs {files}'
    counts = re.search(r'\*\*(\d+) files, (\d+) functions\*\* from the set', ARCHITECTURE
                       .read_text())
    assert counts is not None
    # The count printed in the docs is this tree's (a refactor that adds hops shows here).
    assert int(counts.group(1)) == phases[0]['files'], phases[0]['files']


def test_the_step_scan_sees_a_numbered_list() -> None:
    assert documented_path()[:2] == ['ipc_lmi/ros/parameter_services.py',
                                     'ipc_control/nodes/gain_service.py']
