"""
The ``analyze`` executable: a bag in, report.json + report.md + PNG plots (+ run.gif) out.

Usage::

    analyze BAG [--out DIR] [--x-ref M] [--recover] [--video] [--strict] [--no-progress]

Exit status (the table of ``ipc_lmi.exit_status``): expected problems with the input (missing
path, unfinished, corrupt or truncated bag, MCAP chunks that fail their CRC, missing topics, a
stream none of whose messages decodes, unwritable output) print one line on stderr and exit 2;
a few undecodable messages are left out, named on stderr and in report.json, and the rest is
analysed; with ``--strict`` a recording with any gap (docs/metrics.md, "Gaps") exits 1 after
writing the report (the check failed); Ctrl-C 130.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict
import json
from pathlib import Path
import sys
from typing import Sequence

from ipc_control.analysis import plots, video
from ipc_control.analysis.render import markdown, RESPONSE_PNG, terminal_table, TIMING_PNG
from ipc_control.analysis.report import analyse, RunReport
from ipc_control.bag.reader import read_bag
from ipc_control.bag.recovery import recover
from ipc_lmi.arguments import finite_float
from ipc_lmi.errors import ConfigError, IpcLmiError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params

REPORT_JSON = 'report.json'
REPORT_MD = 'report.md'
VIDEO_GIF = 'run.gif'
PHYSICAL_FILE = 'physical.yaml'
# How many receive times of undecodable messages are named (per topic).
UNDECODABLE_TIMES = 5


def default_out(bag: Path) -> Path:
    """Return ``<bag>_analysis`` beside the bag."""
    return bag.parent / f'{bag.stem if bag.is_file() else bag.name}_analysis'


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='analyze', description='Specification table, loop timing and plots of a '
        'recorded run (rosbag2 directory or .mcap/.db3 file).')
    parser.add_argument('bag', type=Path, help='bag directory or storage file')
    parser.add_argument('--out', type=Path, help='output folder (default <bag>_analysis)')
    parser.add_argument('--x-ref', type=finite_float, default=0.0,
                        help='cart set-point (m) when the bag has no x_ref in /diagnostics')
    parser.add_argument('--recover', action='store_true',
                        help='first make a killed recording readable (record recover)')
    parser.add_argument('--video', action='store_true',
                        help=f'also render the run as an animation of the robot ({VIDEO_GIF})')
    parser.add_argument('--strict', action='store_true',
                        help=f'exit {EXIT_FAILED} if any recorded stream has a gap')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def _rod_length() -> float:
    """Return the rod length (m) of the shipped physical parameters, for the animation."""
    try:
        return 2.0 * load_physical_params(default_config_dir() / PHYSICAL_FILE).rod_half_length
    except IpcLmiError:
        return video.ROD_LENGTH


def run(bag_path: Path, out: Path, x_ref: float, do_recover: bool,
        progress: bool | None, with_video: bool = False) -> tuple[RunReport, list[str]]:
    """Analyse one bag and write the report files; return the report and the files written."""
    if do_recover:
        result = recover(bag_path)
        for action in result.actions:
            print(f'recover: {action}', file=sys.stderr)
    bag = read_bag(bag_path, progress=progress)
    if bag.undecodable:
        print(f'analyze: {undecodable_line(bag.undecodable)}', file=sys.stderr)
    report = analyse(bag, x_ref_default=x_ref)
    document = report.to_dict()
    document['undecodable_messages'] = {
        topic: {'count': len(times), 'receive_times_s': times[:UNDECODABLE_TIMES]}
        for topic, times in bag.undecodable.items()}
    try:
        out.mkdir(parents=True, exist_ok=True)
        plots.response_plot(bag, report, out / RESPONSE_PNG)
        plots.timing_plot(bag, report, out / TIMING_PNG)
        outputs = [REPORT_JSON, REPORT_MD, RESPONSE_PNG, TIMING_PNG]
        if with_video:
            document['video'] = asdict(
                video.write_video(bag, out / VIDEO_GIF, x_ref, _rod_length(),
                                  progress=progress))
            outputs.append(VIDEO_GIF)
        document['outputs'] = outputs
        (out / REPORT_JSON).write_text(json.dumps(document, indent=2, allow_nan=False) + '\n')
        (out / REPORT_MD).write_text(markdown(report))
    except OSError as err:
        raise ConfigError(f'cannot write the report to {out}: {err.strerror or err}') from err
    return report, outputs


def undecodable_line(undecodable: dict[str, list[float]]) -> str:
    """Say which messages did not decode and were left out: count, topic, receive times."""
    def times(values: list[float]) -> str:
        shown = ', '.join(f'{t:.3f}' for t in values[:UNDECODABLE_TIMES])
        return shown + (', ...' if len(values) > UNDECODABLE_TIMES else '')
    total = sum(len(v) for v in undecodable.values())
    parts = '; '.join(f'{topic} {len(values)} (receive times {times(values)} s)'
                      for topic, values in sorted(undecodable.items()))
    return (f'{total} message(s) whose bytes do not fit their type were left out, the rest '
            f'analysed: {parts}')


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``analyze``; exit status from ``ipc_lmi.exit_status``."""
    opts = _parser().parse_args(args)
    out = opts.out or default_out(opts.bag)

    def body() -> int:
        report, outputs = run(opts.bag, out, opts.x_ref, opts.recover,
                              False if opts.no_progress else None, opts.video)
        print(terminal_table(report))
        print(f'analyze: wrote {", ".join(outputs)} to {out}')
        sys.stdout.flush()
        if opts.strict and not report.recording.lossless:
            print(f'analyze: --strict: the recording has {len(report.recording.gaps)} gap(s)',
                  file=sys.stderr)
            return EXIT_FAILED
        return EXIT_DONE
    return run_command('analyze', body)


if __name__ == '__main__':
    sys.exit(main())
