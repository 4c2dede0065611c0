"""
The ``plant`` node: the pybullet robot on ROS, driving simulation time.

Publishes ``joint_states`` (stamped with sim time) and ``/clock`` every publish period and
``/diagnostics`` about once a wall second; takes ``motor_voltage`` (zero-order hold),
``disturbance`` (``force.x`` N at the rod's centre of mass) and the ``reset`` service.

Threads: an executor thread runs every ROS callback; callbacks only put what they received in
an ``Inbox``. The main thread runs the simulation loop (``PlantCore``), takes the inbox at each
period boundary and publishes. Per period:

1. publish the state at sim time t_k (``joint_states``, then ``/clock``);
2. wait: real time -> until t_(k+1) is due on the monotonic clock; as fast as possible -> not
   at all; lockstep -> until a ``motor_voltage`` received after step 1 (or ``lockstep_timeout``
   wall seconds: the last command is kept and a miss counted);
3. apply what came (commands, disturbances, resets, parameter changes);
4. advance one publish period of physics with the command now held.

See docs/plant.md for the modes, the parameters and the diagnostics.
"""
from __future__ import annotations

from dataclasses import replace
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Wrench
from ipc_lmi.contract import (
    CLOCK_TOPIC, DIAG_PAUSED, DIAG_STATE_READERS, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC,
    JOINT_NAMES, JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, PLANT_NODE, RESET_SERVICE)
from ipc_lmi.errors import ConfigError
from ipc_lmi.parameters import (
    BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, parameter_table, ParameterSpec, STRING)
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.parameter_services import ParameterServices
from ipc_lmi.ros.runner import run_node
from ipc_lmi.ros.wire import (
    DIAGNOSTIC_LEVELS, DIAGNOSTICS_QOS, PLANT_CLOCK_QOS, PLANT_INPUT_QOS, PLANT_STATE_QOS)
from ipc_sim.plant.core import check_settings, PlantCore, PlantSettings
from ipc_sim.plant.health import mode_name, plant_health
from ipc_sim.plant.inbox import Inbox, Item, Kind
from ipc_sim.plant.pacing import Pacer, RateWindow
from ipc_sim.robot import MAX_PHYSICS_RATE_HZ, MIN_PHYSICS_RATE_HZ, Robot
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult)
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

NODE_NAME = PLANT_NODE

DIAGNOSTICS_PERIOD = 1.0    # wall s between /diagnostics reports
WAIT_SLICE = 0.1            # wall s: longest uninterrupted wait, so SIGINT and reports go on
SHUTDOWN_TIMEOUT = 2.0     # wall s to wait for the callback thread at exit
MAX_REAL_TIME_FACTOR = 1000.0
HOLD_PACE = 1.0             # real-time factor of a hold when the plant runs unpaced
MAX_HOLD_SUBSCRIBERS = 100
HOLD_READER_POLL = 0.02     # wall s between checks for new subscribers in a lockstep hold
PAUSE_REPORT_PERIOD = 0.05  # wall s between /diagnostics reports while paused (pause_at)
# A waiting ROS callback gets the interpreter after at most this long (s) while the
# simulation loop computes (CPython's default switch interval is 5 ms).
SWITCH_INTERVAL = 0.0005
# Slack (s) when comparing pause_at with the plant time (stamps are whole nanoseconds).
TIME_SLACK = 1e-9
HARDWARE_ID = 'ipc_robot (pybullet)'

# Parameters handed to PlantCore (PlantSettings fields); the rest belong to the node.
CORE_PARAMETERS = ('publish_rate_hz', 'supply_voltage', 'command_timeout',
                   'disturbance_duration', 'initial_state', 'wait_for_command')


def _range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


def _descriptor(kind: int, description: str, low: float | None = None,
                high: float | None = None, read_only: bool = False,
                integer_range: tuple[int, int] | None = None) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(type=kind, description=description, read_only=read_only)
    if low is not None and high is not None:
        descriptor.floating_point_range = _range(low, high)
    if integer_range is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=integer_range[0], to_value=integer_range[1], step=1)]
    return descriptor


_DOUBLE = ParameterType.PARAMETER_DOUBLE
_BOOL = ParameterType.PARAMETER_BOOL
# How to write a value of each type on the command line (for start-up type errors).
TYPE_HINTS = {
    ParameterType.PARAMETER_INTEGER: 'write an integer, e.g. 3',
    _DOUBLE: 'write doubles with a decimal point, e.g. 1.0',
    ParameterType.PARAMETER_DOUBLE_ARRAY:
        'write a list of doubles with decimal points, e.g. [0.0, 0.0, 0.1, 0.0]',
    _BOOL: 'write true or false',
    ParameterType.PARAMETER_STRING: 'write a string; quote one that looks like a number',
}
# Every parameter of the node, declared from here (docs/plant.md's table and config/plant.yaml
# are checked against it by test/test_params_files.py).
PARAMETER_TABLE = parameter_table((
    ParameterSpec(
        'initial_state', [0.0, 0.0, 0.0, 0.0], DOUBLE_ARRAY, 'm, m/s, rad, rad/s',
        '[x, xdot, theta, thetadot] (m, m/s, rad, rad/s) at start and after reset; '
        'theta > 0 tilts the top toward +x. Live: used at the next reset (at once while '
        'holding).'),
    ParameterSpec(
        'real_time_factor', 1.0, DOUBLE, '',
        'sim seconds per wall second: 1.0 = wall clock, larger = faster, '
        f'0 or negative = as fast as possible; from -{MAX_REAL_TIME_FACTOR:g} to '
        f'{MAX_REAL_TIME_FACTOR:g}. Ignored in lockstep. Live.',
        bounds=(-MAX_REAL_TIME_FACTOR, MAX_REAL_TIME_FACTOR)),
    ParameterSpec(
        'wait_for_command', True, BOOL, '',
        'hold the robot at initial_state (still publishing, sim time running) until '
        'the first motor_voltage, and again after reset. Live: false ends a hold.'),
    ParameterSpec(
        'hold_until_subscribers', 0, INTEGER, '',
        'with wait_for_command: keep holding, ignoring '
        'commands, until joint_states has at least this many subscribers (e.g. controller + '
        'recorder), so a recording misses nothing of the run. 0 = no such wait.',
        read_only=True, bounds=(0, MAX_HOLD_SUBSCRIBERS)),
    ParameterSpec(
        'lockstep', False, BOOL, '',
        'deterministic mode: after each published state wait for a motor_voltage '
        'received after it before advancing one publish period. Live.'),
    ParameterSpec(
        'pause_at', -1.0, DOUBLE, 'plant s',
        'lockstep only: plant time (s) at which the plant stops, before publishing the '
        'state of that time, until pause_at is set later than it (or negative); meanwhile it '
        'takes parameters, pushes and resets and reports the pause on /diagnostics every '
        f'{PAUSE_REPORT_PERIOD:g} s. Lets a script act at an exact plant time (the demo). '
        'Negative = never. Live.', bounds=(-1.0, 1.0e9)),
    ParameterSpec(
        'lockstep_timeout', 1.0, DOUBLE, 'wall s',
        'wall seconds lockstep waits for a command; then it keeps the last '
        'command, counts a miss and advances. Live.', bounds=(0.001, 60.0)),
    ParameterSpec(
        'publish_rate_hz', 200.0, DOUBLE, 'Hz',
        'joint_states and /clock per sim second (Hz); must divide physics_rate_hz '
        'into a whole number of steps. Live.', bounds=(1.0, 10000.0)),
    ParameterSpec(
        'physics_rate_hz', 1000.0, DOUBLE, 'Hz',
        'physics steps per sim second (Hz).', read_only=True,
        bounds=(MIN_PHYSICS_RATE_HZ, MAX_PHYSICS_RATE_HZ)),
    ParameterSpec(
        'supply_voltage', 12.0, DOUBLE, 'V',
        'supply limit (V): commands beyond +-supply_voltage are clipped and '
        'counted. Live.', bounds=(0.1, 100.0)),
    # Safety: the plant's own 0 V after a silent controller (docs/plant.md, reliability.md).
    ParameterSpec(
        'command_timeout', 0.05, DOUBLE, 'sim s',
        'sim seconds without a good motor_voltage after which 0 V is applied '
        '(counted) until commands return. Live.', bounds=(0.001, 10.0)),
    ParameterSpec(
        'disturbance_duration', 0.1, DOUBLE, 'sim s',
        'sim seconds a disturbance force (topic disturbance, force.x N at the '
        "rod's centre of mass) acts. Live.", bounds=(0.001, 10.0)),
    ParameterSpec(
        'travel_limit', DEFAULT_TRAVEL_LIMIT, DOUBLE, 'm',
        'cart stops at +-travel_limit (m); reaching one is reported on '
        '/diagnostics.', read_only=True, bounds=(0.1, 100.0)),
    ParameterSpec(
        'physical_params_file', '', STRING, '',
        'YAML file of the physical parameters (masses, rod '
        'half-length, motor alpha/beta, gravity); empty = share/ipc_lmi/config/'
        'physical.yaml. The URDF is built from it.', read_only=True),
    ParameterSpec(
        'publish_clock', True, BOOL, '',
        'publish the sim time on /clock (for nodes with use_sim_time:=true). One '
        'plant per ROS domain should: set false on the others (e.g. a second robot in its own '
        'namespace), so /clock has one publisher.', read_only=True),
    ParameterSpec(
        'gui', False, BOOL, '', 'open the pybullet GUI (needs a display).', read_only=True),
))
_ROS_TYPES = {BOOL: _BOOL, INTEGER: ParameterType.PARAMETER_INTEGER, DOUBLE: _DOUBLE,
              STRING: ParameterType.PARAMETER_STRING,
              DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY}


def _spec_descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the ROS descriptor of a table entry (its type set, for the start-up hints)."""
    low = high = integer_range = None
    if spec.bounds is not None and spec.kind == DOUBLE:
        low, high = (float(bound) for bound in spec.bounds)
    elif spec.bounds is not None:
        integer_range = (int(spec.bounds[0]), int(spec.bounds[1]))
    return _descriptor(_ROS_TYPES[spec.kind], spec.description, low, high, spec.read_only,
                       integer_range)


# Name -> (default, descriptor), what the node declares: derived from the table.
PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    name: (spec.default, _spec_descriptor(spec)) for name, spec in PARAMETER_TABLE.items()}


class PlantNode(Node):
    """The simulated robot as a ROS node; ``run`` is its simulation loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        for name, (default, descriptor) in PARAMETERS.items():
            self._declare(name, default, descriptor)
        self._parameter_services = ParameterServices(self)
        value = self._value
        path = value('physical_params_file') or str(default_config_dir() / 'physical.yaml')
        self._params_path = Path(path)
        params = load_physical_params(self._params_path)
        settings = PlantSettings(**{name: self._setting(name, value(name))
                                    for name in CORE_PARAMETERS})
        # Check everything that can be wrong before pybullet starts.
        check_settings(settings, value('physics_rate_hz'), value('travel_limit'))
        self._robot = Robot(params, value('physics_rate_hz'), value('gui'),
                            value('travel_limit'))
        self._core = PlantCore(self._robot, settings)
        self._real_time_factor = value('real_time_factor')
        self._lockstep = value('lockstep')
        self._lockstep_timeout = value('lockstep_timeout')
        self._pause_at = value('pause_at')
        self._hold_until_subscribers = value('hold_until_subscribers')
        self._ignored_in_hold = 0
        self._inbox = Inbox()
        self._resets = 0
        self._pacer = Pacer()
        self._paced_at: float | None = None  # factor the pacer runs at; None = unpaced
        self._answered_last = False  # the last paced state got its command in time
        self._rates = RateWindow()
        self._reported: dict[str, int] = {}
        self._state_msg = JointState()
        self._state_msg.name = list(JOINT_NAMES)
        self._clock_msg = Clock()
        # No QoS event handlers on the publishers (a mismatched reader is warned on its own
        # side): each handler is one more entity in every executor wait, which costs the
        # lockstep round trip about 20 us apiece.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self._state_pub = self.create_publisher(
            JointState, JOINT_STATES_TOPIC, PLANT_STATE_QOS, event_callbacks=quiet)
        self._clock_pub = None
        if value('publish_clock'):
            self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, PLANT_CLOCK_QOS,
                                                    event_callbacks=quiet)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                      DIAGNOSTICS_QOS, event_callbacks=quiet)
        self._command_sub = self.create_subscription(Float64, MOTOR_VOLTAGE_TOPIC,
                                                     self._on_voltage, PLANT_INPUT_QOS)
        self.create_subscription(Wrench, DISTURBANCE_TOPIC, self._on_disturbance,
                                 PLANT_INPUT_QOS)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._queue_parameters)
        self.get_logger().info(
            f'plant ready: physics {self._robot.physics_rate_hz:g} Hz, publish '
            f'{settings.publish_rate_hz:g} Hz, {mode_name(self._lockstep, self._real_time_factor)}'
            f', params {self._params_path}; '
            + ('holding until the first motor_voltage' if self._core.holding else 'running'))

    # -- parameters -------------------------------------------------------------------------
    def _declare(self, name: str, default: Any, descriptor: ParameterDescriptor) -> None:
        """Declare one parameter; a start-up value of the wrong type is a ConfigError."""
        hint = TYPE_HINTS[descriptor.type]
        try:
            parameter = self.declare_parameter(name, default, descriptor)
        except InvalidParameterTypeException as err:
            raise ConfigError(f'{err} ({hint})') from err
        # An untyped override (e.g. an empty list) declares the parameter without a value.
        if parameter.type_ is Parameter.Type.NOT_SET:
            raise ConfigError(f'{name} was given no value (an empty list has no type); {hint}')

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    @staticmethod
    def _setting(name: str, value: Any) -> Any:
        return tuple(float(v) for v in value) if name == 'initial_state' else value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check a set of changes as a whole against the current settings (executor thread)."""
        try:
            changes = {p.name: self._setting(p.name, p.value) for p in parameters}
            for name, value in changes.items():
                if isinstance(value, float) and not math.isfinite(value):
                    raise ConfigError(f'{name} must be finite, got {value!r}')
            core = {k: v for k, v in changes.items() if k in CORE_PARAMETERS}
            check_settings(replace(self._core.settings, **core), self._robot.physics_rate_hz,
                           self._robot.travel_limit)
        except (ConfigError, TypeError, ValueError) as err:
            return SetParametersResult(successful=False,
                                       reason=f'{err}; kept the previous value(s)')
        return SetParametersResult(successful=True)

    def _queue_parameters(self, parameters: list[Parameter]) -> None:
        self._inbox.put(Kind.PARAMETERS,
                        {p.name: self._setting(p.name, p.value) for p in parameters})

    def _apply_parameters(self, changes: dict[str, Any]) -> None:
        core = {k: v for k, v in changes.items() if k in CORE_PARAMETERS}
        if core:
            self._core.update(**core)
        self._real_time_factor = changes.get('real_time_factor', self._real_time_factor)
        self._lockstep = changes.get('lockstep', self._lockstep)
        self._lockstep_timeout = changes.get('lockstep_timeout', self._lockstep_timeout)
        self._pause_at = changes.get('pause_at', self._pause_at)
        self.get_logger().info('parameters now: ' + ', '.join(
            f'{k}={list(v) if isinstance(v, tuple) else v}' for k, v in changes.items()))

    # -- callbacks (executor thread): hand over only -----------------------------------------
    def _on_voltage(self, msg: Float64) -> None:
        self._inbox.put(Kind.COMMAND, msg.data)

    def _on_disturbance(self, msg: Wrench) -> None:
        self._inbox.put(Kind.DISTURBANCE, msg.force.x)

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        # Answered at once: this thread must not wait for the loop, which in lockstep waits
        # for a command that only this thread can hand over.
        self._inbox.put(Kind.RESET, None)
        then = ('holding until the next motor_voltage' if self._core.settings.wait_for_command
                else 'running on')
        response.success = True
        response.message = (
            f'reset queued: back to initial_state {list(self._core.settings.initial_state)} at '
            f'the next period boundary (in lockstep after the answer to the state already out);'
            f' then {then}')
        return response

    # -- simulation loop (main thread) ------------------------------------------------------
    def run(self) -> None:
        """Run the simulation loop until the context shuts down."""
        try:
            self._loop()
        except RuntimeError:
            # SIGINT shuts the context down at any moment, also between the loop's check and
            # a publish or a reader count (rclpy then raises its RCLError, a RuntimeError):
            # that is the normal end (seen right after a SIGCONT, whose backlog of work the
            # signal interrupts).
            if self.context.ok():
                raise

    def _loop(self) -> None:
        self._rates.restart(self._core.sim_time)
        while self.context.ok():
            mark = self._inbox.commands_received
            holding_in_lockstep = self._lockstep and self._core.holding
            readers = self._state_pub.get_subscription_count() if holding_in_lockstep else 0
            writers = self._command_sub.get_publisher_count() if holding_in_lockstep else 0
            if self._lockstep and self._pause_due():
                self._wait_paused()
                continue  # the pause may have changed the mode, the state or the hold
            self._publish_state()
            if self._lockstep:
                self._paced_at = None
                self._wait_lockstep(mark, readers, writers)
            else:
                self._wait_paced(mark)
            self._take_inbox()
            self._do_resets()
            self._core.advance()
            if self._rates.elapsed() >= DIAGNOSTICS_PERIOD:
                self._publish_diagnostics()

    def _wait_paced(self, mark: int) -> None:
        """
        Wait until the next period is due; late, give the controller one period to answer.

        The pacer slips rather than build a backlog; and a state that is still unanswered at
        its deadline (the machine is busy) waits up to one more period for its answer while
        the controller has been answering, so the plant never integrates a period on a
        command older than the last state. Sim time then runs slower than wall time: the
        achieved real-time factor on /diagnostics says by how much.
        """
        factor = self._real_time_factor
        if factor <= 0.0:
            if not self._core.holding:
                self._paced_at = None
                return
            factor = HOLD_PACE
        core = self._core
        if self._paced_at != factor:
            self._pacer.start(factor, core.sim_time)
            self._paced_at = factor
        next_time = core.sim_time + core.period
        if self._pacer.check(next_time, core.period):
            core.record_deadline_miss()
        answer_due = not core.holding and self._answered_last
        while self.context.ok():
            remaining = self._pacer.deadline(next_time) - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(remaining, WAIT_SLICE))
        grace_end = time.monotonic() + core.period / factor
        while answer_due and self.context.ok() and self._inbox.commands_received <= mark:
            remaining = grace_end - time.monotonic()
            if remaining <= 0.0:
                break
            if self._inbox.wait(min(remaining, WAIT_SLICE)):
                self._take_inbox()
        self._answered_last = self._inbox.commands_received > mark

    def _wait_lockstep(self, mark: int, readers: int, writers: int) -> None:
        """
        Wait for the answer to the state just published (a command counted after ``mark``).

        Also while holding, so that at most one state ever waits for its answer (a second
        answer in flight would be taken for the answer to the next state, and every later
        command would lag one period): the held state goes out again only after
        ``lockstep_timeout`` or when a new ``joint_states`` subscriber (``readers`` was the
        count at the publish) has appeared, which never saw it, or a new ``motor_voltage``
        publisher (``writers``): an answer it sent before it matched this plant was lost (a
        volatile topic delivers nothing sent before the match), so the state is asked again
        rather than after ``lockstep_timeout``, by when the controller's watchdog (1 s) has
        latched. Resets wait for the answer too.
        """
        start = time.monotonic()
        while self.context.ok() and self._lockstep:
            if self._inbox.commands_received > mark:
                return
            # Read each time round: a new lockstep_timeout applies to this wait already.
            remaining = start + self._lockstep_timeout - time.monotonic()
            if remaining <= 0.0:
                if not self._core.holding:
                    self._core.record_lockstep_miss()
                return
            slice_ = WAIT_SLICE
            if self._core.holding:
                if (self._state_pub.get_subscription_count() > readers
                        or self._command_sub.get_publisher_count() > writers):
                    return
                slice_ = HOLD_READER_POLL
            if self._inbox.wait(min(remaining, slice_)):
                self._take_inbox()
            if self._rates.elapsed() >= DIAGNOSTICS_PERIOD:
                self._publish_diagnostics()

    def _pause_due(self) -> bool:
        return 0.0 <= self._pause_at <= self._core.sim_time + TIME_SLACK

    def _wait_paused(self) -> None:
        """
        Stop before publishing the state at ``pause_at`` until pause_at moves past it.

        Nothing is published but /diagnostics, with ``paused`` true and the counters, at once
        and every PAUSE_REPORT_PERIOD: a script waits for the report, acts (parameters of any
        node, pushes, resets), checks the counters, then sets pause_at to its next time.
        """
        self._publish_diagnostics(paused=True)
        while self.context.ok() and self._lockstep and self._pause_due():
            if self._inbox.wait(PAUSE_REPORT_PERIOD):
                self._take_inbox()
                self._do_resets()
            self._publish_diagnostics(paused=True)
        self._rates.restart(self._core.sim_time)

    def _take_inbox(self) -> None:
        for item in self._inbox.take_all():
            self._handle(item)

    def _handle(self, item: Item) -> None:
        if item.kind is Kind.COMMAND:
            if self._waiting_for_subscribers():
                self._ignored_in_hold += 1  # still an answer in lockstep; the hold goes on
                return
            self._core.command(item.payload)
        elif item.kind is Kind.DISTURBANCE:
            self._core.disturb(item.payload)
        elif item.kind is Kind.RESET:
            self._resets += 1  # done at the period boundary, after the commands before it
        elif item.kind is Kind.PARAMETERS:
            self._apply_parameters(item.payload)

    def _waiting_for_subscribers(self) -> bool:
        return (self._core.holding and self._hold_until_subscribers > 0
                and self._state_pub.get_subscription_count() < self._hold_until_subscribers)

    def _do_resets(self) -> None:
        """Carry out the resets asked for since the last boundary (several count as one)."""
        if self._resets:
            self._resets = 0
            self._core.reset()
            self.get_logger().info(
                f'reset to initial_state {list(self._core.settings.initial_state)} at sim time '
                f'{self._core.sim_time:.3f} s; '
                + ('holding until the next motor_voltage' if self._core.holding
                   else 'running'))

    def _publish_state(self) -> None:
        core = self._core
        nanoseconds = core.sim_time_ns
        x, xdot, theta, thetadot = core.state.tolist()
        msg = self._state_msg
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(nanoseconds, 1_000_000_000)
        msg.position = [x, theta]
        msg.velocity = [xdot, thetadot]
        msg.effort = [core.applied_force, 0.0]
        self._state_pub.publish(msg)
        self._clock_msg.clock = stamp
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clock_msg)
        self._rates.tick(core.sim_time)

    def _publish_diagnostics(self, paused: bool = False) -> None:
        paced_at = None if self._lockstep else self._paced_at
        health = plant_health(self._core, self._rates.take(),
                              mode_name(self._lockstep, self._real_time_factor),
                              self._reported, requested_factor=paced_at)
        if paused:
            health = replace(health, message=f'paused at plant time {self._core.sim_time:.6f} s'
                             f' (pause_at); {health.message}')
        health.values.append((DIAG_PAUSED, str(paused)))
        health.values.append((DIAG_STATE_READERS, str(self._state_pub.get_subscription_count())))
        self._reported = self._core.counters.as_dict()
        if health.slip is not None:
            self.get_logger().warning(health.slip)
        if self._hold_until_subscribers:
            health.values.append(('commands ignored waiting for subscribers',
                                  str(self._ignored_in_hold)))
        status = DiagnosticStatus(level=DIAGNOSTIC_LEVELS[health.level],
                                  name=f'{self.get_name()}: simulation',
                                  message=health.message, hardware_id=HARDWARE_ID,
                                  values=[KeyValue(key=k, value=v) for k, v in health.values])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._state_msg.header.stamp
        self._diagnostics_pub.publish(array)

    def close(self) -> None:
        """Release pybullet."""
        self._robot.close()


def _spin(executor: SingleThreadedExecutor, stop: threading.Event) -> None:
    """Run ROS callbacks until ``stop`` is set or the context shuts down."""
    try:
        while not stop.is_set() and executor.context.ok():
            # No timeout: a timeout makes rclpy build a timer for every wait; ``stop`` comes
            # with ``executor.wake()``.
            executor.spin_once()
    except ExternalShutdownException:
        pass
    except RuntimeError:
        # SIGINT shuts the context down at any moment, also between the check above and the
        # wait (rclpy then raises its RCLError, a RuntimeError): that is the normal end.
        if executor.context.ok():
            raise


def _run(node: PlantNode) -> None:
    """Run the simulation loop here, every ROS callback in a thread of its own."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=_spin, args=(executor, stop), name='ros_callbacks',
                               daemon=True)
    spinner.start()
    try:
        node.run()
    finally:
        # The callback thread must be out of rclpy before the executor, the node and the
        # context go: one still inside it crashes or aborts the process.
        stop.set()
        executor.wake()
        spinner.join(timeout=SHUTDOWN_TIMEOUT)
        executor.shutdown(timeout_sec=SHUTDOWN_TIMEOUT)


def main(args: list[str] | None = None) -> int:
    """Start the plant; SIGINT/SIGTERM end it cleanly (0), a bad start-up value exits 1."""
    sys.setswitchinterval(SWITCH_INTERVAL)
    # rclpy's signal handlers: a signal ends the context, so the simulation loop (on
    # context.ok()) and the callback thread both stop at once, wherever they are.
    return run_node(NODE_NAME, args, PlantNode, run=_run, close=PlantNode.close,
                    rclpy_signals=True)


if __name__ == '__main__':
    sys.exit(main())
