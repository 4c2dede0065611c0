"""
Benchmark of the LMI design: first solve, DPP re-solves, and SciPy's Riccati solve, one run.

``python -m bench.bench_lmi [--solves N] [--output FILE]`` (after ``source env.sh``). Measures
in the same process: the first solve including problem construction; the median and p95 of N
DPP re-solves (``LmiDesigner.solve``: input checks, the change of coordinates, Clarabel and
the gain checks) with Q varied over a decade either way; the cvxpy/Clarabel part alone; and
the median of ``scipy.linalg.solve_continuous_are`` on the same Q. Prints a table with ratios
to the Riccati time and writes JSON (default ``bench/results/lmi.json``). Targets of issue 2:
re-solve median < 10 ms and < 15x the Riccati time.
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
import os
from pathlib import Path
import platform
import statistics
import time
from typing import Any

from bench.common import RESULTS, save_json
import clarabel
import cvxpy as cp
from ipc_control.design.lmi import LmiDesigner, lqr_gain
from ipc_control.design.lmi_problem import SOLVER, SOLVER_TOLERANCES, TOLERANCE_SETTINGS
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_Q, PAPER_R
from ipc_lmi.arguments import positive_int
import numpy as np
from scipy.linalg import solve_continuous_are

X0 = np.array([0.0, 0.0, 0.1, 0.0])
DEFAULT_SOLVES = 100
MIN_SOLVES = 50
Q_DECADES = 1.0            # each diagonal entry of Q scaled by 10^U(-1, 1)
SEED = 0
RICCATI_REPEATS = 5        # CARE is fast: time each Q several times, keep the median
TARGET_MEDIAN_S = 10e-3
TARGET_RATIO = 15.0
PERCENTILE = 95
DEFAULT_OUTPUT = RESULTS / 'lmi.json'


def _q_samples(count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(SEED)
    return [np.diag(PAPER_Q) * 10.0 ** rng.uniform(-Q_DECADES, Q_DECADES, 4)
            for _ in range(count)]


def _timed(function, *args) -> tuple[float, Any]:
    start = time.perf_counter()
    value = function(*args)
    return time.perf_counter() - start, value


def measure(solves: int) -> dict[str, Any]:
    """Run every measurement and return the figures (seconds) and accuracy."""
    first_s, designer = _timed(lambda: LmiDesigner(PAPER_A, PAPER_B))
    first_solve_s, _ = _timed(designer.solve, PAPER_Q, PAPER_R, X0)
    samples = _q_samples(solves)

    resolve_s, errors = [], []
    for q in samples:
        elapsed, result = _timed(designer.solve, q, PAPER_R, X0)
        resolve_s.append(elapsed)
        lqr = lqr_gain(PAPER_A, PAPER_B, q, PAPER_R)
        errors.append(float(np.max(np.abs(result.K - lqr) / np.abs(lqr))))

    # The cvxpy + Clarabel part alone: re-solve the problem as the last solve left it.
    settings = {name: SOLVER_TOLERANCES[0] for name in TOLERANCE_SETTINGS}
    solver_s = [_timed(lambda: designer.problem.solve(solver=SOLVER, enforce_dpp=True,
                                                      **settings))[0]
                for _ in range(min(solves, MIN_SOLVES))]

    riccati_s = []
    for q in samples:
        q_matrix = np.diag(q)
        riccati_s.append(statistics.median(
            _timed(solve_continuous_are, PAPER_A, PAPER_B, q_matrix, PAPER_R)[0]
            for _ in range(RICCATI_REPEATS)))

    riccati = statistics.median(riccati_s)
    median = statistics.median(resolve_s)
    p95 = float(np.percentile(resolve_s, PERCENTILE))
    first = first_s + first_solve_s
    return {
        'first_solve_with_construction_s': first,
        'construction_s': first_s,
        'resolve_median_s': median,
        'resolve_p95_s': p95,
        'solver_only_median_s': statistics.median(solver_s),
        'riccati_median_s': riccati,
        'ratio_first_to_riccati': first / riccati,
        'ratio_median_to_riccati': median / riccati,
        'ratio_p95_to_riccati': p95 / riccati,
        'resolves': solves,
        'max_relative_error_vs_care': max(errors),
        'median_relative_error_vs_care': statistics.median(errors),
        'target_median_met': median < TARGET_MEDIAN_S,
        'target_ratio_met': median / riccati < TARGET_RATIO,
    }


def _environment() -> dict[str, object]:
    return {
        'date': datetime.now(timezone.utc).isoformat(timespec='seconds'),
        'machine': platform.machine(), 'processor': platform.processor(),
        'cpus': os.cpu_count(), 'load_average_1min': os.getloadavg()[0],
        'python': platform.python_version(), 'cvxpy': cp.__version__,
        'clarabel': clarabel.__version__, 'numpy': np.__version__,
        'solver_tolerances': list(SOLVER_TOLERANCES),
        'q_variation': f'diag(Q_paper) * 10^U(-{Q_DECADES:g}, {Q_DECADES:g}), seed {SEED}',
        'command': 'python -m bench.bench_lmi',
    }


def _table(figures: dict[str, Any]) -> str:
    ms = 1e3
    riccati = figures['riccati_median_s']
    rows = [
        ('first solve incl. construction', figures['first_solve_with_construction_s']),
        (f'DPP re-solve median ({figures["resolves"]} Q)', figures['resolve_median_s']),
        (f'DPP re-solve p{PERCENTILE}', figures['resolve_p95_s']),
        ('  of which cvxpy+Clarabel (median)', figures['solver_only_median_s']),
        ('SciPy solve_continuous_are median', riccati),
    ]
    lines = [f'{"measurement":<38}{"ms":>9}{"x Riccati":>11}']
    lines += [f'{label:<38}{value * ms:>9.3f}{value / riccati:>11.1f}' for label, value in rows]
    lines.append(f'K vs CARE, max relative error over the re-solves: '
                 f'{figures["max_relative_error_vs_care"]:.2e} '
                 f'(median {figures["median_relative_error_vs_care"]:.2e})')
    lines.append(f'targets: median < {TARGET_MEDIAN_S * ms:g} ms: '
                 f'{"met" if figures["target_median_met"] else "MISSED"}; '
                 f'< {TARGET_RATIO:g}x Riccati: '
                 f'{"met" if figures["target_ratio_met"] else "MISSED"}')
    return '\n'.join(lines)


def main() -> None:
    """Run the benchmark, print the table, write the JSON."""
    parser = argparse.ArgumentParser(prog='python -m bench.bench_lmi', description=__doc__)
    parser.add_argument('--solves', type=positive_int, default=DEFAULT_SOLVES,
                        help=f'number of DPP re-solves (at least {MIN_SOLVES})')
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args()
    if args.solves < MIN_SOLVES:
        parser.error(f'--solves must be at least {MIN_SOLVES}')
    figures = measure(args.solves)
    print(_table(figures))
    save_json(args.output, {'environment': _environment(), 'figures': figures})


if __name__ == '__main__':
    main()
