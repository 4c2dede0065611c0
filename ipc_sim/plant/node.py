"""
The ``plant`` node: the pybullet robot on ROS, driving simulation time.

Publishes ``joint_states`` (stamped with sim time) and ``/clock`` every publish period,
``/diagnostics`` about once a wall second, ``robot_description`` (latched) and the viewer's
markers (``plant/scene.py``); takes ``motor_voltage`` (zero-order hold), ``disturbance``
(``force.x`` N at the rod's centre of mass) and the ``reset`` service.

One thread: the main thread runs the simulation loop (``plant/stepper.py``: publish, wait as
the mode says, apply what came, advance ``PlantCore`` one period), and its waits run
the node's executor (``spin_once``; the ``executor`` parameter, the events executor by
default), so every ROS callback runs in it too and only puts what it received in the loop's
``Inbox``. In lockstep the answer is taken the moment it arrives, with no thread hand-over on
the round trip. Thin: the loop, the physics, the report and the parameter table
(``plant/parameters.py``) are pure modules; this node converts messages and owns publishers,
subscriptions and the executor. See docs/plant.md for the modes, the parameters and the
diagnostics.
"""
from __future__ import annotations

from dataclasses import replace
import functools
import math
from pathlib import Path
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Wrench
from ipc_lmi.cdr import JointStateWriter, NS_PER_S, read_float64
from ipc_lmi.contract import (
    CLOCK_TOPIC, DIAG_PAUSED, DIAG_STATE_READERS, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC,
    JOINT_NAMES, JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, PLANT_NODE, RESET_SERVICE, status_name,
    STATUS_SIMULATION)
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.markers import RobotViewer
from ipc_lmi.ros.parameter_services import declare_spec, ParameterServices
from ipc_lmi.ros.runner import make_executor, run_node, signals_deferred
from ipc_lmi.ros.wire import (
    DIAGNOSTIC_LEVELS, DIAGNOSTICS_QOS, PLANT_CLOCK_QOS, PLANT_COMMAND_QOS, PLANT_INPUT_QOS,
    PLANT_STATE_QOS)
from ipc_sim.plant.core import check_settings, PlantCore, PlantSettings
from ipc_sim.plant.health import mode_name, plant_health
from ipc_sim.plant.inbox import Kind
from ipc_sim.plant.pacing import precise_timers
from ipc_sim.plant.parameters import CORE_PARAMETERS, PARAMETER_TABLE
from ipc_sim.plant.scene import robot_markers, SceneGeometry
from ipc_sim.plant.stepper import PlantIo, Stepper
from ipc_sim.robot import Robot
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

NODE_NAME = PLANT_NODE
HARDWARE_ID = 'ipc_robot (pybullet)'


class PlantNode(Node):
    """The simulated robot as a ROS node; ``run`` is its simulation loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        for spec in PARAMETER_TABLE.values():
            declare_spec(self, spec)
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
        self._reported: dict[str, int] = {}
        # joint_states goes out as bytes (ipc_lmi/cdr.py): cheaper than a JointState message.
        self._state_writer = JointStateWriter(JOINT_NAMES)
        self._published_ns = 0   # the stamp of the last state published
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
        # What a viewer needs: the latched URDF and the robot as markers (docs/plant.md).
        self._viewer = RobotViewer(self, self._robot.urdf, functools.partial(
            robot_markers, SceneGeometry.of(params, value('travel_limit'))), quiet)
        self._command_sub = self._command_subscription(value('lockstep'))
        self._executor = make_executor(value('executor'))
        self._stepper = Stepper(
            self._core, PlantIo(
                running=self.context.ok, wait=self._wait, poll=self._poll,
                publish_state=self._publish_state,
                publish_report=self._publish_diagnostics,
                state_readers=self._state_pub.get_subscription_count,
                command_writers=lambda: self._command_sub.get_publisher_count(),
                log=self.get_logger().info),
            real_time_factor=value('real_time_factor'), lockstep=value('lockstep'),
            lockstep_timeout=value('lockstep_timeout'), pause_at=value('pause_at'),
            hold_until_subscribers=value('hold_until_subscribers'))
        self.create_subscription(Wrench, DISTURBANCE_TOPIC, self._on_disturbance,
                                 PLANT_INPUT_QOS)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._queue_parameters)
        self.get_logger().info(
            f'plant ready: physics {self._robot.physics_rate_hz:g} Hz, publish '
            f'{settings.publish_rate_hz:g} Hz, '
            f'{mode_name(value("lockstep"), value("real_time_factor"))}, params '
            f'{self._params_path}; '
            + ('holding until the first motor_voltage' if self._core.holding else 'running'))

    # -- parameters -------------------------------------------------------------------------
    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    @staticmethod
    def _setting(name: str, value: Any) -> Any:
        return tuple(float(v) for v in value) if name == 'initial_state' else value

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check a set of changes as a whole against the current settings (in a loop wait)."""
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
        changes = {p.name: self._setting(p.name, p.value) for p in parameters}
        if 'lockstep' in changes and changes['lockstep'] != self._command_lockstep:
            # The new reader first, then the old one goes: motor_voltage always has one.
            old, self._command_sub = self._command_sub, self._command_subscription(
                changes['lockstep'])
            self.destroy_subscription(old)
        self._stepper.inbox.put(Kind.PARAMETERS, changes)

    def _command_subscription(self, lockstep: bool) -> Any:
        """
        Subscribe to motor_voltage: reliable in lockstep (each answer counts), else not.

        Taken as bytes (``raw``) and read with ``cdr.read_float64``: no Python message is built
        per command.
        """
        self._command_lockstep = lockstep
        return self.create_subscription(Float64, MOTOR_VOLTAGE_TOPIC, self._on_voltage,
                                        PLANT_INPUT_QOS if lockstep else PLANT_COMMAND_QOS,
                                        raw=True)

    # -- callbacks (run inside the loop's waits): hand over only ----------------------------
    def _on_voltage(self, data: bytes) -> None:
        # None for bytes that are no Float64: the core drops and counts it as any bad command.
        self._stepper.inbox.put(Kind.COMMAND, read_float64(data))

    def _on_disturbance(self, msg: Wrench) -> None:
        self._stepper.inbox.put(Kind.DISTURBANCE, msg.force.x)

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        # Answered at once: the reset is done by the loop at the next period boundary, which
        # in lockstep comes after the answer to the state already out.
        self._stepper.inbox.put(Kind.RESET, None)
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
        """Run the simulation loop until a signal or the context shuts down."""
        executor = self._executor
        executor.add_node(self)
        try:
            self._stepper.run()
        except ExternalShutdownException:
            pass
        except RuntimeError:
            # The context may be shut down at any moment, also between the loop's check and
            # a publish or a reader count (rclpy then raises its RCLError, a RuntimeError):
            # that is the normal end.
            if self.context.ok():
                raise
        finally:
            executor.remove_node(self)
            executor.shutdown()

    def _wait(self, timeout: float) -> None:
        # A signal's KeyboardInterrupt is held until the executor returns: raised inside a
        # callback that C++ called, it would be logged there as a fatal callback error.
        with signals_deferred():
            self._executor.spin_once(timeout_sec=timeout)

    def _publish_state(self) -> None:
        with signals_deferred():  # not inside rclpy's conversion of a message (Python code)
            self._write_state()

    def _poll(self) -> None:
        # spin_once runs one callback: go on while the last one put something in the inbox
        # (another, e.g. a parameter service, ends this poll; the next runs what is left).
        inbox = self._stepper.inbox
        with signals_deferred():
            while True:
                received = inbox.received
                self._executor.spin_once(timeout_sec=0.0)
                if inbox.received == received:
                    return

    def _write_state(self) -> None:
        core = self._core
        nanoseconds = core.sim_time_ns
        x, xdot, theta, thetadot = core.state.tolist()
        self._state_pub.publish(self._state_writer.write(
            nanoseconds, (x, theta), (xdot, thetadot), (core.applied_force, 0.0)))
        self._published_ns = nanoseconds
        # /clock is volatile: a reader gets nothing sent before it matched, so nothing is lost
        # by not sending it to nobody (the viewer does the same for its markers).
        clock_pub = self._clock_pub
        if clock_pub is not None and clock_pub.get_subscription_count():
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = divmod(nanoseconds, NS_PER_S)
            clock_pub.publish(self._clock_msg)
        self._viewer.publish(nanoseconds, x, theta, core.push_force)

    def _publish_diagnostics(self, paused: bool = False) -> None:
        with signals_deferred():
            self._write_diagnostics(paused)

    def _write_diagnostics(self, paused: bool) -> None:
        stepper = self._stepper
        paced_at = None if stepper.lockstep else stepper.paced_at
        health = plant_health(self._core, stepper.rates.take(),
                              mode_name(stepper.lockstep, stepper.real_time_factor),
                              self._reported, requested_factor=paced_at)
        if paused:
            health = replace(health, message=f'paused at plant time {self._core.sim_time:.6f} s'
                             f' (pause_at); {health.message}')
        health.values.append((DIAG_PAUSED, str(paused)))
        health.values.append((DIAG_STATE_READERS, str(self._state_pub.get_subscription_count())))
        self._reported = self._core.counters.as_dict()
        if health.slip is not None:
            self.get_logger().warning(health.slip)
        if stepper.hold_until_subscribers:
            health.values.append(('commands ignored waiting for subscribers',
                                  str(stepper.ignored_in_hold)))
        status = DiagnosticStatus(level=DIAGNOSTIC_LEVELS[health.level],
                                  name=status_name(self.get_fully_qualified_name(),
                                                   STATUS_SIMULATION),
                                  message=health.message, hardware_id=HARDWARE_ID,
                                  values=[KeyValue(key=k, value=v) for k, v in health.values])
        array = DiagnosticArray(status=[status])
        stamp = array.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._published_ns, NS_PER_S)
        self._diagnostics_pub.publish(array)

    def close(self) -> None:
        """Release pybullet."""
        self._robot.close()


def main(args: list[str] | None = None) -> int:
    """Start the plant; SIGINT/SIGTERM end it cleanly (0), a bad start-up value exits 1."""
    # Before rclpy starts its threads, which inherit it.
    precise_timers()
    # SIGINT/SIGTERM raise KeyboardInterrupt in the loop (held while rclpy runs Python code
    # for it: ``_wait``, the publishes), which ends it within WAIT_SLICE wherever it waits.
    return run_node(NODE_NAME, args, PlantNode, run=PlantNode.run, close=PlantNode.close)


if __name__ == '__main__':
    sys.exit(main())
