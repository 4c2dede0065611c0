"""
The ``controller`` node: ``u = K (x - x_ref)`` from ``joint_states`` to ``motor_voltage``.

Three ways to run the loop, chosen from the parameters at start-up:

* ``lockstep:=true``: each received ``joint_states`` is answered with exactly one command
  (the plant's deterministic mode);
* ``use_sim_time:=true``: a ROS timer at ``rate_hz`` on the node's clock, which follows
  ``/clock``;
* otherwise a dedicated loop thread that sleeps until absolute deadlines on the monotonic
  clock (a ROS timer jitters by milliseconds on a loaded machine), while the single-threaded
  executor in the main thread handles subscriptions, services and parameters.

The control law, gain holder, safety monitor and timing statistics are plain modules; this node
only converts messages and parameters. See ``docs/controller.md``.
"""
from __future__ import annotations

import math
from pathlib import Path
import sys
import time
from typing import Any, Callable, cast

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_control.design.gain_check import (
    check_gain, gain_policy_from, GAIN_POLICY_PARAMETERS, GainCheck)
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import linearise
from ipc_control.loop.control_law import compute_command, GainHolder
from ipc_control.loop.periodic import PeriodicLoop
from ipc_control.loop.safety import (
    derive_state_bounds, FAULT_WATCHDOG, JointStateParser, SafetyLimits, SafetyMonitor, State,
    x_ref_violation)
from ipc_control.loop.sources import PublisherSeries, SourceCheck, SourceVerdict
from ipc_control.loop.stats import DeadlineGrid, LoopStats
from ipc_lmi.contract import (
    COMMAND_INFO_FIELDS, COMMAND_INFO_TOPIC, CONTROLLER_NODE, DIAG_COMMAND_READERS,
    DIAG_GAIN_VERSION, DIAG_INFO_READERS, DIAG_MODE,
    DIAG_X_REF, DIAGNOSTICS_TOPIC, GAIN_SERVICE_NODE, GAIN_TOPIC, JOINT_STATES_TOPIC,
    LOCKSTEP_MODE, MOTOR_VOLTAGE_TOPIC, PLANT_NODE, REARM_SERVICE)
from ipc_lmi.errors import ConfigError, GainRejectedError, IpcLmiError
from ipc_lmi.parameters import BOOL, DOUBLE, INTEGER, parameter_table, ParameterSpec, STRING
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.parameter_services import descriptor, ParameterServices
from ipc_lmi.ros.runner import run_node, signals_deferred, spin_node
from ipc_lmi.ros.wire import (
    COMMAND_QOS, CONTROL_QOS, CONTROLLER_STATE_QOS, DIAGNOSTICS_QOS, gain_layout_problem, INFO_QOS,
    key_values, LATCHED_QOS)
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, Header
from std_srvs.srv import Trigger

NODE_NAME = CONTROLLER_NODE
GAIN_FILE_NAME = 'gain.yaml'
PHYSICAL_FILE_NAME = 'physical.yaml'
# A shorter GIL switch interval lets the loop thread take the interpreter from the executor
# thread within ~0.5 ms of its deadline instead of the default 5 ms.
GIL_SWITCH_INTERVAL_S = 0.0005
WATCHDOG_CHECKS_PER_TIMEOUT = 4
MAX_RATE_HZ = 1000.0
MAX_V_MAX = 24.0
# Lower bounds of the safety limits: 0 is refused (a zero watchdog period busy-loops, a zero
# limit faults at once), so the descriptors and SafetyLimits (> 0) agree.
MIN_THETA_LIMIT = 1e-3      # rad
MAX_X_LIMIT = 100.0         # m
MIN_X_LIMIT = 1e-3          # m
MIN_STALE_TIMEOUT = 1e-3    # s
MAX_STALE_TIMEOUT = 10.0    # s
MIN_WATCHDOG_TIMEOUT = 0.01  # s (wall)
MAX_WATCHDOG_TIMEOUT = 60.0  # s (wall)
# Like ros2_control's controller_manager: a real-time loop thread if the system allows it.
DEFAULT_REALTIME_PRIORITY = 50
MAX_REALTIME_PRIORITY = 99
LOG_THROTTLE_S = 1.0  # at most one log line a second for repeating warnings
# After a latched fault the loop sends this many 0 V commands, then nothing: the plant holds
# 0 V (zero-order hold, and its own command timeout), and a plant reset right after holds the
# robot until the first command of the re-armed loop (docs/reliability.md, recovery).
FAULT_ZERO_COMMANDS = 5
# A wall-clock check this many times per stale_timeout sends 0 V within stale_timeout plus a
# third of it after the last state, in both timed modes: the loop alone would add a whole
# period, and with use_sim_time a stopped plant stops /clock and the control timer with it.
FAILSAFE_CHECKS_PER_TIMEOUT = 3

# Every parameter of the node, declared from here (docs/controller.md's table and
# config/controller.yaml are checked against it by test/test_params_files.py).
PARAMETER_TABLE = parameter_table((
    ParameterSpec(
        'gain_file', '', STRING, '',
        'path of the gain YAML (K: [k1, k2, k3, k4]) loaded at start-up; empty = the '
        "package's config/gain.yaml", read_only=True),
    ParameterSpec(
        'physical_params_file', '', STRING, '',
        'physical parameters YAML of the model every incoming gain is checked against; '
        "empty = the package's config/physical.yaml", read_only=True),
    ParameterSpec(
        'rate_hz', 200.0, DOUBLE, 'Hz',
        'control loop rate (Hz); also the rate of the sampled stability check of gains',
        read_only=True, bounds=(1.0, MAX_RATE_HZ)),
    ParameterSpec(
        'v_max', 10.0, DOUBLE, 'V',
        'saturation of the commanded voltage (V): |V| <= v_max', read_only=True,
        bounds=(0.0, MAX_V_MAX)),
    ParameterSpec(
        'lockstep', False, BOOL, '',
        "answer each joint_states with one motor_voltage (the plant's deterministic "
        'mode) instead of running a timer', read_only=True),
    ParameterSpec(
        'theta_limit', 0.5, DOUBLE, 'rad',
        'pendulum angle (rad) beyond which the loop commands 0 V and latches a fault',
        read_only=True, bounds=(MIN_THETA_LIMIT, math.pi)),
    ParameterSpec(
        'x_limit', 1.0, DOUBLE, 'm',
        'cart travel (m, |x|) beyond which the loop commands 0 V and latches a fault',
        read_only=True, bounds=(MIN_X_LIMIT, MAX_X_LIMIT)),
    # No range on x_ref: rclpy's range is inclusive, the limit is strict; the one check is
    # x_ref_violation (at start-up and on every set).
    ParameterSpec(
        'x_ref', 0.0, DOUBLE, 'm',
        'cart set-point (m), changeable at run time; |x_ref| < x_limit (strict)'),
    # Safety: docs/controller.md and docs/reliability.md promise the first 0 V within 20 ms
    # of the last valid state with this default, and the shipped file keeps it.
    ParameterSpec(
        'stale_timeout', 0.010, DOUBLE, 's',
        'state age (s) beyond which 0 V is commanded (two periods at 200 Hz; checked every '
        'stale_timeout / 3 as well as each cycle, so the first 0 V comes within 20 ms of '
        'the last valid state)',
        read_only=True, bounds=(MIN_STALE_TIMEOUT, MAX_STALE_TIMEOUT)),
    ParameterSpec(
        'stale_latch_timeout', 0.1, DOUBLE, 's',
        'with use_sim_time: latched fault when the plant time advanced this much (s) without '
        'a valid state; taken as stale_timeout when smaller',
        read_only=True, bounds=(MIN_STALE_TIMEOUT, MAX_STALE_TIMEOUT)),
    # The gain policy: the very entries the gain service declares (config/gain_policy.yaml).
    *GAIN_POLICY_PARAMETERS,
    ParameterSpec(
        'gain_source_node', GAIN_SERVICE_NODE, STRING, '',
        'name of the node (in this namespace) whose gains are applied; a gain while any '
        'other node publishes on gain is refused', read_only=True),
    ParameterSpec(
        'state_source_node', PLANT_NODE, STRING, '',
        'name of the node (in this namespace) expected on joint_states; any other publisher '
        'there is a diagnostics warning naming it', read_only=True),
    ParameterSpec(
        'watchdog_timeout', 1.0, DOUBLE, 's (wall)',
        'wall-clock seconds without joint_states after which a fault is latched in every '
        'mode (catches a dead plant when sim time or lockstep stop with it)',
        read_only=True, bounds=(MIN_WATCHDOG_TIMEOUT, MAX_WATCHDOG_TIMEOUT)),
    ParameterSpec(
        'diagnostics_period', 1.0, DOUBLE, 's (wall)',
        'period (s, wall clock) of /diagnostics', read_only=True, bounds=(0.05, 60.0)),
    ParameterSpec(
        'stats_window', 2000, INTEGER, 'cycles',
        'number of cycles the loop timing statistics cover', read_only=True,
        bounds=(10, 1000000)),
    ParameterSpec(
        'realtime_priority', DEFAULT_REALTIME_PRIORITY, INTEGER, '',
        'SCHED_FIFO priority of the control loop thread only (loop_thread mode; executor '
        'and DDS threads keep normal scheduling), 0 = normal scheduling; needs root or '
        'CAP_SYS_NICE, otherwise the loop runs normally with a warning',
        read_only=True, bounds=(0, MAX_REALTIME_PRIORITY)),
    ParameterSpec(
        'publish_command_info', False, BOOL, '',
        'also publish ~/command_info (Float64MultiArray: ' + ', '.join(COMMAND_INFO_FIELDS)
        + ') with every command, for benchmarks and tests', read_only=True),
))


class ControllerNode(Node):
    """State feedback at a fixed rate with live gains, a live set-point and latched safety."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        self._declare_parameters()
        self._parameter_services = ParameterServices(self)
        value = self._value
        self._rate_hz = value('rate_hz')
        self._v_max = value('v_max')
        if not self._v_max > 0.0:
            raise ConfigError(f'v_max must be > 0 V, got {self._v_max}')
        self._x_ref = value('x_ref')
        self._lockstep = value('lockstep')
        self._sim_time = value('use_sim_time')
        self._watchdog_timeout = value('watchdog_timeout')
        # The latch limit is at least the 0 V one (a larger stale_timeout raises both).
        limits = SafetyLimits(value('theta_limit'), value('x_limit'), value('stale_timeout'),
                              max(value('stale_latch_timeout'), value('stale_timeout')))
        problem = x_ref_violation(self._x_ref, limits.x_limit)
        if problem is not None:
            raise ConfigError(problem)
        # The gain service checks every design with the same policy (ipc_control/design/
        # gain_check.py): a gain it publishes is not refused here for a margin.
        self._policy = gain_policy_from(value)
        self._gain_source = value('gain_source_node')
        self._state_source = value('state_source_node')

        physical_path = value('physical_params_file') or str(
            default_config_dir() / PHYSICAL_FILE_NAME)
        physical = load_physical_params(physical_path)
        self._a, self._b = linearise(physical)
        gain_path = Path(value('gain_file') or default_config_dir() / GAIN_FILE_NAME)
        gain_file = read_gain_file(gain_path)
        try:
            self._check_gain(gain_file.K)
        except GainRejectedError as err:
            raise ConfigError(f'gain file {gain_path}: {err}') from err
        self._holder = GainHolder(gain_file.K, source=f'file {gain_path}')
        self.get_logger().info(
            f'gain version 0 from {gain_path}: K={_fmt(self._holder.snapshot().gain)}; '
            f'model {physical_path}, loop {self._rate_hz:g} Hz, v_max {self._v_max:g} V')

        self._priority = value('realtime_priority')
        if self._lockstep:
            self._mode = LOCKSTEP_MODE
        elif self._sim_time:
            self._mode = 'ros_timer'
        else:
            self._mode = 'loop_thread'
        # Only a loop on the plant's own clock knows that an old state means the plant ran on.
        self._monitor = SafetyMonitor(limits, latch_stale=self._mode == 'ros_timer')
        self._parser = JointStateParser(derive_state_bounds(physical))
        self._stats = LoopStats(1.0 / self._rate_hz, value('stats_window'))
        # The newest valid state, its arrival time on the loop clock and its header stamp (s).
        self._latest: tuple[State, float, float] | None = None
        self._last_state_wall: float | None = None
        self._states_received = 0
        self._saturated_cycles = 0
        self._gains_accepted = 0
        self._gains_rejected = 0
        self._last_gain_rejection = ''
        self._fault_commands_sent = 0
        self._failsafe_sent = False
        # Publishers on joint_states and gain other than the bound nodes (graph check).
        self._foreign: dict[str, tuple[str, ...]] = {JOINT_STATES_TOPIC: (), GAIN_TOPIC: ()}
        self._sources = {JOINT_STATES_TOPIC: SourceCheck(self._state_source, self.get_namespace()),
                         GAIN_TOPIC: SourceCheck(self._gain_source, self.get_namespace())}
        # States from one publisher only, by its message numbers; rebound after the watchdog.
        self._series = PublisherSeries(rebind_after_s=self._watchdog_timeout)
        self._gain_refused_foreign = False
        # A gain that came while a publisher on gain had no node name yet: judged at the next
        # graph check (loop/sources.py).
        self._deferred_gain: Float64MultiArray | None = None
        self._grid: DeadlineGrid | None = None
        self._loop: PeriodicLoop | None = None

        self._command_pub = self.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, COMMAND_QOS)
        self._info_pub = None
        if value('publish_command_info'):
            self._info_pub = self.create_publisher(
                Float64MultiArray, COMMAND_INFO_TOPIC, INFO_QOS)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        state_callback = self._on_state_lockstep if self._lockstep else self._on_state
        # Best effort with a few samples for the timed loops: a lost state is not resent late,
        # and a burst of bad messages cannot push the last good one out of a depth-1 queue
        # before it is taken. Lockstep answers every state, so it stays reliable.
        # rclpy annotates the callback as message-only, but a callback of (msg, info) is taken
        # too (rclpy/subscription.py binds the signature and passes the MessageInfo).
        self.create_subscription(JointState, JOINT_STATES_TOPIC,
                                 cast(Callable[[JointState], None], state_callback),
                                 CONTROL_QOS if self._lockstep else CONTROLLER_STATE_QOS)
        self._gain_sub = self.create_subscription(
            Float64MultiArray, GAIN_TOPIC, self._on_gain, LATCHED_QOS)
        self.create_service(Trigger, REARM_SERVICE, self._on_rearm)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self._watchdog_timeout / WATCHDOG_CHECKS_PER_TIMEOUT,
                          self._on_watchdog, clock=steady)
        self.create_timer(value('diagnostics_period'), self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        if not self._lockstep:
            self.create_timer(limits.stale_timeout / FAILSAFE_CHECKS_PER_TIMEOUT,
                              self._on_failsafe, clock=steady)
        if self._mode == 'ros_timer':
            self.create_timer(1.0 / self._rate_hz, self._on_timer)
        elif self._mode == 'loop_thread':
            self._loop = PeriodicLoop(1.0 / self._rate_hz, self._cycle, self._stats,
                                      realtime_priority=self._priority)
        self.get_logger().info(f'control loop mode: {self._mode}')

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> None:
        for spec in PARAMETER_TABLE.values():
            self.declare_parameter(spec.name, spec.default, descriptor(**spec.descriptor_args()))

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for param in parameters:
            if param.name == 'x_ref':
                problem = x_ref_violation(param.value, self._monitor.limits.x_limit)
                if problem is not None:
                    return SetParametersResult(
                        successful=False, reason=f'{problem}; kept x_ref={self._x_ref}')
        return SetParametersResult(successful=True)

    def _check_gain(self, gain: object) -> GainCheck:
        return check_gain(gain, self._a, self._b, self._rate_hz, self._policy)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        for param in parameters:
            if param.name == 'x_ref':
                self.get_logger().info(f'x_ref {self._x_ref} -> {param.value} m')
                self._x_ref = param.value  # one float assignment: the loop reads it per cycle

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
        """Stop the loop thread before the node is destroyed."""
        if self._loop is not None:
            self._loop.stop()

    def _loop_now(self) -> float:
        if self._mode == 'ros_timer':
            return self.get_clock().now().nanoseconds * 1e-9
        return time.monotonic()

    def _cycle(self, now: float) -> None:
        """Do one cycle's work: safety check, control law, publish. ``now`` on the loop clock."""
        latest = self._latest
        if latest is None:
            return  # no state yet: nothing to act on, nothing is commanded
        state, received, stamp = latest
        snapshot = self._holder.snapshot()
        age = 0.0 if self._lockstep else now - received
        if self._monitor.check(state, age, now):
            command = compute_command(snapshot, state, self._x_ref, self._v_max)
            voltage = command.voltage
            if command.saturated:
                self._saturated_cycles += 1
            self._fault_commands_sent = 0
        else:
            voltage = 0.0
            self._report_fault()
            if self._monitor.fault is not None and not self._lockstep:
                # Latched: a few 0 V commands, then silence, so that a plant reset holds the
                # robot until the re-armed loop commands (lockstep answers every state).
                if self._fault_commands_sent >= FAULT_ZERO_COMMANDS:
                    return
                self._fault_commands_sent += 1
        self._send(voltage, snapshot.version, state, stamp)

    def _send(self, voltage: float, version: int, state: State, stamp: float) -> None:
        """Publish one command and, with command_info on, its record: one per command."""
        with signals_deferred():  # a signal never falls between the two
            self._command_pub.publish(Float64(data=voltage))
            if self._info_pub is not None:
                self._info_pub.publish(Float64MultiArray(
                    data=[float(version), voltage, self._x_ref, *state, stamp]))

    def _send_zero_between_cycles(self) -> None:
        """Send 0 V outside a cycle; its record names the newest state, the one gone stale."""
        latest = self._latest
        if latest is None:  # its callers run only once a state was stored (_last_state_wall)
            raise IpcLmiError('no state was stored: nothing to send 0 V between cycles for')
        state, _, stamp = latest
        self._send(0.0, self._holder.snapshot().version, state, stamp)

    def _report_fault(self) -> None:
        fault = self._monitor.take_new_fault()
        if fault is not None:
            self.get_logger().error(f'FAULT {fault.kind}: {fault.message}; commanding 0 V '
                                    'until re-armed (service ~/rearm)')

    def _on_timer(self) -> None:
        wall = time.monotonic()
        now = self._loop_now()
        if self._grid is None:
            self._grid = DeadlineGrid(1.0 / self._rate_hz, now)
        scheduled, skipped = self._grid.next_slot(now)
        self._cycle(now)
        self._stats.record(scheduled, now, time.monotonic() - wall, skipped)

    # ---------------------------------------------------------------- callbacks
    def _store_state(self, msg: JointState) -> bool:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        # A zero stamp is an unstamped message (not from the plant): value bounds only.
        state = self._parser.parse(msg.name, msg.position, msg.velocity,
                                   stamp if stamp > 0.0 else None)
        if state is None:
            return False
        self._last_state_wall = time.monotonic()
        self._failsafe_sent = False
        self._states_received += 1
        now = self._loop_now()
        if now <= 0.0 and self._mode == 'ros_timer':
            # No /clock yet (this state's writer matched first): the state's own plant time
            # stands for its arrival, or the first cycle would find it as old as the plant.
            now = stamp
        previous = self._latest
        if previous is not None and self._monitor.note_stamp_gap(stamp - previous[2]):
            self.get_logger().warning(
                f'plant time advanced {(stamp - previous[2]) * 1e3:.0f} ms between two states '
                'received (a stalled plant catching up, or states lost)',
                throttle_duration_sec=LOG_THROTTLE_S)
        self._latest = (state, now, stamp)
        return True

    def _take_state(self, msg: JointState, info: dict[str, Any]) -> bool:
        """Store a state if it is the bound publisher's next (loop/sources.py) and valid."""
        number, now = int(info.get('publication_sequence_number', 0)), time.monotonic()
        # The series rebinds after the same silence that trips the watchdog: latch it first,
        # whichever callback runs first, so no state of a new publisher is used while armed.
        self._trip_on_silence(now)
        if not (self._series.admits(number, now) and self._store_state(msg)):
            return False
        self._series.took(number, now)
        return True

    def _on_state(self, msg: JointState, info: dict[str, Any]) -> None:
        self._take_state(msg, info)

    def _on_state_lockstep(self, msg: JointState, info: dict[str, Any]) -> None:
        # A dropped message is not answered: the plant then holds its last command and counts
        # a lockstep miss, which is what it does for any missing answer.
        wall = time.monotonic()
        if self._take_state(msg, info):
            self._cycle(wall)
            self._stats.record(None, wall, time.monotonic() - wall)

    def _on_gain(self, msg: Float64MultiArray) -> None:
        keep = self._holder.snapshot()
        try:
            if not self._check_gain_message(msg):
                self._deferred_gain = msg
                return
            check = self._check_gain(list(msg.data))
        except GainRejectedError as err:
            self._gains_rejected += 1
            self._last_gain_rejection = str(err)
            self.get_logger().warning(
                f'rejected gain {list(msg.data)}: {err}; kept version {keep.version} '
                f'K={_fmt(keep.gain)}')
            return
        new = self._holder.swap(msg.data, source='gain topic')
        self._gains_accepted += 1
        self.get_logger().info(
            f'applied gain version {new.version}: K={_fmt(new.gain)} (was {_fmt(keep.gain)}); '
            f'sampled spectral radius {check.sampled_spectral_radius:.4f}')

    def _check_gain_message(self, msg: Float64MultiArray) -> bool:
        """
        Refuse a gain with a garbage layout, or while a foreign node publishes on gain.

        Return False when it cannot be judged yet: a publisher on gain has no node name.
        """
        problem = gain_layout_problem(msg)   # the contract's GAIN_LAYOUT, or empty
        if problem is not None:
            raise GainRejectedError(problem)
        verdict = self._source_verdict(GAIN_TOPIC)
        foreign = verdict.foreign
        if verdict.undecided and not foreign:
            return False
        if foreign:
            self._gain_refused_foreign = True
            raise GainRejectedError(
                f'gain has publishers other than {self._gain_source}: {", ".join(foreign)}; '
                'a gain is applied only while the bound gain service is its sole publisher')
        return True

    def _source_verdict(self, topic: str) -> SourceVerdict:
        """Judge the publishers on ``topic`` against its bound node; note the foreign ones."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
        verdict = self._sources[topic].check(
            ((info.node_name, info.node_namespace) for info in infos), time.monotonic())
        self._note_foreign(topic, verdict.foreign)
        return verdict

    def _note_foreign(self, topic: str, foreign: tuple[str, ...]) -> None:
        if foreign != self._foreign[topic] and foreign:
            self.get_logger().warning(
                f'foreign publisher(s) on {topic}: {", ".join(foreign)}')
        self._foreign[topic] = foreign

    def _check_graph(self) -> None:
        """Name foreign publishers; re-read the latched gain once the foreign ones are gone."""
        self._source_verdict(JOINT_STATES_TOPIC)
        gain = self._source_verdict(GAIN_TOPIC)
        if self._deferred_gain is not None:
            deferred, self._deferred_gain = self._deferred_gain, None
            self._on_gain(deferred)
        if self._gain_refused_foreign and not gain.foreign and not gain.undecided:
            # A new subscription gets the bound service's latched gain again.
            self._gain_refused_foreign = False
            self.destroy_subscription(self._gain_sub)
            self._gain_sub = self.create_subscription(
                Float64MultiArray, GAIN_TOPIC, self._on_gain, LATCHED_QOS)

    def _on_failsafe(self) -> None:
        """Send 0 V once when states stop on the wall clock, between (or without) cycles."""
        last = self._last_state_wall
        # A latched loop is silent on purpose: a 0 V here would end a plant's post-reset hold.
        if last is None or self._failsafe_sent or self._monitor.fault is not None:
            return
        if time.monotonic() - last > self._monitor.limits.stale_timeout:
            self._failsafe_sent = True
            self._monitor.stale_holds += 1
            self._send_zero_between_cycles()

    def _on_watchdog(self) -> None:
        self._check_graph()
        if not self._trip_on_silence(time.monotonic()):
            return
        if self._mode == 'ros_timer':
            # Without states the sim-time timer no longer runs. In lockstep nothing is sent: an
            # unsolicited command would be taken as the answer to the plant's next state; that
            # state is answered with 0 V because the fault is latched.
            self._send_zero_between_cycles()

    def _trip_on_silence(self, wall: float) -> bool:
        """Latch the watchdog if no state was taken for watchdog_timeout; True if silent."""
        last = self._last_state_wall
        if last is None or wall - last <= self._watchdog_timeout:
            return False
        self._monitor.trip(FAULT_WATCHDOG, f'no joint_states for {wall - last:.2f} s (wall '
                           f'clock), watchdog_timeout {self._watchdog_timeout:g} s',
                           self._loop_now())
        self._report_fault()
        return True

    def _on_rearm(self, request: Trigger.Request, response: Trigger.Response) -> (
            Trigger.Response):
        latest = self._latest
        state, age = None, math.inf
        if latest is not None:
            state = latest[0]
            if self._lockstep:
                fresh = (self._last_state_wall is not None and
                         time.monotonic() - self._last_state_wall <= self._watchdog_timeout)
                age = 0.0 if fresh else math.inf
            else:
                age = self._loop_now() - latest[1]
        response.success, response.message = self._monitor.rearm(state, age)
        if response.success:
            self.get_logger().info(f'rearm: {response.message}')
        else:
            self.get_logger().warning(f'rearm refused: {response.message}')
        return response

    # ---------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        summary = self._stats.summary()
        snapshot = self._holder.snapshot()
        fault = self._monitor.fault
        drops = self._parser.drops
        if self._loop is not None and not self._loop.is_running():
            level, message = DiagnosticStatus.ERROR, 'loop thread stopped: no commands'
        elif fault is not None:
            level, message = DiagnosticStatus.ERROR, f'FAULT {fault.kind}: {fault.message}'
        elif self._latest is None:
            level, message = DiagnosticStatus.WARN, 'waiting for joint_states'
        elif any(self._foreign.values()):
            level, message = DiagnosticStatus.WARN, 'foreign publishers: ' + '; '.join(
                f'{topic}: {", ".join(names)}' for topic, names in self._foreign.items() if names)
        elif summary.window_missed:
            level, message = DiagnosticStatus.WARN, f'{summary.window_missed} missed cycles'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        ms = 1e3
        values = {
            DIAG_MODE: self._mode,
            'rate_hz': summary.rate_hz,
            'nominal_rate_hz': self._rate_hz,
            'lateness_p50_ms': summary.lateness.p50 * ms,
            'lateness_p99_ms': summary.lateness.p99 * ms,
            'lateness_max_ms': summary.lateness.peak * ms,
            'period_jitter_p99_ms': summary.period_jitter.p99 * ms,
            'missed_cycles': summary.missed_total,
            'missed_cycles_window': summary.window_missed,
            'cycles': summary.cycles_total,
            'compute_p50_us': summary.compute.p50 * 1e6,
            'compute_p99_us': summary.compute.p99 * 1e6,
            'compute_max_us': summary.compute.peak * 1e6,
            'gain': list(snapshot.gain),
            DIAG_GAIN_VERSION: snapshot.version,
            DIAG_COMMAND_READERS: self._command_pub.get_subscription_count(),
            DIAG_INFO_READERS: (self._info_pub.get_subscription_count()
                                if self._info_pub is not None else 0),
            'gain_source': snapshot.source,
            'gains_accepted': self._gains_accepted,
            'gains_rejected': self._gains_rejected,
            'last_gain_rejection': self._last_gain_rejection,
            DIAG_X_REF: self._x_ref,
            'v_max': self._v_max,
            'saturated_cycles': self._saturated_cycles,
            'stale_holds': self._monitor.stale_holds,
            'plant_time_gaps': self._monitor.stamp_gaps,
            'largest_plant_time_gap_ms': self._monitor.largest_stamp_gap * 1e3,
            'fault': fault.kind if fault is not None else 'none',
            'fault_reason': fault.message if fault is not None else '',
            'faults_total': self._monitor.faults_total,
            'states_received': self._states_received,
            'states_dropped_malformed': drops.malformed,
            'states_dropped_non_finite': drops.non_finite,
            'states_dropped_implausible': drops.implausible,
            'states_dropped_out_of_order': drops.out_of_order,
            'states_dropped_other_publisher': self._series.dropped,
            'foreign_state_publishers': ', '.join(self._foreign[JOINT_STATES_TOPIC]) or 'none',
            'foreign_gain_publishers': ', '.join(self._foreign[GAIN_TOPIC]) or 'none',
            'last_drop_reason': self._parser.last_drop_reason,
        }
        status = DiagnosticStatus(level=level, name=f'{self.get_name()}: control loop',
                                  message=message, hardware_id='ipc_lmi',
                                  values=key_values(values))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def _fmt(gain: tuple[float, ...]) -> str:
    return '[' + ', '.join(f'{k:.4f}' for k in gain) + ']'


def main(args: list[str] | None = None) -> int:
    """Run the controller until SIGINT/SIGTERM; exit 1 (commanding nothing) on a bad start-up."""
    return run_node(NODE_NAME, args, ControllerNode,
                    run=lambda node: spin_node(node, start=node.start), close=ControllerNode.stop,
                    consequence='not commanding anything')
