"""
The sweep's summary: success share with its Wilson interval, worst runs, table and plots. No ROS.

``summarise`` turns the result rows of ``sweep.run_sweep`` into one JSON-ready mapping;
``write_outputs`` writes ``summary.json``, ``table.md``, ``runs.csv`` and ``sweep.png`` into a
folder. Each worst run carries the command that reruns it alone.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ipc_control.study.sweep import column, COLUMNS, wilson_interval, worst_runs
from ipc_control.study.sweep_config import SweepConfig
import numpy as np

FLAGS = ('recovered', 'fell', 'faulted')


def outcome(row: dict[str, float]) -> str:
    """Name what a run did: recovered, fell (rod or rail stop), latched, or not settled."""
    if row['recovered']:
        return 'recovered'
    if row['fell']:
        return 'fell (rod on its stop or cart at the rail end)'
    if row['faulted']:
        return "latched 0 V (controller's theta/x limit)"
    return 'not settled at the end'


def summarise(rows: np.ndarray, config: SweepConfig, gain: list[float], config_path: str,
              first: int = 0) -> dict[str, Any]:
    """Return the summary of a finished sweep (plain Python values)."""
    total = len(rows)
    successes = int(np.sum(column(rows, 'recovered')))
    low, high = wilson_interval(successes, total)
    worst = []
    for raw in worst_runs(rows, config.worst_cases):
        row = {name: float(value) for name, value in zip(COLUMNS, raw)}
        for name in FLAGS:
            row[name] = bool(row[name])
        index = int(row.pop('index'))
        worst.append({'index': index, 'seed': config.seed, 'outcome': outcome(row),
                      'rerun': (f'ros2 run ipc_lmi sweep --config {config_path} --seed '
                                f'{config.seed} --first {index} --runs 1'), **row})
    return {
        'runs': total, 'first_index': first, 'seed': config.seed, 'gain': gain,
        'duration_s': config.duration, 'chunk_size': config.chunk_size,
        'loop': dict(config.loop.__dict__), 'successes': successes,
        'success_share': successes / total, 'wilson_95': [low, high],
        'fell': int(np.sum(column(rows, 'fell'))),
        'latched': int(np.sum(column(rows, 'faulted'))),
        'peak_theta_max': float(np.max(column(rows, 'peak_theta'))),
        'peak_x_max': float(np.max(column(rows, 'peak_x'))),
        'peak_voltage_max': float(np.max(column(rows, 'peak_voltage'))),
        'worst': worst,
    }


def table(summary: dict[str, Any]) -> str:
    """Return the summary as markdown."""
    low, high = summary['wilson_95']
    lines = [
        '# Sweep on the nonlinear robot', '',
        f"{summary['runs']} runs of {summary['duration_s']:g} s, seed {summary['seed']}, "
        f"gain K = {', '.join(f'{k:.6g}' for k in summary['gain'])}.", '',
        '| figure | value |', '|---|---|',
        f"| recovered | {summary['successes']} of {summary['runs']} "
        f"({100.0 * summary['success_share']:.2f} %) |",
        f'| 95 % Wilson interval | {100.0 * low:.2f} % .. {100.0 * high:.2f} % |',
        f"| fell (rod stop or rail end) | {summary['fell']} |",
        f"| latched 0 V (theta/x limit) | {summary['latched']} |",
        f"| largest \\|theta\\| (rad) | {summary['peak_theta_max']:.4f} |",
        f"| largest \\|x\\| (m) | {summary['peak_x_max']:.4f} |",
        f"| largest \\|V\\| (V) | {summary['peak_voltage_max']:.3f} |", '',
        '## Worst runs', '',
        '| index | outcome | peak \\|theta\\| | peak \\|x\\| | initial state | push (N at s) | '
        'rerun |', '|---|---|---|---|---|---|---|']
    for run in summary['worst']:
        start = ', '.join(f"{run[f'initial_{name}']:.3g}"
                          for name in ('x', 'xdot', 'theta', 'thetadot'))
        lines.append(f"| {run['index']} | {run['outcome']} | {run['peak_theta']:.4f} | "
                     f"{run['peak_x']:.4f} | [{start}] | {run['push_force']:.3g} at "
                     f"{run['push_start']:.3g} | `{run['rerun']}` |")
    return '\n'.join(lines) + '\n'


def write_outputs(folder: Path, rows: np.ndarray, summary: dict[str, Any],
                  plots: bool = True) -> list[Path]:
    """Write summary.json, table.md, runs.csv and (with ``plots``) sweep.png; return paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = [folder / 'summary.json', folder / 'table.md', folder / 'runs.csv']
    written[0].write_text(json.dumps(summary, indent=2) + '\n')
    written[1].write_text(table(summary))
    np.savetxt(written[2], rows, delimiter=',', header=','.join(COLUMNS), comments='',
               fmt='%.10g')
    if plots:
        written.append(_plot(folder / 'sweep.png', rows))
    return written


def _plot(path: Path, rows: np.ndarray) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    ok = column(rows, 'recovered') > 0.5
    figure, (left, right) = pyplot.subplots(1, 2, figsize=(11, 4))
    peak = column(rows, 'peak_theta')
    bins = np.linspace(0.0, max(float(np.max(peak)), 1e-3), 40)
    left.hist([peak[ok], peak[~ok]], bins=bins, stacked=True,
              label=['recovered', 'not recovered'])
    left.set_xlabel('peak |theta| (rad)')
    left.set_ylabel('runs')
    left.legend()
    right.scatter(column(rows, 'initial_theta')[ok], column(rows, 'initial_thetadot')[ok],
                  s=2, label='recovered')
    right.scatter(column(rows, 'initial_theta')[~ok], column(rows, 'initial_thetadot')[~ok],
                  s=6, c='red', label='not recovered')
    right.set_xlabel('initial theta (rad)')
    right.set_ylabel('initial thetadot (rad/s)')
    right.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    pyplot.close(figure)
    return path
