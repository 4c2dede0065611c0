"""
Every benchmark of ipc_lmi in one run: ``python -m bench.run_all`` (``make bench``).

Runs each benchmark script as its own process (they start nodes of their own), reads the JSON
each one writes under ``bench/results/``, writes ``bench/results/all.json`` and rewrites the
table between the ``bench:begin`` / ``bench:end`` markers of the README.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from datetime import datetime, timezone
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import time
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / 'bench' / 'results'
README = ROOT / 'README.md'
BEGIN, END = '<!-- bench:begin -->', '<!-- bench:end -->'
BENCH_TIMEOUT = 600.0  # s per benchmark script
FLOOR_BUSY_P99_MS = 0.2  # bench_controller's rule: a quiet floor above this is the machine


@dataclass(frozen=True)
class Row:
    """One figure of the table: where it is in a result file and how to show it."""

    what: str
    get: Callable[[dict[str, Any]], float]
    fmt: str
    target: str = ''
    met: Callable[[dict[str, Any]], bool] | None = None


@dataclass(frozen=True)
class Benchmark:
    """A benchmark script, the JSON it writes, and the rows it contributes to the table."""

    module: str
    args: tuple[str, ...]
    result: str
    rows: tuple[Row, ...]


BENCHMARKS = (
    Benchmark('bench.bench_lmi', (), 'lmi.json', (
        Row('LMI first solve, with problem construction', lambda r: r['figures'][
            'first_solve_with_construction_s'] * 1e3, '{:.1f} ms'),
        Row('LMI DPP re-solve, median of 100 Q', lambda r: r['figures'][
            'resolve_median_s'] * 1e3, '{:.2f} ms', '< 10 ms',
            lambda r: r['figures']['resolve_median_s'] < 10e-3),
        Row('LMI DPP re-solve, p95', lambda r: r['figures']['resolve_p95_s'] * 1e3,
            '{:.2f} ms'),
        Row('SciPy Riccati (CARE), median', lambda r: r['figures'][
            'riccati_median_s'] * 1e3, '{:.3f} ms'),
        Row('re-solve median / Riccati', lambda r: r['figures']['ratio_median_to_riccati'],
            '{:.1f}x', '< 15x', lambda r: r['figures']['ratio_median_to_riccati'] < 15.0),
    )),
    Benchmark('bench.bench_floor', ('--output', 'bench/results/floor.json'), 'floor.json', (
        Row('machine floor for CPU: a 200 Hz sleep, take, send loop without ROS, Python',
            lambda r: r['python']['cpu_per_cycle_us'], '{:.0f} us per cycle'),
        Row('the same loop in C',
            lambda r: (r['c'] or {})['cpu_per_cycle_us'],
            '{:.0f} us per cycle'),
    )),
    Benchmark('bench.bench_plant', (), 'plant.json', (
        Row('plant free-running real-time factor (1 kHz physics, 200 Hz publish)',
            lambda r: r['cases']['free_running']['real_time_factor'], 'x{:.0f}', '>= x20',
            lambda r: r['cases']['free_running']['real_time_factor'] >= 20.0),
        Row('plant free-running with a subscriber', lambda r: r['cases'][
            'free_running_subscribed']['real_time_factor'], 'x{:.0f}'),
        Row('plant lockstep with a trivial responder (events executor)', lambda r: r['cases'][
            'lockstep']['real_time_factor'], 'x{:.1f}'),
        Row('plant lockstep with the real controller, both on the events executor',
            lambda r: r['cases']['lockstep_controller']['real_time_factor'], 'x{:.1f}',
            '>= x12', lambda r: r['cases']['lockstep_controller']['real_time_factor'] >= 12.0),
        Row('the same, both on the single-threaded executor (same run)', lambda r: r['cases'][
            'lockstep_controller_single_threaded']['real_time_factor'], 'x{:.1f}'),
        Row('plant CPU at real time with the real controller (default rates, events executor)',
            lambda r: 100 * r['cases']['real_time_controller']['cpu_cores'],
            '{:.1f} % of a core', '<= 10 %',
            lambda r: r['cases']['real_time_controller']['cpu_cores'] <= 0.10),
        Row('the same, answered by a trivial responder that reads the states reliably',
            lambda r: 100 * r['cases']['real_time']['cpu_cores'], '{:.1f} % of a core',
            '<= 10 %', lambda r: r['cases']['real_time']['cpu_cores'] <= 0.10),
        Row("the responder's case, plant on the single-threaded executor (same run)",
            lambda r: 100 * r['cases']['real_time_plant_single_threaded']['cpu_cores'],
            '{:.1f} % of a core'),
    )),
    Benchmark('bench.bench_controller', (), 'controller.json', (
        Row('controller loop rate, 60 s real time, quiet', lambda r: r['controller']['rate_hz'],
            '{:.2f} Hz', '200 Hz ± 0.5 %',
            lambda r: abs(r['controller']['rate_hz'] - 200.0) <= 1.0),
        Row('controller lateness p50', lambda r: r['controller']['lateness_p50_ms'],
            '{:.3f} ms'),
        Row('controller lateness p99', lambda r: r['controller']['lateness_p99_ms'],
            '{:.3f} ms', '<= 0.25 ms', lambda r: r['controller']['lateness_p99_ms'] <= 0.25),
        Row('controller lateness max', lambda r: r['controller']['lateness_max_ms'],
            '{:.2f} ms', '<= 2 ms', lambda r: r['controller']['lateness_max_ms'] <= 2.0),
        Row('controller missed cycles', lambda r: 100 * r['controller']['missed_fraction'],
            '{:.3f} %'),
        Row('controller compute per cycle, p50', lambda r: r['controller'][
            'compute_p50_us'], '{:.0f} µs'),
        Row('controller CPU per cycle (all its threads), events executor', lambda r: r[
            'controller']['cpu_per_cycle_us'], '{:.0f} µs', '<= 250 µs',
            lambda r: r['controller']['cpu_per_cycle_us'] <= 250.0),
        Row('the same, single-threaded executor (same run)', lambda r: r['executors'][
            'single_threaded']['controller']['cpu_per_cycle_us'], '{:.0f} µs'),
        Row('the same, single-threaded executor, lateness p99 (same run)', lambda r: r[
            'executors']['single_threaded']['controller']['lateness_p99_ms'], '{:.3f} ms'),
        Row('subscriber command interval jitter p99 (|interval - 5 ms|)', lambda r: r[
            'subscriber_view']['interval_jitter_p99_ms'], '{:.2f} ms', '<= 1 ms',
            lambda r: r['subscriber_view']['interval_jitter_p99_ms'] <= 1.0),
        Row('machine floor: empty 200 Hz Python loop, same priority, lateness p99',
            lambda r: r['machine_floor_empty_loop']['lateness_p99_ms'], '{:.3f} ms',
            '<= 0.2 ms (else "machine busy")',
            lambda r: r['machine_floor_empty_loop']['lateness_p99_ms'] <= 0.2),
        Row('load average (1 min) at the start', lambda r: r['load_average_1min']['start'],
            '{:.2f}'),
    )),
    Benchmark('bench.bench_controller', ('--busy-loops', '2'), 'controller_loaded.json', (
        Row('controller lateness p99, two busy loops beside it (events executor)',
            lambda r: r['controller']['lateness_p99_ms'], '{:.3f} ms', '<= 1 ms',
            lambda r: r['controller']['lateness_p99_ms'] <= 1.0),
        Row('controller lateness max, two busy loops', lambda r: r['controller'][
            'lateness_max_ms'], '{:.2f} ms'),
        Row('controller missed cycles, two busy loops', lambda r: 100 * r['controller'][
            'missed_fraction'], '{:.3f} %', '< 0.5 %',
            lambda r: r['controller']['missed_fraction'] < 0.005),
        Row('controller fault, two busy loops', lambda r: 0 if r['controller'][
            'fault'] == 'none' else 1, '{:d} faults', 'none',
            lambda r: r['controller']['fault'] == 'none'),
        Row('machine floor with two busy loops, lateness p99', lambda r: r[
            'machine_floor_empty_loop']['lateness_p99_ms'], '{:.3f} ms'),
    )),
    Benchmark('bench.bench_gain_latency', (), 'gain_latency.json', (
        Row('parameter set -> first command with the new gain, median',
            lambda r: r['latency_ms']['median'], '{:.1f} ms'),
        Row('parameter set -> first command with the new gain, p95',
            lambda r: r['latency_ms']['p95'], '{:.1f} ms', '< 50 ms',
            lambda r: r['latency_ms']['p95'] < 50.0),
    )),
    Benchmark('bench.bench_bag', (), 'bag.json', (
        Row('bag write, one hour at 200 Hz (MCAP)', lambda r: r['write_msgs_per_s'],
            '{:,.0f} msg/s'),
        Row('analyze the one-hour bag', lambda r: r['analysis_s'], '{:.1f} s', '< 30 s',
            lambda r: r['analysis_s'] < 30.0),
        Row('analyze peak memory', lambda r: r['analysis_peak_rss_mb'], '{:.0f} MB',
            '< 1 GB', lambda r: r['analysis_peak_rss_mb'] < 1000.0),
        Row('analysis throughput', lambda r: r['analysis_msgs_per_s'], '{:,.0f} msg/s'),
    )),
    Benchmark('bench.bench_robustness', (), 'robustness.json', (
        Row('robustness sweep, 1000 perturbed plants', lambda r: r['figures']['sweep_s'],
            '{:.2f} s'),
    )),
)


def run(benchmark: Benchmark) -> tuple[bool, float]:
    """Run one benchmark script; return (succeeded, wall seconds)."""
    start = time.monotonic()
    print(f'\n=== {benchmark.module} ===', flush=True)
    try:
        done = subprocess.run([sys.executable, '-m', benchmark.module, *benchmark.args],
                              cwd=ROOT, timeout=BENCH_TIMEOUT)
        ok = done.returncode == 0
    except subprocess.TimeoutExpired:
        print(f'{benchmark.module} took longer than {BENCH_TIMEOUT:.0f} s', flush=True)
        ok = False
    return ok, time.monotonic() - start


def table(rows: list[dict[str, str]]) -> str:
    lines = ['| benchmark | figure | target | met | command |', '|---|---|---|---|---|']
    previous = None
    for row in rows:
        command = '' if row['command'] == previous else f'`{row["command"]}`'
        previous = row['command']
        lines.append(f'| {row["what"]} | {row["value"]} | {row["target"] or "—"} | '
                     f'{row["met"]} | {command} |')
    return '\n'.join(lines)


def machine_busy(result: dict[str, Any]) -> bool:
    """Return True for a quiet run whose own floor measurement says the machine was busy."""
    if 'machine_state' in result:
        return str(result['machine_state']).startswith('machine busy')
    floor = result.get('machine_floor_empty_loop')
    return (isinstance(floor, dict) and not result.get('busy_loops')
            and floor.get('lateness_p99_ms', 0.0) > FLOOR_BUSY_P99_MS)


def collect(benchmarks: tuple[Benchmark, ...]) -> list[dict[str, str]]:
    """Read every result file and turn it into table rows."""
    rows = []
    for benchmark in benchmarks:
        path = RESULTS / benchmark.result
        if not path.is_file():
            continue
        result = json.loads(path.read_text())
        command = result.get('command', f'python -m {benchmark.module}')
        if isinstance(result.get('environment'), dict):
            command = result['environment'].get('command', command)
        busy = machine_busy(result)
        for row in benchmark.rows:
            try:
                row.get(result)
            except KeyError:   # a result file from before this row existed
                rows.append({'what': row.what, 'value': 'not measured', 'target': row.target,
                             'met': '', 'command': command})
                continue
            if row.met is None:
                met = ''
            elif busy and not row.what.startswith('machine floor'):
                met = 'machine busy'   # the floor was off: not judged
            else:
                met = 'yes' if row.met(result) else '**no**'
            rows.append({'what': row.what, 'value': row.fmt.format(row.get(result)),
                         'target': row.target, 'met': met, 'command': command})
    return rows


def update_readme(markdown: str) -> None:
    text = README.read_text()
    if BEGIN not in text or END not in text:
        print(f'README has no {BEGIN} ... {END} markers: table not written')
        return
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f'{head}{BEGIN}\n{markdown}\n{END}{tail}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--only', nargs='*', help='module names to run (default all)')
    parser.add_argument('--table-only', action='store_true',
                        help='do not run anything; rebuild the table from the saved results')
    args = parser.parse_args()
    chosen = tuple(b for b in BENCHMARKS if not args.only or b.module.split('.')[-1]
                   in args.only or b.module in args.only)
    runs = {}
    if not args.table_only:
        for benchmark in chosen:
            ok, seconds = run(benchmark)
            runs[benchmark.module] = {'succeeded': ok, 'wall_s': round(seconds, 1)}
    rows = collect(BENCHMARKS)
    load = os.getloadavg()
    machine = (f'{platform.machine()}, {os.cpu_count()} cores, Python '
               f'{platform.python_version()}, load average {load[0]:.2f} at the end')
    measured = datetime.now(timezone.utc)
    if args.table_only and (RESULTS / 'all.json').is_file():  # keep what the last run saw
        previous = json.loads((RESULTS / 'all.json').read_text())
        machine, runs = previous['machine'], previous['runs']
        measured = datetime.fromisoformat(previous['date'])
    markdown = (f'Measured {measured:%Y-%m-%d} on {machine} with '
                f"`make bench` (`python -m bench.run_all`); each row's own command reruns "
                f'it alone.\n\n{table(rows)}')
    summary = {'date': measured.isoformat(timespec='seconds'),
               'machine': machine, 'runs': runs, 'rows': rows,
               'command': 'python -m bench.run_all'}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / 'all.json').write_text(json.dumps(summary, indent=2) + '\n')
    update_readme(markdown)
    print('\n' + markdown)
    return 0 if all(r['succeeded'] for r in runs.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
