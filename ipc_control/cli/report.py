"""
The ``report`` command: reproduce the paper on the nonlinear robot and write the report.

``python -m ipc_control.cli.report [--out DIR] [--boundary-runs N] [--workers K]``
(``make report``). Writes ``reproduction.md``, ``reproduction.json`` and
``reproduction_*.png`` into DIR (default: the ignored run folder ``runs/report/`` of the source
tree when run from a source checkout or a symlink install, else ``./runs/report``), shows
progress bars for the long parts on stderr, and prints where it wrote and how long it took.
It also reruns, on every local core, the boundary check of the nonlinear region-of-attraction
certificate of each shipped certified gain file (10,000 nonlinear runs from its boundary, and
as many from the boundary of the same gain's linear certificate:
``study.attraction_check.check_gain_file``) and reports what they did, with the seed and the
time taken: computed in this run, not read from the gain file. The committed reference copy
in ``docs/`` changes only through ``make docs`` (``--out docs``). Exit status (the table of
``ipc_lmi.exit_status``): 0 done, 1 a design failed, 2 the physical parameters or the output
folder cannot be used, 130 interrupted.
"""
from __future__ import annotations

import argparse
import functools
import os
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from ipc_control.study.attraction_check import check_gain_file, CHECK_RUNS, CHECK_SEED
from ipc_control.study.beyond import CERTIFIED_GAIN_FILES
from ipc_control.study.report import write_report
from ipc_control.study.reproduction import reproduce
from ipc_lmi.arguments import positive_int
from ipc_lmi.errors import ConfigError
from ipc_lmi.exit_status import EXIT_DONE, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params, PhysicalParams
from tqdm import tqdm

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # ipc_control/cli/report.py -> the tree
IN_SOURCE_TREE = (SOURCE_ROOT / 'package.xml').is_file()
# Generated output goes to an ignored run folder; docs/ holds the committed reference copy.
DEFAULT_OUT = (SOURCE_ROOT if IN_SOURCE_TREE else Path('.')) / 'runs' / 'report'
PARAMS_NAME = 'physical.yaml'


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='report', description='Reproduce the paper on the nonlinear pybullet robot '
        '(paper gain, LMI, LQR and extended LMI designs) and write a Markdown report with '
        'JSON and PNG figures.')
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT,
                        help=f'folder to write into (default: {DEFAULT_OUT})')
    parser.add_argument('--physical-params', type=Path, default=None,
                        help="plant data YAML (default: the source tree's or the installed "
                        f'config/{PARAMS_NAME})')
    parser.add_argument('--boundary-runs', type=positive_int, default=CHECK_RUNS,
                        help='nonlinear runs started on the boundary of each certified set '
                        f'(the nonlinear and the linear certificate), rerun now (default '
                        f'{CHECK_RUNS}; fewer only to try the command)')
    parser.add_argument('--workers', type=positive_int, default=os.cpu_count() or 1,
                        help='local processes for the boundary runs (default: every core); '
                        'the same result on any number')
    parser.add_argument('--quiet', action='store_true', help='no progress bars')
    return parser


def _default_params() -> Path:
    source = SOURCE_ROOT / 'config' / PARAMS_NAME
    return source if source.is_file() else default_config_dir() / PARAMS_NAME


def boundary_checks(params: PhysicalParams, runs: int, workers: int,
                    quiet: bool) -> dict[str, dict[str, Any]]:
    """Rerun the boundary checks of every shipped certified gain file, now; by file."""
    checks = {}
    with tqdm(total=2 * runs * len(CERTIFIED_GAIN_FILES), unit='run', file=sys.stderr,
              leave=False, disable=quiet, desc='boundary runs of the certificates') as bar:
        for name in CERTIFIED_GAIN_FILES:
            label = f'config/{name}'
            checks[label] = check_gain_file(
                default_config_dir() / name, label, params, runs=runs, seed=CHECK_SEED,
                workers=workers, progress=lambda rows: bar.update(len(rows)))
    return checks


def main(args: Sequence[str] | None = None) -> int:
    """Run the reproduction and write the report; exit status from ``ipc_lmi.exit_status``."""
    options = _parser().parse_args(args)
    progress = functools.partial(tqdm, file=sys.stderr, leave=False, disable=options.quiet)
    start = time.perf_counter()

    def body() -> int:
        params = load_physical_params(options.physical_params or _default_params())
        reproduction = reproduce(params, progress=progress)
        checks = boundary_checks(params, options.boundary_runs, options.workers, options.quiet)
        try:
            files = write_report(reproduction, options.out, checks)
        except OSError as err:
            raise ConfigError(f'cannot write the report into {options.out}: {err}') from err
        print(f'report: {files.markdown}')
        print(f'data:   {files.json}')
        for path in files.figures.values():
            print(f'figure: {path}')
        print(f'done in {time.perf_counter() - start:.1f} s')
        return EXIT_DONE
    return run_command('report', body)


if __name__ == '__main__':
    sys.exit(main())
