"""
Benchmark of ``sweep``: 10,000 nonlinear runs of 5 s on 1 process, all cores and Dask.

``python -m bench.bench_sweep [--runs N] [--no-dask] [--output FILE]`` (after
``source env.sh``). Runs the shipped ``config/sweep.yaml`` (the paper's spreads, pushes and
noise, the loop as it runs) with the shipped gain on each executor, checks that every
executor gives the same rows bit for bit, and prints and writes the times with the load
average before and after each (default ``runs/bench/sweep.json``). The target: 10,000 runs
in <= 60 s on the 2-core machine.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from datetime import datetime, timezone
import os
from pathlib import Path
import time
from typing import Any, Callable

from bench.common import save_json
from ipc_control.design.gain_file import read_gain_file
from ipc_control.study.sweep import column, run_sweep
from ipc_control.study.sweep_config import load_config
from ipc_lmi.arguments import positive_int
from ipc_lmi.physical import load_physical_params
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUTPUT = ROOT / 'runs' / 'bench' / 'sweep.json'
TARGET_S = 60.0


def _timed(label: str, run: Callable[[], np.ndarray]) -> tuple[dict[str, Any], np.ndarray]:
    before = os.getloadavg()[0]
    start = time.perf_counter()
    rows = run()
    elapsed = time.perf_counter() - start
    after = os.getloadavg()[0]
    print(f'{label:<28} {elapsed:7.2f} s   load average {before:.2f} -> {after:.2f}')
    return {'executor': label, 'seconds': elapsed, 'load_before': before,
            'load_after': after}, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--runs', type=positive_int, default=10_000)
    parser.add_argument('--no-dask', action='store_true', help='skip the Dask LocalCluster')
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    config = replace(load_config(ROOT / 'config' / 'sweep.yaml'), runs=args.runs)
    gain = [float(k) for k in read_gain_file(ROOT / 'config' / 'gain.yaml').K]
    params = load_physical_params(ROOT / 'config' / 'physical.yaml')
    cores = os.cpu_count() or 1
    print(f'{args.runs} runs of {config.duration:g} s, chunks of {config.chunk_size}, '
          f'{cores} cores')
    results = []
    figures, reference = _timed('1 process', lambda: run_sweep(config, gain, params))
    results.append(figures)
    figures, rows = _timed(f'{cores} local processes',
                           lambda: run_sweep(config, gain, params, workers=cores))
    results.append({**figures, 'identical_to_1_process': bool(np.array_equal(rows, reference))})
    if not args.no_dask:
        from distributed import Client, LocalCluster
        with LocalCluster(n_workers=cores, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            figures, rows = _timed(f'Dask LocalCluster ({cores} workers)',
                                   lambda: run_sweep(config, gain, params, client=client))
        results.append({**figures,
                        'identical_to_1_process': bool(np.array_equal(rows, reference))})
    share = float(np.mean(column(reference, 'recovered')))
    best = min(item['seconds'] for item in results)
    print(f'recovered {100.0 * share:.2f} %; identical on every executor: '
          f'{all(item.get("identical_to_1_process", True) for item in results)}; fastest '
          f'{best:.2f} s (target <= {TARGET_S:g} s: {"met" if best <= TARGET_S else "MISSED"})')
    save_json(args.output, {
        'date': datetime.now(timezone.utc).isoformat(timespec='seconds'),
        'runs': args.runs, 'duration_s': config.duration, 'chunk_size': config.chunk_size,
        'cores': cores, 'recovered_share': share, 'executors': results,
        'target_s': TARGET_S})


if __name__ == '__main__':
    main()
