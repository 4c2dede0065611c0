"""
Benchmark of the ``plant`` node: real-time-factor capacity and CPU use, each in its own process.

``python -m bench.bench_plant [--seconds 5] [--output FILE]`` (after ``source env.sh``).
Starts a fresh ``plant`` per case, as a user would, on a domain of its own, lets it settle,
then measures over ``--seconds`` of wall time:

- ``free_running``: ``real_time_factor:=0.0`` (as fast as possible), 0 V (no command,
  ``wait_for_command:=false``), nobody subscribed to ``joint_states``;
- ``free_running_subscribed``: the same with this process subscribed to ``joint_states``
  (DDS delivers every state; counts what arrived);
- ``lockstep``: ``lockstep:=true``, this process answering every state with one 0 V
  ``motor_voltage`` from an events executor (a trivial responder, the cheapest possible
  controller);
- ``lockstep_controller``: ``lockstep:=true`` with the real ``controller`` process
  (``lockstep:=true``) answering, tilted 0.1 rad: the speed of the deterministic mode that
  the tests, the demo and the benchmarks use;
- ``real_time``: the defaults (``real_time_factor:=1.0``, 1 kHz physics, 200 Hz publish), this
  process answering every state with 0 V (its reader of ``joint_states`` reliable, so the
  plant's writer also keeps up the reliable protocol with it, as with a recorder);
- ``real_time_controller``: the defaults with the real ``controller`` (its defaults: a 200 Hz
  loop thread reading the states best effort): CPU use as a user runs it.

Each runs with both ends on the default executor (``events``); the cases ending in
``_plant_single_threaded`` run the plant with ``executor:=single_threaded``, and
``lockstep_controller_single_threaded`` runs both the plant and the controller so (the
round trip before issue 24), in the same run for comparison.

The achieved real-time factor and publish rate come from the plant's own ``/diagnostics``
(sim seconds and states per wall second over its 1 s windows, median of the windows); CPU is
the plant process's user + system time from ``/proc/<pid>/stat`` over the span, as a fraction
of one core (all its threads). Targets: free-running >= 20x real time at 1 kHz physics and
200 Hz publish (issue 3); lockstep with the real controller >= 12x and the plant at real time
<= 10 % of a core, with this process answering and with the real controller (issue 24).
Saves ``bench/results/plant.json``.
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
import os
from pathlib import Path
import platform
import statistics
import tempfile
import time
from typing import Any, Callable

from bench.common import BENCH_DOMAINS, RESULTS, save_json
from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_lmi.arguments import positive_float
from ipc_lmi.contract import (
    DEFAULT_EXECUTOR, DIAGNOSTICS_TOPIC, EXECUTOR_SINGLE_THREADED, JOINT_STATES_TOPIC,
    MOTOR_VOLTAGE_TOPIC, PLANT_NODE, status_node)
from ipc_lmi.errors import ProcessError
from ipc_lmi.ros.runner import EXECUTOR_PARAMETER, init_ros, make_executor
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

DEFAULT_OUTPUT = RESULTS / 'plant.json'
PHYSICAL = Path(__file__).resolve().parent.parent / 'config' / 'physical.yaml'
TARGET_FREE_RUNNING = 20.0
TARGET_LOCKSTEP_CONTROLLER = 12.0
TARGET_REAL_TIME_CPU = 0.10   # of one core, at the defaults
DEFAULT_SECONDS = 5.0
SETTLE_S = 2.0
START_TIMEOUT_S = 60.0
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
QUEUE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

REAL_TIME_CASES = ('real_time', 'real_time_controller')
LOCKSTEP = ['lockstep:=true']
TILTED = ['lockstep:=true', 'initial_state:=[0.0, 0.0, 0.1, 0.0]']
CONTROLLER = ['--ros-args', '-p', 'lockstep:=true']
PLANT_SINGLE = [f'{EXECUTOR_PARAMETER}:={EXECUTOR_SINGLE_THREADED}']
CONTROLLER_SINGLE = [*CONTROLLER, '-p', f'{EXECUTOR_PARAMETER}:={EXECUTOR_SINGLE_THREADED}']

# name: (plant parameters, this process subscribes, this process answers, controller args)
CASES = {
    'free_running': (['real_time_factor:=0.0', 'wait_for_command:=false'], False, False, None),
    'free_running_subscribed': (['real_time_factor:=0.0', 'wait_for_command:=false'],
                                True, False, None),
    'lockstep': (LOCKSTEP, True, True, None),
    'lockstep_plant_single_threaded': (LOCKSTEP + PLANT_SINGLE, True, True, None),
    'lockstep_controller': (TILTED, False, False, CONTROLLER),
    'lockstep_controller_plant_single_threaded': (TILTED + PLANT_SINGLE, False, False,
                                                  CONTROLLER),
    'lockstep_controller_single_threaded': (TILTED + PLANT_SINGLE, False, False,
                                            CONTROLLER_SINGLE),
    'real_time': (['real_time_factor:=1.0'], True, True, None),
    'real_time_controller': (['real_time_factor:=1.0'], False, False, []),
    'real_time_plant_single_threaded': (['real_time_factor:=1.0'] + PLANT_SINGLE, True, True,
                                        None),
}


def cpu_seconds(pid: int) -> float:
    """Return user + system CPU seconds of a process (all its threads)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class Bench(Node):
    """Reads the plant's diagnostics; optionally subscribes to states and answers them."""

    def __init__(self, subscribe: bool, answer: bool) -> None:
        super().__init__('bench_plant')
        self.reports: list[dict[str, str]] = []
        self.states = 0
        self._answer = answer
        self._executor = make_executor(DEFAULT_EXECUTOR)
        self._executor.add_node(self)
        self._voltage = self.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, QUEUE)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        if subscribe:
            self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, QUEUE)

    def _on_state(self, msg: JointState) -> None:
        self.states += 1
        if self._answer:
            self._voltage.publish(Float64(data=0.0))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status_node(status.name)[1] == PLANT_NODE:
                self.reports.append({kv.key: kv.value for kv in status.values})

    def close(self) -> None:
        """Leave the executor and go."""
        self._executor.remove_node(self)
        self._executor.shutdown()
        self.destroy_node()

    def spin_for(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until is None


def run_case(name: str, seconds: float, log_dir: Path) -> dict[str, Any]:
    """Start a plant for one case, measure, stop it; return the figures."""
    params, subscribe, answer, controller_args = CASES[name]
    args = ['--ros-args', '-p', f'physical_params_file:={PHYSICAL}']
    for param in params:
        args += ['-p', param]
    plant = NodeProcess('plant', args, log_dir)
    controller = (None if controller_args is None
                  else NodeProcess('controller', controller_args, log_dir))
    node = Bench(subscribe, answer)
    try:
        if answer:  # wake a plant that waits for its first command
            node.spin_for(START_TIMEOUT_S, until=lambda: node.states > 0)
            node._voltage.publish(Float64(data=0.0))
        if not node.spin_for(START_TIMEOUT_S, until=lambda: len(node.reports) > 0):
            raise ProcessError(f'{name}: no diagnostics from the plant: {plant.output()[-500:]}')
        node.spin_for(SETTLE_S)
        first_report = len(node.reports)
        states0, cpu0, wall0 = node.states, cpu_seconds(plant.pid), time.monotonic()
        node.spin_for(seconds)
        cpu1, wall1, states1 = cpu_seconds(plant.pid), time.monotonic(), node.states
        windows = node.reports[first_report:]
        if not windows:
            raise ProcessError(f'{name}: no diagnostics during the measurement')
        last = windows[-1]
        span = wall1 - wall0
        return {
            'plant_parameters': params,
            'real_time_factor': statistics.median(
                float(w['real_time_factor_achieved']) for w in windows),
            'publish_rate_hz': statistics.median(
                float(w['publish_rate_hz_achieved']) for w in windows),
            'cpu_cores': (cpu1 - cpu0) / span,
            'states_received_per_s': (states1 - states0) / span if subscribe else None,
            'windows': len(windows),
            'deadline_misses': int(last['deadline_misses']),
            'lockstep_misses': int(last['lockstep_misses']),
            'command_timeouts': int(last['timeouts']),
        }
    finally:
        node.close()
        if controller is not None:
            controller.stop()
        plant.stop()


def main() -> int:
    """Run every case and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=positive_float, default=DEFAULT_SECONDS,
                        help='wall seconds measured per case (default 5)')
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument('--cases', nargs='+', choices=list(CASES), default=list(CASES),
                        help='cases to run (default: all)')
    args = parser.parse_args()
    claim = claim_domain(BENCH_DOMAINS, purpose='bench_plant')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    load_before = os.getloadavg()
    init_ros()
    results = {}
    try:
        with tempfile.TemporaryDirectory(prefix='bench_plant_') as logs:
            for name in args.cases:
                results[name] = run_case(name, args.seconds, Path(logs))
                print(f'{name:>41}: x{results[name]["real_time_factor"]:7.2f} real time, '
                      f'{results[name]["publish_rate_hz"]:8.0f} states/s, '
                      f'CPU {100.0 * results[name]["cpu_cores"]:5.1f}% of a core')
    finally:
        rclpy.shutdown()
        claim.release()
    free = results.get('free_running', {}).get('real_time_factor', float('nan'))
    paired = results.get('lockstep_controller', {}).get('real_time_factor', float('nan'))
    # The larger of the two real-time cases that ran: the target holds for both.
    real_time_cpu = max((results[name]['cpu_cores'] for name in REAL_TIME_CASES
                         if name in results), default=float('nan'))
    summary = {
        'benchmark': 'plant',
        'command': (f'python -m bench.bench_plant --seconds {args.seconds:g} --cases '
                    + ' '.join(args.cases)),
        'date': datetime.now(timezone.utc).isoformat(timespec='seconds'),
        'machine': {'cpus': os.cpu_count(), 'platform': platform.platform(),
                    'python': platform.python_version(), 'load_average_before': load_before},
        'rates': {'physics_hz': 1000.0, 'publish_hz': 200.0},
        'seconds_per_case': args.seconds,
        'cases': results,
        'target': {'free_running_real_time_factor_min': TARGET_FREE_RUNNING,
                   'met': free >= TARGET_FREE_RUNNING,
                   'lockstep_controller_real_time_factor_min': TARGET_LOCKSTEP_CONTROLLER,
                   'lockstep_controller_met': paired >= TARGET_LOCKSTEP_CONTROLLER,
                   'real_time_cpu_cores_max': TARGET_REAL_TIME_CPU,
                   'real_time_cpu_met': real_time_cpu <= TARGET_REAL_TIME_CPU},
    }
    save_json(args.output, summary)
    verdict = {True: 'met', False: 'NOT met'}
    print(f'free-running x{free:.1f} real time (target >= x{TARGET_FREE_RUNNING:g}): '
          f'{verdict[free >= TARGET_FREE_RUNNING]}; lockstep with the controller x{paired:.1f} '
          f'(>= x{TARGET_LOCKSTEP_CONTROLLER:g}): {verdict[paired >= TARGET_LOCKSTEP_CONTROLLER]}'
          f'; real time {100 * real_time_cpu:.1f} % of a core (<= '
          f'{100 * TARGET_REAL_TIME_CPU:g} %): {verdict[real_time_cpu <= TARGET_REAL_TIME_CPU]}'
          f'; load average {os.getloadavg()[0]:.2f} (before {load_before[0]:.2f}); saved '
          f'{args.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
