"""
Benchmark of the Monte-Carlo robustness sweep: time per sample and in all, one run.

``python -m bench.bench_robustness [--samples N] [--output FILE]`` (after ``source env.sh``).
Sweeps the paper's gain over N perturbed plants (the report's ±50 % box) and writes JSON
(default ``bench/results/robustness.json``).
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
import os
from pathlib import Path
import time

from bench.common import RESULTS, save_json
from ipc_control.design.model import PAPER_K
from ipc_control.design.robustness import DEFAULT_SPREAD, robustness_sweep
from ipc_lmi.arguments import positive_int
from ipc_lmi.physical import load_physical_params

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUTPUT = RESULTS / 'robustness.json'
DEFAULT_SAMPLES = 1000
WIDE_SPREAD = {name: 0.5 for name in DEFAULT_SPREAD}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--samples', type=positive_int, default=DEFAULT_SAMPLES)
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    params = load_physical_params(ROOT / 'config' / 'physical.yaml')
    start = time.perf_counter()
    result = robustness_sweep({'paper': PAPER_K}, params, args.samples, WIDE_SPREAD)
    elapsed = time.perf_counter() - start
    figures = {
        'samples': args.samples,
        'sweep_s': elapsed,
        'per_sample_ms': 1e3 * elapsed / args.samples,
        'share_stabilised_paper_gain': result.share('paper'),
        'spread': WIDE_SPREAD,
    }
    report = {
        'benchmark': 'robustness',
        'command': 'python -m bench.bench_robustness',
        'date': datetime.now(timezone.utc).isoformat(timespec='seconds'),
        'cpus': os.cpu_count(),
        'load_average_before': os.getloadavg()[0],
        'figures': figures,
    }
    save_json(args.output, report)
    print(f'robustness sweep: {args.samples} plants in {elapsed:.2f} s '
          f'({figures["per_sample_ms"]:.3f} ms each); paper gain stabilises '
          f'{100 * result.share("paper"):.1f} % of the ±50 % box -> {args.output}')


if __name__ == '__main__':
    main()
