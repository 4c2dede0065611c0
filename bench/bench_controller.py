"""
Benchmark: the controller's loop in real time (wall clock) against the plant for 60 s.

``python -m bench.bench_controller [--seconds 60] [--busy-loops 2] [--controller-args "..."]``

Starts ``plant`` (real_time_factor 1.0, tilted 0.1 rad) and ``controller`` (defaults, loop
thread on the monotonic clock) as processes, as a user would, on a domain of its own. Figures:

- from the controller's own /diagnostics (its statistics window is set to the measured
  span): achieved rate, lateness of each cycle's start behind its deadline (p50/p99/max),
  missed cycles (deadlines that passed without a cycle), compute time per cycle;
- CPU per cycle: the controller process's user + system CPU time (``/proc/<pid>/stat``) over
  the span, divided by the cycles done (includes its executor thread and DDS threads);
- as a subscriber in this process sees it: the rate and interval spread of ``motor_voltage``
  (adds DDS delivery and this process's own scheduling);
- the machine's floor, measured first: the same ``PeriodicLoop`` and statistics with an empty
  step, at the controller's default SCHED_FIFO priority, in this process with no ROS running.
  On this shared VM the whole guest stalls for up to ~100 ms when it is saturated, whatever
  the priority; the floor shows how much of the controller's figures is the machine. A quiet
  run whose floor is itself off (p99 > 0.2 ms) is marked "machine busy": its figures say
  more about the machine than about the controller, and its targets are not judged;
- the load average (1 min) before and after.

``--busy-loops N`` starts N CPU-bound processes (``python3 -c 'while True: pass'``, normal
priority) before the floor and the run, and ends them by PID after: the loaded row.

Targets, quiet (issue 11): rate within 0.5 % of 200 Hz, lateness p99 <= 0.25 ms and max
<= 2 ms, CPU per cycle <= 0.2 ms, the subscriber's command interval p99 <= 1 ms. Loaded (two
busy loops): lateness p99 <= 1 ms, missed < 0.5 %, no fault. Saves
``bench/results/controller.json`` (``controller_loaded.json`` with busy loops).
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
from typing import Any

from bench.common import BENCH_DOMAINS, RESULTS, save_json
from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_control.loop.periodic import PeriodicLoop
from ipc_control.loop.stats import LoopStats
from ipc_lmi.arguments import positive_float
from ipc_lmi.contract import CONTROLLER_NODE, DIAGNOSTICS_TOPIC, MOTOR_VOLTAGE_TOPIC, status_node
from ipc_lmi.errors import ProcessError
from ipc_lmi.ros.runner import init_ros
import numpy as np
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64

RATE_HZ = 200.0
TARGET_RATE_ERROR = 0.005
TARGET_P99_MS = 0.25
TARGET_MAX_MS = 2.0
TARGET_CPU_PER_CYCLE_US = 200.0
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


def cpu_seconds(pid: int) -> float:
    """Return user + system CPU seconds of a process (all its threads)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class Observer(Node):
    """Collect motor_voltage arrival times and the controller's diagnostics."""

    def __init__(self) -> None:
        super().__init__('bench_controller_observer')
        self.command_times: list[float] = []
        self.diagnostics: list[tuple[float, dict[str, str]]] = []
        self.create_subscription(Float64, MOTOR_VOLTAGE_TOPIC, self._on_command, 100)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)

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
            rclpy.spin_once(self, timeout_sec=0.05)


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


def run(seconds: float, controller_args: list[str], busy_loops: int = 0) -> dict[str, object]:
    load_start = os.getloadavg()[0]
    loops = start_busy_loops(busy_loops)
    try:
        return measure(seconds, controller_args, busy_loops, load_start)
    finally:
        stop_busy_loops(loops)


def measure(seconds: float, controller_args: list[str], busy_loops: int,
            load_start: float) -> dict[str, object]:
    """Measure the floor, then plant + controller; ``busy_loops`` are already running."""
    floor = machine_floor(FLOOR_SECONDS)
    claim = claim_domain(BENCH_DOMAINS, purpose='bench_controller')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    window = int(seconds * RATE_HZ)
    logs = Path(tempfile.mkdtemp(prefix='bench_controller_'))
    init_ros()
    observer = Observer()
    plant = NodeProcess('plant', ['--ros-args', '-p', 'real_time_factor:=1.0',
                                  '-p', 'initial_state:=[0.0, 0.0, 0.1, 0.0]'], logs)
    controller = NodeProcess('controller', ['--ros-args', '-p', f'stats_window:={window}',
                                            *controller_args], logs)
    try:
        end = time.monotonic() + START_TIMEOUT_S
        while not observer.command_times and time.monotonic() < end:
            observer.spin_for(0.1)
        if not observer.command_times:
            raise ProcessError(f'no motor_voltage within {START_TIMEOUT_S} s; logs in {logs}')
        observer.spin_for(SETTLE_S)
        observer.command_times.clear()
        cpu0, t0 = cpu_seconds(controller.pid), time.monotonic()
        observer.spin_for(seconds)
        cpu1, t1 = cpu_seconds(controller.pid), time.monotonic()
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
        observer.destroy_node()
        rclpy.try_shutdown()
        claim.release()
    # Over the statistics window (the last `window` cycles), like the other figures.
    cycles = min(window, int(diag['cycles']))
    missed = int(diag['missed_cycles_window'])
    intervals_ms = np.diff(times) * 1e3
    result: dict[str, Any] = {
        'command': f'python -m bench.bench_controller --seconds {seconds:g}' + (
            f' --busy-loops {busy_loops}' if busy_loops else '') + (
            f' --controller-args "{shlex.join(controller_args)}"' if controller_args else ''),
        'busy_loops': busy_loops,
        'machine': f'{platform.node()} ({os.cpu_count()} CPUs)',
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
            'fault': diag['fault'],
        },
        'subscriber_view': {
            'commands': int(times.size),
            'rate_hz': float((times.size - 1) / (times[-1] - times[0])),
            'interval_p50_ms': float(np.percentile(intervals_ms, 50)),
            'interval_p99_ms': float(np.percentile(intervals_ms, 99)),
            'interval_max_ms': float(np.max(intervals_ms)),
        },
    }
    c = result['controller']
    s = result['subscriber_view']
    result['machine_floor_empty_loop'] = floor
    busy = busy_loops == 0 and floor['lateness_p99_ms'] > FLOOR_BUSY_P99_MS
    result['machine_state'] = (
        f'{busy_loops} busy loops' if busy_loops else
        f'machine busy (floor p99 {floor["lateness_p99_ms"]:.3f} ms > {FLOOR_BUSY_P99_MS} ms)'
        if busy else 'quiet')
    if busy_loops:
        result['targets_met'] = {
            'p99_lateness_at_most_1ms': c['lateness_p99_ms'] <= LOADED_TARGET_P99_MS,
            'missed_below_0.5%': c['missed_fraction'] < LOADED_TARGET_MISSED,
            'no_fault': c['fault'] == 'none',
        }
    elif not busy:
        result['targets_met'] = {
            'rate_within_0.5%': abs(c['rate_hz'] - RATE_HZ) <= TARGET_RATE_ERROR * RATE_HZ,
            'p99_lateness_at_most_0.25ms': c['lateness_p99_ms'] <= TARGET_P99_MS,
            'max_lateness_at_most_2ms': c['lateness_max_ms'] <= TARGET_MAX_MS,
            'cpu_per_cycle_at_most_0.2ms': c['cpu_per_cycle_us'] <= TARGET_CPU_PER_CYCLE_US,
            'subscriber_interval_p99_at_most_1ms':
                s['interval_p99_ms'] <= TARGET_INTERVAL_P99_MS,
        }
    else:
        result['targets_met'] = {}   # not judged: the floor says the machine is the limit
    return result


def main() -> None:
    """Run the benchmark, print the figures and save them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--seconds', type=positive_float, default=60.0, help='measured span (s)')
    parser.add_argument('--controller-args', default='',
                        help='extra ROS arguments for the controller, e.g. "-p v_max:=8.0"')
    parser.add_argument('--busy-loops', type=int, default=0, choices=range(0, 9),
                        metavar='N', help='CPU-bound processes beside the run (0..8)')
    parser.add_argument('--output', type=Path, default=None,
                        help='result file (default bench/results/controller.json, '
                        'controller_loaded.json with busy loops)')
    options = parser.parse_args()
    if options.output is None:
        name = 'controller_loaded.json' if options.busy_loops else 'controller.json'
        options.output = RESULTS / name
    result = run(options.seconds, shlex.split(options.controller_args), options.busy_loops)
    print(json.dumps(result, indent=2))
    save_json(options.output, result)


if __name__ == '__main__':
    main()
