"""What every benchmark shares: where results go, its ROS domains, how a result is saved."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / 'results'
# Tests use domains 1..100, the acceptance checks 120..219, the demo 220..232.
BENCH_DOMAINS = range(101, 120)
# Where a process test appends its measurements when make reliability runs it (a JSON line each).
PROBE_LOG_ENV = 'IPC_LMI_PROBE_LOG'


def record_probe(probe: str, **values: object) -> None:
    """Append a measurement for ``make reliability`` when it asks (PROBE_LOG_ENV is set)."""
    path = os.environ.get(PROBE_LOG_ENV)
    if path:
        with open(path, 'a') as stream:
            stream.write(json.dumps({'probe': probe, **values}) + '\n')


def save_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` (folders created) and say where."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + '\n')
    print(f'saved {path}')
