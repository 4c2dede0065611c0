"""
``sweep``: Monte Carlo of a gain on the nonlinear robot, on local cores or a Dask cluster.

    ros2 run ipc_lmi sweep --config config/sweep.yaml [--runs N] [--workers K]
        [--scheduler tcp://HOST:PORT] [--out runs/sweep] [--seed S] [--first I]

Runs N seeded closed-loop runs (``ipc_control.study.sweep``; the loop as it runs: 200 Hz,
zero-order hold, delay, saturation, the controller's latch) over the config's spreads and
writes ``summary.json``, ``table.md``, ``runs.csv`` and ``sweep.png`` into ``--out``. The
result is the same, bit for bit, for any ``--workers`` and on a cluster. A worst run is rerun
alone with ``--seed S --first I --runs 1`` (its index I; the command is in the table).
Exit 0 when the sweep ran (whatever the share), 2 for bad input.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import time

from ipc_control.design.gain_file import read_gain_file
from ipc_control.study.sweep import run_sweep
from ipc_control.study.sweep_config import load_config, SweepConfig
from ipc_control.study.sweep_report import summarise, table, write_outputs
from ipc_lmi.arguments import positive_int
from ipc_lmi.exit_status import EXIT_DONE, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.task_map import dask_client
from tqdm import tqdm

DEFAULT_OUT = 'runs/sweep'


def _non_negative_int(text: str) -> int:
    value = int(text) if text.lstrip('-').isdigit() else -1
    if value < 0:
        raise argparse.ArgumentTypeError(f'expected a whole number >= 0, got {text!r}')
    return value


def _resolve(name: str, default: str, config_path: Path) -> Path:
    """Return a config's file setting: '' = the shipped one, relative = beside the config."""
    if not name:
        return default_config_dir() / default
    path = Path(name)
    return path if path.is_absolute() else config_path.parent / path


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the sweep, print and write the summary."""
    parser = argparse.ArgumentParser(
        prog='sweep', description='Monte Carlo of a gain on the nonlinear robot.')
    parser.add_argument('--config', default=None,
                        help='sweep YAML (default: share config/sweep.yaml)')
    parser.add_argument('--runs', type=positive_int, default=None, help='override runs')
    parser.add_argument('--seed', type=_non_negative_int, default=None, help='override seed')
    parser.add_argument('--first', type=_non_negative_int, default=0,
                        help='index of the first run (rerun run I alone: --first I --runs 1)')
    parser.add_argument('--workers', type=positive_int, default=os.cpu_count() or 1,
                        help='local processes (default: every core)')
    parser.add_argument('--scheduler', default=None,
                        help='Dask scheduler address, e.g. tcp://HOST:8786 (then --workers '
                             'is ignored: the cluster has its own)')
    parser.add_argument('--gain-file', default=None, help='override the config gain_file')
    parser.add_argument('--out', default=DEFAULT_OUT, help=f'output folder ({DEFAULT_OUT})')
    parser.add_argument('--no-plots', action='store_true', help='skip sweep.png')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    config_path = Path(args.config) if args.config else default_config_dir() / 'sweep.yaml'

    def body() -> int:
        config = load_config(config_path)
        overrides = {key: value for key, value in (('runs', args.runs), ('seed', args.seed))
                     if value is not None}
        config = SweepConfig(**{**config.__dict__, **overrides})
        gain_path = (Path(args.gain_file) if args.gain_file
                     else _resolve(config.gain_file, 'gain.yaml', config_path))
        gain = [float(k) for k in read_gain_file(gain_path).K]
        params = load_physical_params(
            _resolve(config.physical_params_file, 'physical.yaml', config_path))
        client = dask_client(args.scheduler) if args.scheduler else None
        started = time.perf_counter()
        try:
            with tqdm(total=config.runs, unit='run', file=sys.stderr,
                      disable=args.quiet) as bar:
                rows = run_sweep(config, gain, params, first=args.first, workers=args.workers,
                                 client=client, progress=bar.update)
        finally:
            if client is not None:
                client.close()
        elapsed = time.perf_counter() - started
        summary = summarise(rows, config, gain, str(config_path), args.first)
        summary['gain_file'] = str(gain_path)
        summary['elapsed_s'] = elapsed
        summary['executor'] = (f'dask {args.scheduler}' if args.scheduler
                               else f'{args.workers} local process(es)')
        written = write_outputs(Path(args.out), rows, summary, plots=not args.no_plots)
        print(table(summary), end='')
        print(f'\n{config.runs} runs in {elapsed:.1f} s on {summary["executor"]}; wrote '
              f'{", ".join(str(path) for path in written)}')
        return EXIT_DONE

    return run_command('sweep', body)


if __name__ == '__main__':
    sys.exit(main())
