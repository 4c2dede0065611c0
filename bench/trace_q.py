"""
Print the path of ``q`` from ``ros2 param set`` to the command: every project function it runs.

``python -m bench.trace_q [--out FILE]``

Starts ``gain_service`` and a lockstep ``controller`` in this process (a ROS domain of their own,
LOCALHOST discovery) and waits until the controller applied the start-up gain. Then, with a
profiler recording every call into the project's own files (``ipc_lmi``, ``ipc_control``,
``ipc_sim``; not rclpy, not this script): sets ``q`` through the gain service's SetParameters
service, as ``ros2 param set`` does; spins until the controller applied the new gain; sends one
``joint_states`` and spins until the command computed with the new gain comes back on
``motor_voltage`` (its ``~/command_info`` names the gain version). Prints the files in the order
the path first enters them, with the functions run in each, and saves the same as JSON
(default ``runs/trace_q.json``, ignored by git). No timer fires meanwhile (diagnostics and the
graph check are set far beyond the trace), so every recorded call is on the path. The plant's side
(``ipc_sim/plant/node.py`` ``_on_voltage``, then its inbox and core) is not in this process.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import os
from pathlib import Path
import sys
import tempfile
import threading
from types import FrameType
from typing import Any

from bench.common import BENCH_DOMAINS, save_json
from ipc_control.demo.processes import claim_domain
from ipc_control.nodes.controller import ControllerNode
from ipc_control.nodes.gain_service import GainServiceNode
from ipc_lmi.contract import (
    CART_JOINT, COMMAND_INFO_INDEX, COMMAND_INFO_RESOLVED, CONTROLLER_NODE, GAIN_SERVICE_NODE,
    JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, PENDULUM_JOINT, PLANT_NODE)
from ipc_lmi.errors import NodeTimeoutError
from ipc_lmi.exit_status import EXIT_DONE, run_command
from ipc_lmi.ros.runner import init_ros
from ipc_lmi.ros.wire import CONTROL_QOS, INFO_QOS
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
import yaml

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = tuple(str(ROOT / name) + os.sep for name in ('ipc_lmi', 'ipc_control', 'ipc_sim'))
NEW_Q = [150.0, 1.0, 2000.0, 1.0]  # the shipped design has q = [100, 1, 2000, 1]
TIMEOUT_S = 60.0
STATE_PERIOD_NS = 5_000_000  # the plant's 200 Hz grid, which the controller's stamps follow
QUIET_S = 60.0  # diagnostics and graph-check periods (s): far beyond the trace
VERSION = COMMAND_INFO_INDEX['gain_version']
GAIN_PHASE = 'q from the SetParameters call to the gain applied in the controller'
COMMAND_PHASE = 'the next state to the command computed with that gain'


@dataclass
class Trace:
    """Per phase: the project functions in the order first called, grouped by file."""

    phases: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    phase: str | None = None  # None: not recording

    def trace(self, frame: FrameType, event: str, arg: Any) -> None:
        """Note a call into a project file (a ``sys.settrace`` hook); trace no line."""
        path = frame.f_code.co_filename
        caller = frame.f_back.f_code.co_filename if frame.f_back is not None else ''
        # Calls from this script (its wait predicates) are not on the path.
        if self.phase is not None and path.startswith(PACKAGES) and caller != __file__:
            calls = self.phases.setdefault(self.phase, {})
            names = calls.setdefault(os.path.relpath(path, ROOT), [])
            if frame.f_code.co_qualname not in names:
                names.append(frame.f_code.co_qualname)
        return None


def _params_file(folder: Path) -> Path:
    """Both nodes' overrides: the controller in lockstep, no timer during the trace."""
    quiet = {'diagnostics_period': QUIET_S}
    data = {CONTROLLER_NODE: {'ros__parameters': {
                **quiet, 'lockstep': True, 'publish_command_info': True,
                'watchdog_timeout': QUIET_S}},
            GAIN_SERVICE_NODE: {'ros__parameters': quiet}}
    path = folder / 'trace_q.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _spin_until(executor: SingleThreadedExecutor, done: Any, what: str) -> None:
    for _ in range(int(TIMEOUT_S / 0.01)):
        if done():
            return
        executor.spin_once(timeout_sec=0.01)
    raise NodeTimeoutError(f'trace_q: timed out waiting for {what}')


def trace_q() -> Trace:
    """Run the trace (rclpy initialised by the caller) and return it."""
    trace = Trace()
    service, controller = GainServiceNode(), ControllerNode()
    # The probe stands in for the plant: the controller takes states only from the writer the
    # graph lists under state_source_node (default 'plant'), stamped on the plant's grid.
    probe = Node(PLANT_NODE)
    stamps = iter(range(1, 1_000_000))
    versions: list[int] = []
    commands: list[float] = []

    def on_info(msg: Float64MultiArray) -> None:
        versions.append(int(msg.data[VERSION]))

    def on_command(msg: Float64) -> None:
        commands.append(msg.data)
    probe.create_subscription(Float64MultiArray, COMMAND_INFO_RESOLVED, on_info, INFO_QOS)
    probe.create_subscription(Float64, MOTOR_VOLTAGE_TOPIC, on_command, CONTROL_QOS)
    states = probe.create_publisher(JointState, JOINT_STATES_TOPIC, CONTROL_QOS)
    executor = SingleThreadedExecutor()
    for node in (service, controller, probe):
        executor.add_node(node)

    def send_state() -> None:
        msg = JointState(name=[CART_JOINT, PENDULUM_JOINT], position=[0.0, 0.05],
                         velocity=[0.0, 0.0])
        msg.header.stamp.nanosec = next(stamps) * STATE_PERIOD_NS  # 5 ms grid, under 1 s
        states.publish(msg)
    try:
        _spin_until(executor, lambda: controller._core.holder.snapshot().version >= 1,
                    'the start-up gain')
        _spin_until(executor, lambda: states.get_subscription_count() > 0
                    and probe.count_publishers(MOTOR_VOLTAGE_TOPIC) > 0, 'discovery')
        send_state()
        _spin_until(executor, lambda: bool(versions), 'the first command')
        before = controller._core.holder.snapshot().version
        client = AsyncParameterClient(probe, GAIN_SERVICE_NODE)
        _spin_until(executor, lambda: client.services_are_ready(), 'the parameter services')
        sys.settrace(trace.trace)
        threading.settrace(trace.trace)
        trace.phase = GAIN_PHASE
        future = client.set_parameters([Parameter('q', value=NEW_Q)])
        _spin_until(executor, lambda: controller._core.holder.snapshot().version > before,
                    f'the new gain in the controller (set: {future.done() and future.result()})')
        count = len(versions)
        trace.phase = COMMAND_PHASE
        send_state()
        _spin_until(executor, lambda: len(versions) > count, 'the command with the new gain')
        trace.phase = None
        sys.settrace(None)
        result = future.result()
        if result is None or not result.results[0].successful or versions[-1] <= before:
            raise NodeTimeoutError(f'trace_q: the set or the command failed: {result}')
    finally:
        trace.phase = None
        sys.settrace(None)
        executor.shutdown()
        for node in (service, controller, probe):
            node.destroy_node()
    return trace


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='trace_q', description=__doc__.split('\n')[1])
    parser.add_argument('--out', type=Path, default=ROOT / 'runs' / 'trace_q.json')
    args = parser.parse_args(argv)

    def body() -> int:
        claim = claim_domain(BENCH_DOMAINS, purpose='trace_q')
        os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        try:
            with tempfile.TemporaryDirectory() as folder:
                init_ros(['--ros-args', '--params-file', str(_params_file(Path(folder))),
                          '--log-level', 'warn'])
                try:
                    trace = trace_q()
                finally:
                    rclpy.try_shutdown()
        finally:
            claim.release()
        report = {}
        for phase, calls in trace.phases.items():
            functions = sum(len(names) for names in calls.values())
            print(f'{phase}: {len(calls)} files, {functions} functions')
            for number, (path, names) in enumerate(calls.items(), 1):
                print(f'{number:3d}. {path}: {", ".join(names)}')
            report[phase] = {'files': len(calls), 'functions': functions,
                             'path': [{'file': path, 'functions': names}
                                      for path, names in calls.items()]}
        save_json(args.out, report)
        return EXIT_DONE
    return run_command('trace_q', body)


if __name__ == '__main__':
    sys.exit(main())
