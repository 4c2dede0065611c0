"""
Benchmark: the controller's loop in real time (wall clock) against the plant, per executor.

``python -m bench.bench_controller [--seconds 60] [--busy-loops 2] [--executors events
single_threaded] [--shared-memory] [--controller-args "..."]``

For each executor (the controller's start-up parameter ``executor``; default: every one, in one
run) it starts ``plant`` (real_time_factor 1.0, tilted 0.1 rad) and ``controller`` (defaults,
loop thread on the monotonic clock, ``-p executor:=<kind>``) as processes, as a user would, on a
domain of its own, one pair after the other. Figures of each row:

- from the controller's own /diagnostics (its statistics window is set to the measured
  span): achieved rate, lateness of each cycle's start behind its deadline (p50/p99/max),
  missed cycles (deadlines that passed without a cycle), compute time per cycle;
- CPU per cycle: the controller process's user + system CPU time (``/proc/<pid>/stat``) over
  the span, divided by the cycles done (all its threads: executor, loop, DDS); and per
  thread (``/proc/<pid>/task/*/schedstat``, ``cpu_per_cycle_by_thread_us``: ``main`` is the
  executor's thread, the loop thread carries the process's name, ``dds.*`` are Fast DDS's);
- as a subscriber in this process sees it: the rate and interval spread of ``motor_voltage``
  (adds DDS delivery and this process's own scheduling);
- the load average (1 min) at the row's start and end.

``--shared-memory`` adds a row: the default executor with plant and controller on Fast DDS's
shared-memory transport (an empty profile instead of config/fastdds.xml; this process keeps the
project's profile), to weigh the transport per cycle (docs/recording.md says why the project
runs loopback UDP).

The machine's floor is measured first: the same ``PeriodicLoop`` and statistics with an empty
step, at the controller's default SCHED_FIFO priority, in this process with no ROS running.
On this shared VM the whole guest stalls for up to ~100 ms when it is saturated, whatever the
priority; the floor shows how much of the controller's figures is the machine. A quiet run
whose floor is itself off (p99 > 0.2 ms) is marked "machine busy": its figures say more about
the machine than about the controller, and its targets are not judged.

``--busy-loops N`` starts N CPU-bound processes (``python3 -c 'while True: pass'``, normal
priority) before the floor and the rows, and ends them by PID after: the loaded figures.

Targets (issue 24), judged on the default executor's row (``DEFAULT_EXECUTOR``): quiet, rate
within 0.5 % of 200 Hz, lateness p99 <= 0.25 ms and max <= 2 ms, CPU per cycle <= 0.25 ms, the
subscriber's command intervals within 1 ms of the period (p99); two busy loops, lateness
p99 <= 1 ms, missed < 0.5 %, no fault. Saves ``bench/results/controller.json``
(``controller_loaded.json`` with busy loops): its ``controller`` and ``subscriber_view`` are
the default executor's row, and ``executors`` holds every row.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

from bench.bench_stall import EMPTY_PROFILE
from bench.common import BENCH_DOMAINS, RESULTS, save_json
from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_control.loop.periodic import PeriodicLoop
from ipc_control.loop.stats import LoopStats
from ipc_lmi.arguments import positive_float
from ipc_lmi.contract import (
    CONTROLLER_NODE, DEFAULT_EXECUTOR, DIAGNOSTICS_TOPIC, EXECUTORS, MOTOR_VOLTAGE_TOPIC,
    status_node)
from ipc_lmi.dds import PROFILE_VARIABLE
from ipc_lmi.errors import ProcessError
from ipc_lmi.ros.runner import init_ros, make_executor
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

RATE_HZ = 200.0
TARGET_RATE_ERROR = 0.005
TARGET_P99_MS = 0.25
TARGET_MAX_MS = 2.0
TARGET_CPU_PER_CYCLE_US = 250.0
TARGET_INTERVAL_P99_MS = 1.0
LOADED_TARGET_P99_MS = 1.0
LOADED_TARGET_MISSED = 0.005
FLOOR_BUSY_P99_MS = 0.2  # a quiet floor above this is the machine, not the controller
START_TIMEOUT_S = 60.0
SETTLE_S = 3.0
DIAGNOSTICS_WAIT_S = 5.0
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
FLOOR_SECONDS = 10.0
FLOOR_PRIORITY = 50  # the controller's default realtime_priority


def thread_cpu_ns(pid: int) -> dict[str, int]:
    """Return the CPU time (ns, schedstat) of each thread of a process, by 'name/tid'."""
    times = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = 'main' if task.name == str(pid) else (task / 'comm').read_text().strip()
            times[f'{name}/{task.name}'] = int((task / 'schedstat').read_text().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            continue   # the thread ended meanwhile
    return times


def cpu_seconds(pid: int) -> float:
    """Return user + system CPU seconds of a process (all its threads)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


OBSERVER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


class Observer(Node):
    """Collect motor_voltage arrival times and the controller's diagnostics."""

    def __init__(self) -> None:
        super().__init__('bench_controller_observer')
        self.command_times: list[float] = []
        self.diagnostics: list[tuple[float, dict[str, str]]] = []
        # Best effort, as the plant's own reader in real time (contract.PLANT_COMMAND_QOS): the
        # observer takes arrival times, and a reliable reader would add its heartbeats and
        # acknowledgements to the process it measures (about 20-40 us of the controller's CPU
        # per cycle, measured) and hold a command behind a lost one until it was resent.
        self.create_subscription(Float64, MOTOR_VOLTAGE_TOPIC, self._on_command, OBSERVER_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        # The cheaper executor, so that this process's own delays weigh less in its view.
        self._executor = make_executor(DEFAULT_EXECUTOR)
        self._executor.add_node(self)

    def _on_command(self, msg: Float64) -> None:
        self.command_times.append(time.monotonic())

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status_node(status.name)[1] == CONTROLLER_NODE:
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics.append((time.monotonic(), values))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Leave the executor and destroy the node."""
        self._executor.remove_node(self)
        self.destroy_node()


def machine_floor(seconds: float) -> dict[str, Any]:
    """Time an empty 200 Hz PeriodicLoop at the controller's priority (no ROS)."""
    stats = LoopStats(1.0 / RATE_HZ, window=int(seconds * RATE_HZ))
    loop = PeriodicLoop(1.0 / RATE_HZ, lambda now: None, stats,
                        realtime_priority=FLOOR_PRIORITY)
    scheduling = loop.start()
    time.sleep(seconds)
    loop.stop()
    summary = stats.summary()
    return {'scheduling': scheduling, 'rate_hz': summary.rate_hz,
            'lateness_p50_ms': summary.lateness.p50 * 1e3,
            'lateness_p99_ms': summary.lateness.p99 * 1e3,
            'lateness_max_ms': summary.lateness.peak * 1e3,
            'missed_fraction': summary.missed_fraction}


def start_busy_loops(count: int) -> list[subprocess.Popen]:
    """Start ``count`` CPU-bound Python processes at normal priority."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(count)]


def stop_busy_loops(loops: list[subprocess.Popen]) -> None:
    """End the busy loops this benchmark started, by PID."""
    for proc in loops:
        proc.kill()
        proc.wait(timeout=10)


SHARED_MEMORY_ROW = 'shared_memory'   # the default executor on Fast DDS shared memory


def run(seconds: float, controller_args: list[str], busy_loops: int = 0,
        executors: Sequence[str] = EXECUTORS, shared_memory: bool = False) -> dict[str, object]:
    load_start = os.getloadavg()[0]
    loops = start_busy_loops(busy_loops)
    try:
        return measure(seconds, controller_args, busy_loops, load_start, executors,
                       shared_memory)
    finally:
        stop_busy_loops(loops)


def measure(seconds: float, controller_args: list[str], busy_loops: int, load_start: float,
            executors: Sequence[str], shared_memory: bool) -> dict[str, object]:
    """Measure the floor, then plant + controller once per row; ``busy_loops`` already run."""
    floor = machine_floor(FLOOR_SECONDS)
    claim = claim_domain(BENCH_DOMAINS, purpose='bench_controller')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    logs = Path(tempfile.mkdtemp(prefix='bench_controller_'))
    rows: list[tuple[str, str, dict[str, str] | None]] = [
        (kind, kind, None) for kind in executors]
    if shared_memory:
        profile = logs / 'empty_profile.xml'
        profile.write_text(EMPTY_PROFILE)
        rows.append((SHARED_MEMORY_ROW, DEFAULT_EXECUTOR, {PROFILE_VARIABLE: str(profile)}))
    init_ros()
    observer = Observer()
    results: dict[str, dict[str, Any]] = {}
    try:
        for label, kind, env in rows:
            results[label] = measure_row(observer, seconds, kind, controller_args, env, logs)
            results[label]['transport'] = 'shared memory' if env else 'loopback UDP'
    finally:
        observer.close()
        rclpy.try_shutdown()
        claim.release()
    main_row = results.get(DEFAULT_EXECUTOR, next(iter(results.values())))
    result: dict[str, Any] = {
        'command': f'python -m bench.bench_controller --seconds {seconds:g}' + (
            f' --busy-loops {busy_loops}' if busy_loops else '') + (
            f' --executors {" ".join(executors)}' if tuple(executors) != EXECUTORS else '') + (
            ' --shared-memory' if shared_memory else '') + (
            f' --controller-args "{shlex.join(controller_args)}"' if controller_args else ''),
        'busy_loops': busy_loops,
        'machine': f'{platform.node()} ({os.cpu_count()} CPUs)',
        'load_average_1min': {'start': load_start, 'end': os.getloadavg()[0]},
        'span_s': main_row['span_s'],
        'controller': main_row['controller'],
        'subscriber_view': main_row['subscriber_view'],
        'executors': results,
    }
    if len(results) > 1:
        base = main_row['controller']['cpu_per_cycle_us']
        result['cpu_per_cycle_relative_to_default'] = {
            label: row['controller']['cpu_per_cycle_us'] / base for label, row in results.items()}
    result['machine_floor_empty_loop'] = floor
    result.update(judge(main_row, floor, busy_loops))
    return result


def measure_row(observer: Observer, seconds: float, kind: str, controller_args: list[str],
                env: dict[str, str] | None, logs: Path) -> dict[str, Any]:
    """Run plant + controller (executor ``kind``) for ``seconds`` and return their figures."""
    window = int(seconds * RATE_HZ)
    load_start = os.getloadavg()[0]
    observer.command_times.clear()
    observer.diagnostics.clear()
    plant = NodeProcess('plant', ['--ros-args', '-p', 'real_time_factor:=1.0',
                                  '-p', 'initial_state:=[0.0, 0.0, 0.1, 0.0]'], logs, env)
    controller = NodeProcess('controller', ['--ros-args', '-p', f'stats_window:={window}',
                                            '-p', f'executor:={kind}', *controller_args],
                             logs, env)
    try:
        end = time.monotonic() + START_TIMEOUT_S
        while not observer.command_times and time.monotonic() < end:
            observer.spin_for(0.1)
        if not observer.command_times:
            raise ProcessError(f'no motor_voltage within {START_TIMEOUT_S} s; logs in {logs}')
        observer.spin_for(SETTLE_S)
        observer.command_times.clear()
        threads0 = thread_cpu_ns(controller.pid)
        cpu0, t0 = cpu_seconds(controller.pid), time.monotonic()
        observer.spin_for(seconds)
        cpu1, t1 = cpu_seconds(controller.pid), time.monotonic()
        threads1 = thread_cpu_ns(controller.pid)
        observer.diagnostics.clear()
        observer.spin_for(DIAGNOSTICS_WAIT_S)
        if not observer.diagnostics:
            raise ProcessError('no diagnostics from the controller')
        # The first report after the span: its window (seconds * rate cycles) is the span.
        diag = observer.diagnostics[0][1]
        times = np.array(observer.command_times)
        times = times[times <= t1]
    finally:
        controller.stop()
        plant.stop()
    # Over the statistics window (the last `window` cycles), like the other figures.
    cycles = min(window, int(diag['cycles']))
    missed = int(diag['missed_cycles_window'])
    intervals_ms = np.diff(times) * 1e3
    return {
        'executor': kind,
        'load_average_1min': {'start': load_start, 'end': os.getloadavg()[0]},
        'span_s': t1 - t0,
        'controller': {
            'mode': diag['mode'],
            'rate_hz': float(diag['rate_hz']),
            'lateness_p50_ms': float(diag['lateness_p50_ms']),
            'lateness_p99_ms': float(diag['lateness_p99_ms']),
            'lateness_max_ms': float(diag['lateness_max_ms']),
            'period_jitter_p99_ms': float(diag['period_jitter_p99_ms']),
            'missed_cycles': missed,
            'missed_fraction': missed / max(1, cycles + missed),
            'cycles': cycles,
            'missed_cycles_whole_run': int(diag['missed_cycles']),
            'compute_p50_us': float(diag['compute_p50_us']),
            'compute_p99_us': float(diag['compute_p99_us']),
            'compute_max_us': float(diag['compute_max_us']),
            'cpu_per_cycle_us': (cpu1 - cpu0) / ((t1 - t0) * RATE_HZ) * 1e6,
            'cpu_fraction': (cpu1 - cpu0) / (t1 - t0),
            # Where it goes: each thread that ran at least 1 us per cycle over the span.
            'cpu_per_cycle_by_thread_us': {
                name: used for name, ns in threads1.items()
                if (used := (ns - threads0.get(name, 0)) / ((t1 - t0) * RATE_HZ) / 1e3) >= 1.0},
            'fault': diag['fault'],
        },
        'subscriber_view': {
            'commands': int(times.size),
            'rate_hz': float((times.size - 1) / (times[-1] - times[0])),
            'interval_p50_ms': float(np.percentile(intervals_ms, 50)),
            'interval_p99_ms': float(np.percentile(intervals_ms, 99)),
            'interval_max_ms': float(np.max(intervals_ms)),
            # How far an interval strays from the period: what the target judges (an interval
            # itself is about 5 ms, never <= 1 ms).
            'interval_jitter_p99_ms': float(np.percentile(
                np.abs(intervals_ms - 1e3 / RATE_HZ), 99)),
        },
    }


def judge(row: dict[str, Any], floor: dict[str, Any], busy_loops: int) -> dict[str, Any]:
    """Return the machine state and the targets met by ``row`` (none judged on a busy floor)."""
    c, s = row['controller'], row['subscriber_view']
    busy = busy_loops == 0 and floor['lateness_p99_ms'] > FLOOR_BUSY_P99_MS
    state = (f'{busy_loops} busy loops' if busy_loops else
             f'machine busy (floor p99 {floor["lateness_p99_ms"]:.3f} ms > '
             f'{FLOOR_BUSY_P99_MS} ms)' if busy else 'quiet')
    targets: dict[str, bool] = {}   # not judged on a busy floor: the machine is the limit
    if busy_loops:
        targets = {
            'p99_lateness_at_most_1ms': c['lateness_p99_ms'] <= LOADED_TARGET_P99_MS,
            'missed_below_0.5%': c['missed_fraction'] < LOADED_TARGET_MISSED,
            'no_fault': c['fault'] == 'none',
        }
    elif not busy:
        targets = {
            'rate_within_0.5%': abs(c['rate_hz'] - RATE_HZ) <= TARGET_RATE_ERROR * RATE_HZ,
            'p99_lateness_at_most_0.25ms': c['lateness_p99_ms'] <= TARGET_P99_MS,
            'max_lateness_at_most_2ms': c['lateness_max_ms'] <= TARGET_MAX_MS,
            'cpu_per_cycle_at_most_0.25ms': c['cpu_per_cycle_us'] <= TARGET_CPU_PER_CYCLE_US,
            'subscriber_interval_jitter_p99_at_most_1ms':
                s['interval_jitter_p99_ms'] <= TARGET_INTERVAL_P99_MS,
        }
    return {'machine_state': state, 'targets_executor': row['executor'],
            'targets_met': targets}


def main() -> None:
    """Run the benchmark, print the figures and save them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--seconds', type=positive_float, default=60.0, help='measured span (s)')
    parser.add_argument('--controller-args', default='',
                        help='extra ROS arguments for the controller, e.g. "-p v_max:=8.0"')
    parser.add_argument('--busy-loops', type=int, default=0, choices=range(0, 9),
                        metavar='N', help='CPU-bound processes beside the run (0..8)')
    parser.add_argument('--executors', nargs='+', choices=EXECUTORS, default=list(EXECUTORS),
                        help='the executors to run the controller with, one row each')
    parser.add_argument('--shared-memory', action='store_true',
                        help='add a row: the default executor on Fast DDS shared memory')
    parser.add_argument('--output', type=Path, default=None,
                        help='result file (default bench/results/controller.json, '
                        'controller_loaded.json with busy loops)')
    options = parser.parse_args()
    if options.output is None:
        name = 'controller_loaded.json' if options.busy_loops else 'controller.json'
        options.output = RESULTS / name
    if DEFAULT_EXECUTOR not in options.executors:
        parser.error(f'--executors must include {DEFAULT_EXECUTOR} (its row is judged)')
    executors = [kind for kind in EXECUTORS if kind in options.executors]
    result = run(options.seconds, shlex.split(options.controller_args), options.busy_loops,
                 executors, options.shared_memory)
    print(json.dumps(result, indent=2))
    save_json(options.output, result)


if __name__ == '__main__':
    main()
