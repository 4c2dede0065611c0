"""
The headless demo (``make demo``): the whole system as separate processes, scripted, then analysed.

Starts ``record``, ``plant``, ``gain_service`` and ``controller`` exactly as a user would with
``ros2 run`` (the shipped parameter files, its own ROS domain, LOCALHOST discovery), with the
plant in lockstep so the run is the same however loaded the machine is. It plays the scenario of
``ipc_control.demo.scenario`` (tilt recovery, set-point step, live retune, a refused bad set,
a push),
stops every process with SIGINT, analyses the bag and prints the specification table.
Exit status 0 only if every step behaved as expected.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import sys
import time
from typing import Sequence

from geometry_msgs.msg import Wrench
from ipc_control.demo.processes import claim_domain, NodeProcess, run_executable
from ipc_control.demo.scenario import (
    Action, default_scenario, judge_balance, judge_throughout, Scenario, ScenarioLog)
from ipc_lmi.contract import (
    CART_JOINT, COMMAND_INFO_RESOLVED, CONTROLLER_NODE, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC,
    GAIN_SERVICE_NODE, GAIN_TOPIC, JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, PENDULUM_JOINT)
from ipc_lmi.physical import default_config_dir
from ipc_lmi.ros_common import install_shutdown_signals, LATCHED_QOS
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
STATE_QOS = 100
START_TIMEOUT = 60.0      # s wall: nodes up, first state and gain
RUN_TIMEOUT = 90.0        # s wall: the scripted run itself
PARAM_TIMEOUT = 20.0      # s wall: one SetParameters call
STOP_TIMEOUT = 15.0       # s wall: a node ending after SIGINT
DISCOVERY_SETTLE = 1.0    # s wall: let DDS match every publisher with the recorder
# What `analyze` writes beside the bag folder (the run's report, committed for docs/demo).
ANALYSIS_FILES = ('report.json', 'report.md', 'response.png', 'timing.png')
HELD_PERIOD = 0.005       # s: the held state before the first move is one control period earlier
STATE_LISTENERS = 3       # joint_states subscribers the plant waits for: controller, record, demo
PROGRESS_INTERVAL = 0.5   # s wall between progress bar updates
# The contract's default topics, plus the set-point of every command (accurate cart-step
# segments) and the pushes (disturbance segments).
RECORDED_TOPICS = (JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, GAIN_TOPIC, DIAGNOSTICS_TOPIC,
                   COMMAND_INFO_RESOLVED, DISTURBANCE_TOPIC)


class DemoDriver(Node):
    """Watches the run and carries out the scenario's actions over ROS."""

    def __init__(self, initial_state: Sequence[float]) -> None:
        super().__init__('ipc_lmi_demo')
        self.initial_state = list(initial_state)
        # Sim time runs while the plant holds the robot before the first command; the
        # scenario's clock starts when the robot first moves (control start).
        self.control_start: float | None = None
        self.times: list[float] = []
        self.states: list[list[float]] = []
        self.gains: list[tuple[float, list[float]]] = []
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, STATE_QOS)
        self.create_subscription(Float64MultiArray, GAIN_TOPIC, self._on_gain, LATCHED_QOS)
        self.push_pub = self.create_publisher(Wrench, DISTURBANCE_TOPIC, 10)
        self.params = {name: AsyncParameterClient(self, name)
                       for name in (CONTROLLER_NODE, GAIN_SERVICE_NODE)}

    def _on_state(self, msg: JointState) -> None:
        pos = dict(zip(msg.name, msg.position))
        vel = dict(zip(msg.name, msg.velocity))
        try:
            state = [pos[CART_JOINT], vel[CART_JOINT], pos[PENDULUM_JOINT], vel[PENDULUM_JOINT]]
        except KeyError:
            return
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if self.control_start is None:
            if state == self.initial_state:
                return  # still held: not part of the scenario yet
            self.control_start = stamp - HELD_PERIOD
        self.times.append(stamp - self.control_start)
        self.states.append(state)

    def _on_gain(self, msg: Float64MultiArray) -> None:
        self.gains.append((self.sim_time(), list(msg.data)))

    def sim_time(self) -> float:
        return self.times[-1] if self.times else 0.0

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.01)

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
    # The recorder stamps receipt on the wall clock: on sim time it would lag behind /clock
    # when the machine is busy, and the analysis places events by receive time.
    record = NodeProcess('record', ['--output', str(run_dir / 'bag'), *RECORDED_TOPICS], logs)
    gain = NodeProcess('gain_service', ['--ros-args', '--params-file',
                                        str(config / 'gain_service.yaml')], logs)
    controller = NodeProcess('controller', [
        '--ros-args', '--params-file', str(config / 'controller.yaml'),
        '-p', 'lockstep:=true', '-p', 'use_sim_time:=true',
        '-p', 'publish_command_info:=true'], logs)
    return [controller, gain, record]


def start_plant(run_dir: Path, scenario: Scenario, config: Path) -> NodeProcess:
    """Start the lockstep plant last; it holds until controller, recorder and demo listen."""
    state = '[' + ', '.join(repr(float(v)) for v in scenario.initial_state) + ']'
    return NodeProcess('plant', [
        '--ros-args', '--params-file', str(config / 'plant.yaml'), '-p', 'lockstep:=true',
        '-p', f'initial_state:={state}', '-p', f'hold_until_subscribers:={STATE_LISTENERS}'],
        run_dir / 'logs')


def bring_up(driver: DemoDriver, processes: list[NodeProcess], run_dir: Path,
             scenario: Scenario, config: Path) -> str | None:
    """Start the system in order; return what did not come up, or None."""
    end = time.monotonic() + START_TIMEOUT
    recorder = processes[-1]
    while time.monotonic() < end and not driver.gains:
        rclpy.spin_once(driver, timeout_sec=0.05)
    if not driver.gains:
        return 'no gain from gain_service'
    if not recorder.wait_for_output('record: recording', max(end - time.monotonic(), 0.0)):
        return 'the recorder did not start'
    if not driver.params[GAIN_SERVICE_NODE].wait_for_services(
            timeout_sec=max(end - time.monotonic(), 0.0)):
        return 'no parameter services on gain_service'
    # Let DDS match the controller's publishers with the recorder before the first command.
    driver.spin_for(DISCOVERY_SETTLE)
    processes.insert(2, start_plant(run_dir, scenario, config))
    while time.monotonic() < end and not driver.times:
        rclpy.spin_once(driver, timeout_sec=0.05)
    return None if driver.times else 'no joint_states'


def run_action(driver: DemoDriver, action: Action, log: ScenarioLog) -> None:
    """Carry out one scripted action and record whether it behaved as expected."""
    if action.kind == 'set_x_ref':
        ok, reason = driver.set_params(CONTROLLER_NODE, {'x_ref': float(action.value)})
        log.record(action.label, ok, reason or 'accepted')
    elif action.kind == 'retune':
        before = driver.gains[-1][1] if driver.gains else None
        ok, reason = driver.set_params(GAIN_SERVICE_NODE, action.value)
        deadline = time.monotonic() + PARAM_TIMEOUT
        while ok and time.monotonic() < deadline and driver.gains[-1][1] == before:
            rclpy.spin_once(driver, timeout_sec=0.01)
        changed = bool(driver.gains) and driver.gains[-1][1] != before
        detail = (f'new K = {np.round(driver.gains[-1][1], 3).tolist()}' if changed
                  else f'no new gain ({reason})')
        log.record(action.label, ok and changed, detail)
    elif action.kind == 'bad_retune':
        before = driver.gains[-1][1] if driver.gains else None
        ok, reason = driver.set_params(GAIN_SERVICE_NODE, action.value)
        unchanged = bool(driver.gains) and driver.gains[-1][1] == before
        log.record(action.label, (not ok) and bool(reason) and unchanged,
                   f'refused: {reason}' if not ok else 'ACCEPTED (should have been refused)')
    elif action.kind == 'push':
        driver.push(float(action.value))
        log.record(action.label, True, f'published at t = {driver.sim_time():.2f} s')


def play(driver: DemoDriver, scenario: Scenario, log: ScenarioLog) -> bool:
    """Run the timeline against sim time; False if the run stalled."""
    pending = sorted(scenario.actions, key=lambda a: a.time)
    checks = sorted(scenario.checks, key=lambda c: c.time)
    deadline = time.monotonic() + RUN_TIMEOUT
    with tqdm(total=scenario.duration, unit='sim s', desc='demo', leave=True,
              mininterval=PROGRESS_INTERVAL,
              bar_format='{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}]') as bar:
        while driver.sim_time() < scenario.duration:
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(driver, timeout_sec=0.01)
            now = driver.sim_time()
            bar.update(min(now, scenario.duration) - bar.n)
            while pending and pending[0].time <= now:
                run_action(driver, pending.pop(0), log)
            while checks and checks[0].time <= now:
                check = checks.pop(0)
                ok, detail = judge_balance(check, np.array(driver.states[-1]))
                log.record(f'{check.label} (t = {check.time:.1f} s)', ok, detail)
    return True


def run_scenario(driver: DemoDriver, processes: list[NodeProcess], run_dir: Path,
                 scenario: Scenario, config: Path, log: ScenarioLog, started: float) -> None:
    """Bring the system up, play the scenario and judge the run as a whole."""
    missing = bring_up(driver, processes, run_dir, scenario, config)
    if missing is not None:
        log.record('system up', False, f'{missing} within {START_TIMEOUT:.0f} s; '
                   f'see {run_dir / "logs"}')
        return
    log.record('system up', True, f'in {time.monotonic() - started:.1f} s')
    finished = play(driver, scenario, log)
    log.record('scenario finished', finished, f'{driver.sim_time():.1f} s of sim time')
    ok, detail = judge_throughout(np.array(driver.states)[:, 2], scenario.fall_limit)
    log.record('balanced throughout', ok, detail)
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


def print_log(log: ScenarioLog) -> None:
    width = max(len(label) for label, _, _ in log.entries)
    print('\nScenario')
    for label, ok, detail in log.entries:
        print(f'  [{"ok" if ok else "FAIL"}] {label:<{width}}  {detail}')


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--out', type=Path, default=Path('docs/demo'),
                        help='folder for the bag, the logs and the analysis (default docs/demo)')
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    run_dir = args.out.resolve()
    # A new run replaces the previous one: the recorder refuses to write into an old bag.
    for previous in ('bag', 'logs'):
        shutil.rmtree(run_dir / previous, ignore_errors=True)
    for previous in ANALYSIS_FILES:
        (run_dir / previous).unlink(missing_ok=True)
    claim = claim_domain(DEMO_DOMAINS, purpose='demo')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    scenario = default_scenario()
    log = ScenarioLog()
    started = time.monotonic()
    print(f'ipc_lmi demo: ROS domain {claim.domain}, output in {run_dir}')
    config = default_config_dir()
    # Ctrl-C and SIGTERM raise KeyboardInterrupt here; the nodes run in sessions of their own
    # (no terminal signal reaches them), so the finally block below ends each one by PID.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    install_shutdown_signals()
    processes: list[NodeProcess] = []
    driver: DemoDriver | None = None
    try:
        processes.extend(start_support(run_dir, config))
        driver = DemoDriver(scenario.initial_state)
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
        return 130
    analysis = run_executable('analyze', [str(run_dir / 'bag'), '--out', str(run_dir)])
    print(analysis.stdout)
    log.record('bag analysed', analysis.returncode == 0,
               analysis.stderr.strip().splitlines()[-1] if analysis.returncode
               else f'report in {run_dir / "report.md"}')
    print_log(log)
    print(f'\nBag: {run_dir / "bag"}\nReport and plots: {run_dir}'
          f'\nNode logs: {run_dir / "logs"}\nWall time: {time.monotonic() - started:.1f} s')
    print('DEMO OK' if log.all_ok else 'DEMO FAILED')
    return 0 if log.all_ok else 1


if __name__ == '__main__':
    sys.exit(main())
