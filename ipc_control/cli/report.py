"""
The ``report`` command: reproduce the paper on the nonlinear robot and write the report.

``python -m ipc_control.cli.report [--out DIR]`` (``make report``). Writes ``reproduction.md``,
``reproduction.json`` and ``reproduction_*.png`` into DIR (default: the ignored run folder
``runs/report/`` of the source tree when run from a source checkout or a symlink install, else
``./runs/report``), shows progress bars for the long parts on stderr, and prints where it wrote
and how long it took. The committed reference copy in ``docs/`` changes only through
``make docs`` (``--out docs``). Exit status (the table of ``ipc_lmi.exit_status``): 0 done,
1 a design failed, 2 the physical parameters or the output folder cannot be used, 130
interrupted.
"""
from __future__ import annotations

import argparse
import functools
from pathlib import Path
import sys
import time
from typing import Sequence

from ipc_control.study.report import write_report
from ipc_control.study.reproduction import reproduce
from ipc_lmi.errors import ConfigError
from ipc_lmi.exit_status import EXIT_DONE, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params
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
    parser.add_argument('--quiet', action='store_true', help='no progress bars')
    return parser


def _default_params() -> Path:
    source = SOURCE_ROOT / 'config' / PARAMS_NAME
    return source if source.is_file() else default_config_dir() / PARAMS_NAME


def main(args: Sequence[str] | None = None) -> int:
    """Run the reproduction and write the report; exit status from ``ipc_lmi.exit_status``."""
    options = _parser().parse_args(args)
    progress = functools.partial(tqdm, file=sys.stderr, leave=False, disable=options.quiet)
    start = time.perf_counter()

    def body() -> int:
        params = load_physical_params(options.physical_params or _default_params())
        reproduction = reproduce(params, progress=progress)
        try:
            files = write_report(reproduction, options.out)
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
