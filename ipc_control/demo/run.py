"""
The headless demo (``make demo``): the whole system as separate processes, scripted, then analysed.

Starts ``record``, ``plant``, ``gain_service`` and ``controller`` exactly as a user would with
``ros2 run`` (the shipped parameter files, its own ROS domain, LOCALHOST discovery), with the
plant in lockstep, and plays the scenario of ``ipc_control.demo.scenario`` (tilt recovery,
set-point step, live retune, a refused bad set, a push). Every action takes effect at an exact
plant time, whatever the machine's load: the plant stops before the state of each scripted
time (its ``pause_at`` parameter), the driver acts and confirms the effect (the parameter
service's answer, the controller's gain version, the plant's push count on /diagnostics),
then lets the plant go on (docs/demo.md, "Deterministic runs"). At the end the plant stops
again, every process is stopped with SIGINT, the bag is analysed, and the run's fingerprint is
compared with the previous run's in the same folder: two runs are identical or the demo fails.
Exit status 0 only if every step behaved as expected.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Wrench
import ipc_control
from ipc_control.analysis.fingerprint import code_digest, Fingerprint, fingerprint
from ipc_control.bag.reader import read_bag
from ipc_control.demo.processes import claim_domain, NodeProcess, run_executable
from ipc_control.demo.scenario import (
    Action, judge_balance, Scenario, ScenarioLog, SCENARIOS)
import ipc_lmi
from ipc_lmi.contract import (
    CART_JOINT, COMMAND_INFO_RESOLVED, CONTROLLER_NODE, DIAG_COMMAND_READERS,
    DIAG_DISTURBANCES, DIAG_GAIN_READERS, DIAG_GAIN_VERSION, DIAG_INFO_READERS, DIAG_PAUSED,
    DIAG_SIM_TIME, DIAG_STATE_READERS, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC, GAIN_SERVICE_NODE,
    GAIN_TOPIC, JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, PENDULUM_JOINT, PLANT_NODE)
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, EXIT_INTERRUPTED
from ipc_lmi.physical import default_config_dir
from ipc_lmi.ros.runner import init_ros, install_shutdown_signals
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, LATCHED_QOS
import ipc_sim
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from tqdm import tqdm

DEMO_DOMAINS = range(220, 233)
STATE_QOS = 1000          # the driver keeps every state it judges
START_TIMEOUT = 60.0      # s wall: nodes up, first gain, everything matched
STOP_WAIT = 60.0          # s wall: the plant reaching one scripted stop
CONFIRM_TIMEOUT = 20.0    # s wall: an action's effect confirmed
PARAM_TIMEOUT = 20.0      # s wall: one SetParameters call
STOP_TIMEOUT = 15.0       # s wall: a node ending after SIGINT
ANALYSIS_TIMEOUT = 600.0  # s wall: analyze with the animation, on a loaded machine
DISCOVERY_SETTLE = 1.0    # s wall: let DDS finish matching before plant time starts
PUBLISH_PERIOD = 0.005    # s: the plant's publish period (plant.yaml, publish_rate_hz 200)
TIME_TOL = 1e-6           # s: plant times compare equal this close (stamps are whole ns)
# A paused plant publishes no state; the controller's wall-clock watchdog (1 s by default)
# would take a long pause on a loaded machine for a dead plant.
PAUSE_WATCHDOG = 30.0     # s wall
CONTROLLER_DIAGNOSTICS_PERIOD = 0.1  # s wall: how soon the controller reports a new gain
DEFAULT_OUT = Path('runs/demo')
FINGERPRINT = 'fingerprint.json'
# What `analyze` writes beside the bag folder (the run's report, `make docs` copies it).
ANALYSIS_FILES = ('report.json', 'report.md', 'response.png', 'timing.png', 'run.gif',
                  FINGERPRINT)
PROGRESS_INTERVAL = 0.5   # s wall between progress bar updates
# Subscribers each stream needs before plant time starts, in the graph the driver sees (it
# counts itself) and as the publishers report them on /diagnostics (which is what delivery
# depends on): joint_states to the controller, recorder and driver; motor_voltage to the
# plant and recorder; command_info to the recorder; gain to the controller, recorder and driver
# (latched with depth 1: a recorder matched after a retune would hold only the newest gain);
# disturbance (the driver's own publisher) to the plant and recorder.
MATCHES = ((JOINT_STATES_TOPIC, 3), (MOTOR_VOLTAGE_TOPIC, 2), (COMMAND_INFO_RESOLVED, 1),
           (DISTURBANCE_TOPIC, 2), (GAIN_TOPIC, 3))
PUBLISHER_MATCHES = ((PLANT_NODE, DIAG_STATE_READERS, 3),
                     (CONTROLLER_NODE, DIAG_COMMAND_READERS, 2),
                     (CONTROLLER_NODE, DIAG_INFO_READERS, 1),
                     (GAIN_SERVICE_NODE, DIAG_GAIN_READERS, 3))
PUSH_READERS = 2
REPORT_KEYS = ((PLANT_NODE, DIAG_PAUSED), (CONTROLLER_NODE, DIAG_GAIN_VERSION),
               (GAIN_SERVICE_NODE, DIAG_GAIN_READERS))


class DemoDriver(Node):
    """Watches the run and carries out the scenario's actions over ROS."""

    def __init__(self) -> None:
        super().__init__('ipc_lmi_demo')
        self.stamps: list[float] = []
        self.states: list[list[float]] = []
        self.gains: list[list[float]] = []
        # The newest /diagnostics values of each node, told apart by a key only it reports.
        self.reports: dict[str, dict[str, str]] = {
            PLANT_NODE: {}, CONTROLLER_NODE: {}, GAIN_SERVICE_NODE: {}}
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, STATE_QOS)
        self.create_subscription(Float64MultiArray, GAIN_TOPIC, self._on_gain, LATCHED_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)
        self.push_pub = self.create_publisher(Wrench, DISTURBANCE_TOPIC, 10)
        self.params = {name: AsyncParameterClient(self, name)
                       for name in (CONTROLLER_NODE, GAIN_SERVICE_NODE, PLANT_NODE)}

    def _on_state(self, msg: JointState) -> None:
        pos = dict(zip(msg.name, msg.position))
        vel = dict(zip(msg.name, msg.velocity))
        try:
            state = [pos[CART_JOINT], vel[CART_JOINT], pos[PENDULUM_JOINT], vel[PENDULUM_JOINT]]
        except KeyError:
            return
        self.stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        self.states.append(state)

    def _on_gain(self, msg: Float64MultiArray) -> None:
        self.gains.append(list(msg.data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {item.key: item.value for item in status.values}
            for node, key in REPORT_KEYS:
                if key in values:
                    self.reports[node] = values
                    break

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``predicate`` holds or ``timeout`` wall seconds pass."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            rclpy.spin_once(self, timeout_sec=0.01)
        return True

    def paused_at(self, t: float) -> bool:
        """Tell whether the plant reports being stopped at plant time ``t``."""
        plant = self.reports[PLANT_NODE]
        return (plant.get(DIAG_PAUSED) == 'True'
                and abs(float(plant.get(DIAG_SIM_TIME, 'nan')) - t) < TIME_TOL)

    def gain_version(self) -> int:
        return int(self.reports[CONTROLLER_NODE].get(DIAG_GAIN_VERSION, '-1'))

    def pushes(self) -> int:
        return int(self.reports[PLANT_NODE].get(DIAG_DISTURBANCES, '-1'))

    def set_params(self, node: str, values: dict) -> tuple[bool, str]:
        """Call SetParameters on ``node`` (what ``ros2 param set`` does); (ok, reason)."""
        client = self.params[node]
        if not client.wait_for_services(timeout_sec=PARAM_TIMEOUT):
            return False, f'no parameter services on {node}'
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        rclpy.spin_until_future_complete(self, future, timeout_sec=PARAM_TIMEOUT)
        if future.result() is None:
            return False, f'set_parameters on {node} timed out'
        results = future.result().results
        return all(r.successful for r in results), '; '.join(r.reason for r in results)

    def push(self, force: float) -> None:
        msg = Wrench()
        msg.force.x = float(force)
        self.push_pub.publish(msg)


def start_support(run_dir: Path, config: Path) -> list[NodeProcess]:
    """Start recorder, gain service and controller; with no plant yet, nothing moves."""
    logs = run_dir / 'logs'
    # No topic list: record's default records everything the analysis uses.
    record = NodeProcess('record', ['--output', str(run_dir / 'bag')], logs)
    # Persistence off: a scripted run must not restore a user's (or its last run's) retune.
    gain = NodeProcess('gain_service', [
        '--ros-args', '--params-file', str(config / 'gain_policy.yaml'),
        '--params-file', str(config / 'gain_service.yaml'),
        '-p', "persist_file:=''"], logs)
    controller = NodeProcess('controller', [
        '--ros-args', '--params-file', str(config / 'gain_policy.yaml'),
        '--params-file', str(config / 'controller.yaml'),
        '-p', 'lockstep:=true', '-p', 'use_sim_time:=true',
        '-p', 'publish_command_info:=true', '-p', f'watchdog_timeout:={PAUSE_WATCHDOG}',
        '-p', f'diagnostics_period:={CONTROLLER_DIAGNOSTICS_PERIOD}'], logs)
    return [controller, gain, record]


def start_plant(run_dir: Path, scenario: Scenario, config: Path) -> NodeProcess:
    """Start the lockstep plant stopped at plant time 0, before its first state."""
    state = '[' + ', '.join(repr(float(v)) for v in scenario.initial_state) + ']'
    return NodeProcess('plant', [
        '--ros-args', '--params-file', str(config / 'plant.yaml'), '-p', 'lockstep:=true',
        '-p', f'initial_state:={state}', '-p', 'pause_at:=0.0'], run_dir / 'logs')


def _matched(driver: DemoDriver) -> bool:
    return (all(driver.count_subscribers(topic) >= n for topic, n in MATCHES)
            and driver.push_pub.get_subscription_count() >= PUSH_READERS
            and all(int(driver.reports[node].get(key, '0')) >= n
                    for node, key, n in PUBLISHER_MATCHES))


def bring_up(driver: DemoDriver, processes: list[NodeProcess], run_dir: Path,
             scenario: Scenario, config: Path) -> str | None:
    """Start the system and wait until it stands at plant time 0; return what failed."""
    end = time.monotonic() + START_TIMEOUT

    def left() -> float:
        return max(end - time.monotonic(), 0.0)

    recorder = processes[-1]
    if not recorder.wait_for_output('record: recording', left()):
        return 'the recorder did not start'
    processes.insert(2, start_plant(run_dir, scenario, config))
    if not driver.wait_for(lambda: driver.paused_at(0.0), left()):
        return 'the plant did not report its stop at plant time 0'
    # The controller takes the gain service's start-up gain (version 1) before time starts.
    if not driver.wait_for(lambda: bool(driver.gains) and driver.gain_version() >= 1, left()):
        return "the controller did not apply the gain service's gain"
    for node in driver.params:
        if not driver.params[node].wait_for_services(timeout_sec=left()):
            return f'no parameter services on {node}'
    if not driver.wait_for(lambda: _matched(driver), left()):
        return 'not every stream was matched: ' + ', '.join(
            [f'{t} {driver.count_subscribers(t)}/{n}' for t, n in MATCHES]
            + [f'disturbance readers {driver.push_pub.get_subscription_count()}/{PUSH_READERS}']
            + [f'{key} {driver.reports[node].get(key)}/{n}'
               for node, key, n in PUBLISHER_MATCHES])
    driver.wait_for(lambda: False, DISCOVERY_SETTLE)
    return None


def run_action(driver: DemoDriver, action: Action, log: ScenarioLog) -> None:
    """Carry out one scripted action while the plant stands, and confirm its effect."""
    at = f'at plant time {action.time:.3f} s'
    if action.kind == 'set_x_ref':
        # The controller's post-set callback has run when the service answers.
        ok, reason = driver.set_params(CONTROLLER_NODE, {'x_ref': float(action.value)})
        log.record(action.label, ok, f'{at}: ' + (reason or 'accepted'))
    elif action.kind == 'retune':
        gains, version = len(driver.gains), driver.gain_version()
        ok, reason = driver.set_params(GAIN_SERVICE_NODE, action.value)
        applied = ok and driver.wait_for(
            lambda: len(driver.gains) > gains and driver.gain_version() > version,
            CONFIRM_TIMEOUT)
        detail = (f'{at}: new K = {np.round(driver.gains[-1], 3).tolist()}, controller gain '
                  f'version {driver.gain_version()}' if applied
                  else f'no new gain applied ({reason or "no gain version change"})')
        log.record(action.label, applied, detail)
    elif action.kind == 'bad_retune':
        gains = len(driver.gains)
        ok, reason = driver.set_params(GAIN_SERVICE_NODE, action.value)
        log.record(action.label, (not ok) and bool(reason) and len(driver.gains) == gains,
                   f'refused: {reason}' if not ok else 'ACCEPTED (should have been refused)')
    elif action.kind == 'push':
        count = driver.pushes()
        driver.push(float(action.value))
        taken = driver.wait_for(lambda: driver.pushes() > count, CONFIRM_TIMEOUT)
        log.record(action.label, taken, f'{at}: taken by the plant' if taken
                   else 'the plant did not report the push')


def stop_at(driver: DemoDriver, t: float) -> bool:
    """Let the plant run to plant time ``t`` and stop there; True once it stands."""
    ok, _ = driver.set_params(PLANT_NODE, {'pause_at': float(t)})
    last = t - PUBLISH_PERIOD
    return ok and driver.wait_for(
        lambda: driver.paused_at(t) and bool(driver.stamps)
        and driver.stamps[-1] >= last - TIME_TOL, STOP_WAIT)


def play(driver: DemoDriver, scenario: Scenario, log: ScenarioLog) -> bool:
    """Run the timeline stop by stop; False if the plant did not reach a stop."""
    actions = sorted(scenario.actions, key=lambda a: a.time)
    checks = sorted(scenario.checks, key=lambda c: c.time)
    with tqdm(total=scenario.duration, unit='plant s', desc='demo', leave=True,
              mininterval=PROGRESS_INTERVAL,
              bar_format='{l_bar}{bar}| {n:.1f}/{total:.0f} plant s [{elapsed}]') as bar:
        for t in scenario.stops():
            if not stop_at(driver, t):
                log.record(f'plant stopped at {t:.3f} s', False,
                           f'no stop within {STOP_WAIT:.0f} s wall')
                return False
            bar.update(t - bar.n)
            for check in [c for c in checks if abs(c.time - t) < TIME_TOL]:
                ok, detail = judge_balance(check, np.array(driver.states[-1]))
                log.record(f'{check.label} (t = {driver.stamps[-1]:.3f} s)', ok, detail)
            for action in [a for a in actions if abs(a.time - t) < TIME_TOL]:
                run_action(driver, action, log)
    return True


def run_scenario(driver: DemoDriver, processes: list[NodeProcess], run_dir: Path,
                 scenario: Scenario, config: Path, log: ScenarioLog, started: float) -> None:
    """Bring the system up, play the scenario and judge the run as a whole."""
    missing = bring_up(driver, processes, run_dir, scenario, config)
    if missing is not None:
        log.record('system up', False, f'{missing} within {START_TIMEOUT:.0f} s; '
                   f'see {run_dir / "logs"}')
        return
    log.record('system up', True, f'in {time.monotonic() - started:.1f} s wall')
    finished = play(driver, scenario, log)
    log.record('scenario finished', finished,
               f'plant stopped at {scenario.duration:.3f} s' if finished else 'stalled')
    retunes = sum(a.kind == 'retune' for a in scenario.actions)
    published = len(driver.gains)
    log.record('only accepted changes published a gain', published == 1 + retunes,
               f'{published} gains on the topic (the start-up one + {retunes} retune)')


def stop_system(processes: list[NodeProcess], log: ScenarioLog) -> None:
    """SIGINT every node in turn (controller first, recorder last); each must end cleanly."""
    for proc in processes:
        alive = proc.alive()
        code = proc.stop(timeout=STOP_TIMEOUT)
        log.record(f'{proc.name} stopped cleanly', alive and code == 0,
                   f'exit code {code}' + ('' if alive else ' (had already ended)'))


def code_roots() -> list[Path]:
    """Return the packages and the configuration whose code makes a run (its fingerprint)."""
    roots = []
    for package in (ipc_control, ipc_lmi, ipc_sim):
        if package.__file__ is None:  # a regular package always has its __init__.py
            raise IpcLmiError(f'package {package.__name__} has no file')
        roots.append(Path(package.__file__).resolve().parent)
    return roots + [default_config_dir()]


def judge_run(run_dir: Path, scenario: Scenario, previous: Fingerprint | None,
              log: ScenarioLog) -> None:
    """Judge the run from its analysis, and compare it with the previous run here."""
    report = json.loads((run_dir / 'report.json').read_text())
    extremes = report['run_extremes']
    peak = extremes['max_abs_theta_deg']
    limit = np.degrees(scenario.fall_limit)
    log.record('balanced throughout', peak < limit,
               f'max |theta| = {peak:.2f} deg over the run (analysis; limit {limit:.1f})')
    recording = report['recording']
    log.record('nothing lost in the recording', recording['lossless'],
               'no gap in any stream' if recording['lossless'] else
               f'{recording["gap_count"]} gaps, {recording["missing_s"]:.3f} s missing')
    try:
        mine = fingerprint(read_bag(run_dir / 'bag', progress=False), report,
                           code_digest(code_roots()))
    except IpcLmiError as err:
        log.record('run fingerprinted', False, str(err))
        return
    (run_dir / FINGERPRINT).write_text(mine.to_json())
    if previous is None:
        print(f'(no previous run in {run_dir} to compare with; fingerprint written)')
        return
    if previous.code != mine.code:
        print(f'(the previous run in {run_dir} was made by other code or configuration: not '
              'compared; fingerprint written for the next run)')
        return
    differences = mine.differences(previous)
    log.record('identical to the previous run', not differences,
               f'{mine.joint_states_count} states, {mine.motor_voltage_count} commands and the '
               'analysis table equal' if not differences else '; '.join(differences))


def print_log(log: ScenarioLog) -> None:
    width = max(len(label) for label, _, _ in log.entries)
    print('\nScenario')
    for label, ok, detail in log.entries:
        print(f'  [{"ok" if ok else "FAIL"}] {label:<{width}}  {detail}')


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT,
                        help='folder for the bag, the logs and the analysis (default '
                        f'{DEFAULT_OUT}, ignored by git)')
    parser.add_argument('--scenario', choices=sorted(SCENARIOS), default='default',
                        help='the scripted run (default: about 21 s of plant time; short: 9 s)')
    return parser.parse_args(argv)


def previous_fingerprint(run_dir: Path) -> Fingerprint | None:
    """Return the fingerprint the last run in ``run_dir`` left, if any."""
    try:
        return Fingerprint.from_json((run_dir / FINGERPRINT).read_text())
    except (OSError, ValueError, TypeError):
        return None


def clear(run_dir: Path) -> None:
    """Remove the previous run: the recorder refuses to write into an old bag."""
    for previous in ('bag', 'logs'):
        shutil.rmtree(run_dir / previous, ignore_errors=True)
    for previous in ANALYSIS_FILES:
        (run_dir / previous).unlink(missing_ok=True)


def analyse(run_dir: Path, log: ScenarioLog) -> bool:
    """Run ``analyze --video`` on the bag; True if it wrote the report and the animation."""
    # Run in the run's folder, so the report names the bag by its relative path.
    try:
        analysis = run_executable('analyze', ['bag', '--out', '.', '--video', '--no-progress'],
                                  cwd=run_dir, timeout=ANALYSIS_TIMEOUT)
    except subprocess.TimeoutExpired:
        log.record('bag analysed', False, f'analyze did not finish in {ANALYSIS_TIMEOUT:.0f} s')
        return False
    print(analysis.stdout)
    written = (run_dir / 'report.json').is_file() and analysis.returncode == 0
    log.record('bag analysed', written,
               analysis.stderr.strip().splitlines()[-1] if analysis.returncode
               else f'report in {run_dir / "report.md"}')
    return written


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir = args.out.resolve()
    previous = previous_fingerprint(run_dir)
    clear(run_dir)
    claim = claim_domain(DEMO_DOMAINS, purpose='demo')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    scenario = SCENARIOS[args.scenario]()
    log = ScenarioLog()
    started = time.monotonic()
    print(f'ipc_lmi demo ({args.scenario}): ROS domain {claim.domain}, output in {run_dir}')
    config = default_config_dir()
    # Ctrl-C and SIGTERM raise KeyboardInterrupt here; the nodes run in sessions of their own
    # (no terminal signal reaches them), so the finally block below ends each one by PID.
    init_ros(signal_handler_options=SignalHandlerOptions.NO)
    install_shutdown_signals()
    processes: list[NodeProcess] = []
    driver: DemoDriver | None = None
    try:
        processes.extend(start_support(run_dir, config))
        driver = DemoDriver()
        run_scenario(driver, processes, run_dir, scenario, config, log, started)
    except KeyboardInterrupt:
        log.record('interrupted', False, 'stopped by a signal; ending every node')
    finally:
        stop_system(processes, log)
        if driver is not None:
            driver.destroy_node()
        rclpy.try_shutdown()
        claim.release()
    if any(label == 'interrupted' for label, _, _ in log.entries):
        print_log(log)
        return EXIT_INTERRUPTED
    if analyse(run_dir, log):
        judge_run(run_dir, scenario, previous, log)
    print_log(log)
    print(f'\nBag: {run_dir / "bag"}\nReport, plots and animation: {run_dir}'
          f'\nNode logs: {run_dir / "logs"}\nWall time: {time.monotonic() - started:.1f} s')
    print('DEMO OK' if log.all_ok else 'DEMO FAILED')
    return EXIT_DONE if log.all_ok else EXIT_FAILED


if __name__ == '__main__':
    sys.exit(main())
