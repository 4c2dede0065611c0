"""
Benchmark: time from a SetParameters call on gain_service to the first command with the new gain.

``python -m bench.bench_gain_latency [--changes 60]``

Starts ``plant`` (real time, tilted 0.1 rad), ``gain_service`` and ``controller`` (real-time
loop thread, ``publish_command_info:=true``) as processes on a domain of their own. Each change
alternates ``q[0]`` between two values through ``AsyncParameterClient.set_parameters`` (the
SetParameters service ``ros2 param set`` calls), 0.2-0.4 s apart.

How a command is tied to its gain: the controller publishes ``~/command_info`` with every
command: the version of the gain it used, the voltage, x_ref and the state it used. The
latency of a change is the arrival time here of the first record whose version is newer than
before the call, minus the time just before the call (both on this process's monotonic clock,
so it includes the re-solve, both DDS hops, the controller's check and swap, the wait for the
next cycle and the delivery back here). Each such record's voltage is recomputed from its state
with the newly published gain: all must match (``verified``), so no latency is counted for a
command that was not computed with the new gain.

Target (issue 4): p95 < 50 ms. Saves ``bench/results/gain_latency.json``.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import random
import tempfile
import time
from typing import Callable

from bench.common import BENCH_DOMAINS, RESULTS, save_json
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_control.loop.control_law import saturate
from ipc_lmi.arguments import positive_int
from ipc_lmi.contract import (
    COMMAND_INFO_INDEX, COMMAND_INFO_RESOLVED, GAIN_SERVICE_NODE, GAIN_TOPIC)
from ipc_lmi.errors import ProcessError
from ipc_lmi.ros.runner import init_ros, spin_until
from ipc_lmi.ros.wire import INFO_QOS, LATCHED_QOS
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray

Q_CYCLE = ([100.0, 1.0, 2000.0, 1.0], [150.0, 1.0, 2000.0, 1.0])
PAUSE_S = (0.2, 0.4)
START_TIMEOUT_S = 60.0
CHANGE_TIMEOUT_S = 5.0
V_MAX = 10.0
VOLTAGE_TOLERANCE = 1e-9
# The longest one wait for callbacks blocks before a predicate is read: short, so a wait ends
# within 1 ms of what it waits for (the latencies themselves are stamped in the callbacks).
SPIN_STEP_S = 0.001
TARGET_P95_MS = 50.0
VERSION, VOLTAGE, X_REF, X, THETADOT = (
    COMMAND_INFO_INDEX[name] for name in ('gain_version', 'voltage', 'x_ref', 'x', 'thetadot'))


class Observer(Node):
    """Collect command records and published gains with their arrival times."""

    def __init__(self) -> None:
        super().__init__('bench_gain_latency_observer')
        self.records: list[tuple[float, np.ndarray]] = []
        self.gains: list[tuple[float, np.ndarray]] = []
        self.create_subscription(Float64MultiArray, COMMAND_INFO_RESOLVED, self._on_info,
                                 INFO_QOS)
        self.create_subscription(Float64MultiArray, GAIN_TOPIC, self._on_gain, LATCHED_QOS)
        self.params = AsyncParameterClient(self, GAIN_SERVICE_NODE)

    def _on_info(self, msg: Float64MultiArray) -> None:
        self.records.append((time.monotonic(), np.array(msg.data)))

    def _on_gain(self, msg: Float64MultiArray) -> None:
        self.gains.append((time.monotonic(), np.array(msg.data)))

    def spin_until(self, predicate: Callable[[], object], timeout: float) -> bool:
        return spin_until(self, predicate, timeout, step=SPIN_STEP_S)

    def version(self) -> int:
        return int(self.records[-1][1][VERSION]) if self.records else -1


def expected_voltage(gain: np.ndarray, record: np.ndarray) -> float:
    """Return the voltage ``gain`` gives for the state and x_ref in a command record."""
    state = record[X:THETADOT + 1].copy()
    state[0] -= record[X_REF]
    return saturate(float(gain @ state), V_MAX)


def measure(observer: Observer, changes: int) -> list[dict[str, float]]:
    rows = []
    rng = random.Random(1)
    for index in range(changes):
        version = observer.version()
        n_records, n_gains = len(observer.records), len(observer.gains)
        q = Q_CYCLE[(index + 1) % len(Q_CYCLE)]
        called = time.monotonic()
        future = observer.params.set_parameters([Parameter('q', value=q)])
        if not observer.spin_until(lambda: observer.version() > version, CHANGE_TIMEOUT_S):
            raise ProcessError(f'change {index}: no command with a new gain version')
        first = next(t for t, r in observer.records[n_records:] if r[VERSION] > version)
        observer.spin_until(future.done, CHANGE_TIMEOUT_S)
        result = future.result().results[0]
        if not result.successful:
            raise ProcessError(f'change {index} refused: {result.reason}')
        responded = time.monotonic()
        observer.spin_until(lambda: len(observer.gains) > n_gains, CHANGE_TIMEOUT_S)
        gain_time, gain = observer.gains[-1]
        new = [r for t, r in observer.records[n_records:] if r[VERSION] > version]
        verified = all(abs(r[VOLTAGE] - expected_voltage(gain, r)) <= VOLTAGE_TOLERANCE
                       for r in new)
        rows.append({'latency_ms': (first - called) * 1e3,
                     'gain_seen_ms': (gain_time - called) * 1e3,
                     'set_response_ms': (responded - called) * 1e3,
                     'verified': verified})
        observer.spin_until(lambda: False, rng.uniform(*PAUSE_S))
    return rows


def run(changes: int) -> dict[str, object]:
    load_start = os.getloadavg()[0]
    claim = claim_domain(BENCH_DOMAINS, purpose='bench_gain_latency')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    logs = Path(tempfile.mkdtemp(prefix='bench_gain_latency_'))
    init_ros()
    observer = Observer()
    nodes = [NodeProcess('plant', ['--ros-args', '-p', 'real_time_factor:=1.0',
                                   '-p', 'initial_state:=[0.0, 0.0, 0.1, 0.0]'], logs),
             NodeProcess('gain_service', [], logs),
             NodeProcess('controller', ['--ros-args', '-p', 'publish_command_info:=true'], logs)]
    try:
        if not (observer.params.wait_for_services(timeout_sec=START_TIMEOUT_S) and
                observer.spin_until(lambda: observer.version() >= 1, START_TIMEOUT_S)):
            raise ProcessError(f'the system did not come up; logs in {logs}')
        observer.spin_until(lambda: False, 2.0)
        rows = measure(observer, changes)
    finally:
        for node in reversed(nodes):
            node.stop()
        observer.destroy_node()
        rclpy.try_shutdown()
        claim.release()
    latency = np.array([row['latency_ms'] for row in rows])
    result = {
        'command': f'python -m bench.bench_gain_latency --changes {changes}',
        'machine': f'{platform.node()} ({os.cpu_count()} CPUs)',
        'load_average_1min': {'start': load_start, 'end': os.getloadavg()[0]},
        'changes': changes,
        'all_verified': all(row['verified'] for row in rows),
        'latency_ms': {'median': float(np.median(latency)),
                       'p95': float(np.percentile(latency, 95)),
                       'max': float(np.max(latency)), 'min': float(np.min(latency))},
        'gain_seen_here_ms_median': float(np.median([r['gain_seen_ms'] for r in rows])),
        'set_response_ms_median': float(np.median([r['set_response_ms'] for r in rows])),
        'target_p95_below_50ms': bool(np.percentile(latency, 95) < TARGET_P95_MS),
        'per_change': rows,
    }
    return result


def main() -> None:
    """Run the benchmark, print the figures and save them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--changes', type=positive_int, default=60, help='number of gain changes')
    parser.add_argument('--output', type=Path, default=RESULTS / 'gain_latency.json')
    options = parser.parse_args()
    result = run(options.changes)
    summary = {key: value for key, value in result.items() if key != 'per_change'}
    print(json.dumps(summary, indent=2))
    save_json(options.output, result)


if __name__ == '__main__':
    main()
