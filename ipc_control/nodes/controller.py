"""
The ``controller`` node: ``u = K (x - x_ref)`` from ``joint_states`` to ``motor_voltage``.

The loop runs in one of three modes chosen at start-up: ``lockstep:=true`` answers each
``joint_states`` with exactly one command (the plant's deterministic mode); ``use_sim_time``
runs a ROS timer at ``rate_hz`` on ``/clock``; otherwise a loop thread sleeps to absolute
monotonic deadlines (a ROS timer jitters by milliseconds under load), taking the states that
came at each deadline itself (``controller_states.py``), while the executor in the main thread
takes the gain, services and parameters. Thin: every decision is
``loop/controller_core.py``, the parameters ``loop/controller_parameters.py``; this converts
messages and owns publishers, timers and graph queries. See ``docs/controller.md``.
"""
from __future__ import annotations

from pathlib import Path
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_control.design.gain_check import check_gain, gain_policy_from, GainCheck
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import linearise
from ipc_control.loop.control_law import GainHolder
from ipc_control.loop.controller_core import (
    ControllerCore, FAILSAFE_CHECKS_PER_TIMEOUT, format_gain, Outgoing)
from ipc_control.loop.controller_parameters import PARAMETER_TABLE
from ipc_control.loop.periodic import Between, PeriodicLoop
from ipc_control.loop.safety import (
    derive_state_bounds, JointStateParser, SafetyLimits, SafetyMonitor)
from ipc_control.loop.set_point import SampledModel
from ipc_control.loop.stats import DeadlineGrid, LoopStats
from ipc_control.nodes.controller_sources import ControllerSources
from ipc_control.nodes.controller_states import StateInput
from ipc_lmi.contract import (
    COMMAND_INFO_TOPIC, CONTROLLER_NODE, DIAG_COMMAND_READERS, DIAG_INFO_READERS,
    DIAGNOSTICS_TOPIC, GAIN_TOPIC, JOINT_STATES_TOPIC, LOCKSTEP_MODE, LOOP_THREAD_MODE,
    MOTOR_VOLTAGE_TOPIC, REARM_SERVICE, ROS_TIMER_MODE, STATUS_CONTROL_LOOP, status_name)
from ipc_lmi.errors import ConfigError, GainRejectedError
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.gid_subscription import GidSubscription, PUBLISHER_GID
from ipc_lmi.ros.parameter_services import declare_spec, ParameterServices
from ipc_lmi.ros.runner import run_node, signals_deferred, spin_node
from ipc_lmi.ros.wire import (
    COMMAND_QOS, DIAGNOSTIC_LEVELS, DIAGNOSTICS_QOS, gain_layout_problem, INFO_QOS, key_values,
    LATCHED_QOS)
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, Header
from std_srvs.srv import Trigger

NODE_NAME = CONTROLLER_NODE
GAIN_FILE_NAME = 'gain.yaml'
PHYSICAL_FILE_NAME = 'physical.yaml'
# A shorter GIL switch interval lets the loop thread take the interpreter from the executor
# thread within ~0.5 ms of its deadline instead of the default 5 ms.
GIL_SWITCH_INTERVAL_S = 0.0005
WATCHDOG_CHECKS_PER_TIMEOUT = 4


class ControllerNode(Node):
    """State feedback at a fixed rate with live gains, a live set-point and latched safety."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        for spec in PARAMETER_TABLE.values():
            declare_spec(self, spec)
        self._parameter_services = ParameterServices(self)
        value = self._value
        self._rate_hz = value('rate_hz')
        v_max = value('v_max')
        if not v_max > 0.0:
            raise ConfigError(f'v_max must be > 0 V, got {v_max}')
        # The latch limit is at least the 0 V one (a larger stale_timeout raises both).
        limits = SafetyLimits(value('theta_limit'), value('x_limit'), value('stale_timeout'),
                              max(value('stale_latch_timeout'), value('stale_timeout')))
        # The gain service checks every design with the same policy (ipc_control/design/
        # gain_check.py): a gain it publishes is not refused here for a margin.
        self._policy = gain_policy_from(value)
        physical_path = value('physical_params_file') or str(
            default_config_dir() / PHYSICAL_FILE_NAME)
        physical = load_physical_params(physical_path)
        self._a, self._b = linearise(physical)
        self._model = SampledModel(self._a, self._b, self._rate_hz)
        gain_path = Path(value('gain_file') or default_config_dir() / GAIN_FILE_NAME)
        gain_file = read_gain_file(gain_path)
        try:
            self._check_gain(gain_file.K)
        except GainRejectedError as err:
            raise ConfigError(f'gain file {gain_path}: {err}') from err
        holder = GainHolder(gain_file.K, source=f'file {gain_path}')
        self.get_logger().info(
            f'gain version 0 from {gain_path}: K={format_gain(holder.snapshot().gain)}; '
            f'model {physical_path}, loop {self._rate_hz:g} Hz, v_max {v_max:g} V')

        self._lockstep = value('lockstep')
        if self._lockstep:
            self._mode = LOCKSTEP_MODE
        elif value('use_sim_time'):
            self._mode = ROS_TIMER_MODE
        else:
            self._mode = LOOP_THREAD_MODE
        self._stats = LoopStats(1.0 / self._rate_hz, value('stats_window'))
        # Only a loop on the plant's own clock knows that an old state means the plant ran on.
        self._core = ControllerCore(
            holder=holder, monitor=SafetyMonitor(limits, latch_stale=self._mode == ROS_TIMER_MODE),
            parser=JointStateParser(derive_state_bounds(physical), 1.0 / self._rate_hz,
                                    value('watchdog_timeout')), check_gain=self._check_gain,
            mode=self._mode, x_ref=value('x_ref'), v_max=v_max,
            watchdog_timeout=value('watchdog_timeout'), gain_source=value('gain_source_node'),
            loop_now=self._loop_now, log=self.get_logger())
        # The start-up set-point is a step from rest at 0 (where the plant starts).
        if problem := self._core.x_ref_refusal(self._core.x_ref, self._model, x_from=0.0):
            raise ConfigError(problem)
        self._sources = ControllerSources(self, self._core, value('state_source_node'),
                                          value('gain_source_node'))
        self._grid: DeadlineGrid | None = None
        self._loop: PeriodicLoop | None = None
        self._create_interfaces(limits.stale_timeout)

    def _create_interfaces(self, stale_timeout: float) -> None:
        value = self._value
        self._command_pub = self.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, COMMAND_QOS)
        self._command_msg, self._info_msg = Float64(), Float64MultiArray()
        self._send_lock, self._info_pub = threading.Lock(), None
        if value('publish_command_info'):
            self._info_pub = self.create_publisher(Float64MultiArray, COMMAND_INFO_TOPIC, INFO_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        # Each message's writer GID is judged against the graph (docs/security.md).
        self._states = StateInput(self, self._core, self._sources, self._mode, self._answer)
        self._gain_sub = GidSubscription(self, Float64MultiArray, GAIN_TOPIC, self._on_gain,
                                         LATCHED_QOS)
        self.create_service(Trigger, REARM_SERVICE, self._on_rearm)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(value('watchdog_timeout') / WATCHDOG_CHECKS_PER_TIMEOUT,
                          self._on_watchdog, clock=steady)
        self.create_timer(value('diagnostics_period'), self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if self._mode == ROS_TIMER_MODE:  # the fail-safe polls the wall clock (/clock may stop)
            self.create_timer(stale_timeout / FAILSAFE_CHECKS_PER_TIMEOUT,
                              self._on_failsafe, clock=steady)
            self.create_timer(1.0 / self._rate_hz, self._on_timer)
        elif self._mode == LOOP_THREAD_MODE:
            # It wakes for the fail-safe 0 V only when due before its next deadline (docs).
            self._loop = PeriodicLoop(1.0 / self._rate_hz, self._loop_cycle, self._stats,
                                      realtime_priority=value('realtime_priority'),
                                      between=Between(self._core.failsafe_at, self._on_failsafe))
        self.get_logger().info(f'control loop mode: {self._mode}')

    # ---------------------------------------------------------------- parameters
    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for param in parameters:
            is_x_ref = param.name == 'x_ref'
            problem = self._core.x_ref_refusal(param.value, self._model) if is_x_ref else None
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _check_gain(self, gain: object) -> GainCheck:
        return check_gain(gain, self._a, self._b, self._rate_hz, self._policy)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        for param in parameters:
            if param.name == 'x_ref':
                self.get_logger().info(f'x_ref {self._core.x_ref} -> {param.value} m')
                self._core.x_ref = param.value  # one float: the loop reads it per cycle

    # ---------------------------------------------------------------- loop
    def start(self) -> None:
        """Start the loop thread (loop_thread mode); other modes run from the executor."""
        if self._loop is not None:
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
            # Only the loop thread is real-time: a busy executor or DDS thread at FIFO priority
            # could starve the rest of the machine.
            scheduling = self._loop.start()
            if 'refused' in scheduling:
                self.get_logger().warning(f'loop thread: {scheduling}')
            else:
                self.get_logger().info(f'loop thread: {scheduling}; other threads: normal')

    def stop(self) -> None:
        """Stop the loop thread and free the subscriptions before the node is destroyed."""
        if self._loop is not None:
            self._loop.stop()
        # The loop thread takes from the state subscription: freed only once it has ended (a
        # thread that did not end within the stop's timeout leaves it to the process's end).
        if self._loop is None or not self._loop.is_running():
            self._states.destroy()
        self._gain_sub.destroy()

    def _loop_now(self) -> float:
        if self._mode == ROS_TIMER_MODE:
            return self.get_clock().now().nanoseconds * 1e-9
        return time.monotonic()

    def _cycle(self, now: float) -> None:
        """One cycle (``now`` on the loop clock): the core decides, this publishes."""
        outgoing = self._core.cycle(now)
        if outgoing is not None:
            self._send(outgoing)

    def _send(self, out: Outgoing) -> None:
        """Publish one command and, with command_info on, its record: one per command."""
        # One message of each kind, refilled (publish serializes it at once); the lock keeps
        # two senders off them. A signal never falls between the two publishes.
        with self._send_lock, signals_deferred():
            self._command_msg.data = out.voltage
            self._command_pub.publish(self._command_msg)
            if self._info_pub is not None:
                self._info_msg.data = [float(out.version), out.voltage, self._core.x_ref,
                                       *out.state, out.stamp]
                self._info_pub.publish(self._info_msg)

    def _loop_cycle(self, now: float) -> None:
        """One cycle of the loop thread: take the states that came, then the cycle."""
        self._states.poll(now)
        self._cycle(now)

    def _on_timer(self) -> None:
        wall = time.monotonic()
        now = self._loop_now()
        if self._grid is None:
            self._grid = DeadlineGrid(1.0 / self._rate_hz, now)
        scheduled, skipped = self._grid.next_slot(now)
        self._cycle(now)
        self._stats.record(scheduled, now, time.monotonic() - wall, skipped)

    # ---------------------------------------------------------------- callbacks
    def _answer(self, wall: float) -> None:
        """Lockstep: the cycle for the state just taken (at ``wall``)."""
        self._cycle(wall)
        self._stats.record(None, wall, time.monotonic() - wall)

    def _on_gain(self, msg: Float64MultiArray, info: dict[str, Any]) -> None:
        self._core.offer_gain(msg.data, gain_layout_problem(msg),
                              lambda: self._sources.verdict(GAIN_TOPIC),
                              self._sources.gain_writer(info[PUBLISHER_GID]), time.monotonic())

    def _check_graph(self) -> None:
        """Name foreign publishers; re-read the latched gain once the foreign ones are gone."""
        self._sources.verdict(JOINT_STATES_TOPIC)
        gain = self._sources.verdict(GAIN_TOPIC)
        self._core.retry_deferred_gain(lambda: self._sources.verdict(GAIN_TOPIC),
                                       time.monotonic())
        if self._core.gain_refused_foreign and not gain.foreign and not gain.undecided:
            # A new subscription gets the bound service's latched gain again.
            self._core.gain_refused_foreign = False
            self._gain_sub.destroy()
            self._gain_sub = GidSubscription(self, Float64MultiArray, GAIN_TOPIC,
                                             self._on_gain, LATCHED_QOS)

    def _on_failsafe(self, wall: float | None = None) -> None:
        """Send 0 V once when states stop on the wall clock, between (or without) cycles."""
        if wall is not None:   # the loop thread's: a state that came is taken first
            self._states.poll(wall)
        if self._core.failsafe_due(time.monotonic() if wall is None else wall):
            self._send(self._core.zero_between_cycles())

    def _on_watchdog(self) -> None:
        self._check_graph()
        if self._core.trip_on_silence(time.monotonic()) and self._mode == ROS_TIMER_MODE:
            # Without states the sim-time timer no longer runs. In lockstep nothing is sent: an
            # unsolicited command would be taken as the answer to the plant's next state; that
            # state is answered with 0 V because the fault is latched.
            self._send(self._core.zero_between_cycles())

    def _on_rearm(self, request: Trigger.Request, response: Trigger.Response) -> (
            Trigger.Response):
        response.success, response.message = self._core.rearm(time.monotonic())
        return response

    def _publish_diagnostics(self) -> None:
        info = self._info_pub.get_subscription_count() if self._info_pub is not None else 0
        readers = {DIAG_COMMAND_READERS: self._command_pub.get_subscription_count(),
                   DIAG_INFO_READERS: info}
        level, message, values = self._core.report(
            self._stats.summary(), self._rate_hz,
            self._loop is None or self._loop.is_running(), readers)
        name = status_name(self.get_fully_qualified_name(), STATUS_CONTROL_LOOP)
        status = DiagnosticStatus(level=DIAGNOSTIC_LEVELS[level], name=name, message=message,
                                  hardware_id='ipc_lmi', values=key_values(values))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def main(args: list[str] | None = None) -> int:
    """Run the controller until SIGINT/SIGTERM; exit 1 (commanding nothing) on a bad start-up."""
    return run_node(NODE_NAME, args, ControllerNode,
                    run=lambda node: spin_node(node, start=node.start), close=ControllerNode.stop,
                    consequence='not commanding anything')
