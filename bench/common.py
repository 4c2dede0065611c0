"""What every benchmark shares: where results go, its ROS domains, how a result is saved."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / 'results'
# Tests use domains 1..100, the acceptance checks 120..219, the demo 220..232.
BENCH_DOMAINS = range(101, 120)


def save_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` (folders created) and say where."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + '\n')
    print(f'saved {path}')
