"""
The ``relay`` node: a faulty link on one topic, for fault-injection tests and probes.

It subscribes raw to ``input_topic`` and republishes the same bytes on ``output_topic``,
dropping, delaying, duplicating and reordering them as ``ipc_lmi.link.LinkEmulator`` decides
from the parameters ``loss``, ``delay``, ``jitter``, ``duplicate``, ``reorder`` and ``seed``.
Put it on the state path with the controller remapped to its output::

    ros2 run ipc_lmi relay --ros-args -p output_topic:=joint_states_lossy -p loss:=0.05
    ros2 run ipc_lmi relay ... -p delay:=0.002 (and jitter, duplicate, reorder, seed)
    ros2 run ipc_lmi controller --ros-args -r joint_states:=joint_states_lossy

A sender thread sleeps until the next message is due, so a delay costs no polling.
"""
from __future__ import annotations

import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_lmi.contract import (
    DIAGNOSTICS_TOPIC, JOINT_STATE_TYPE, JOINT_STATES_TOPIC, STATUS_LINK, status_name)
from ipc_lmi.errors import ConfigError
from ipc_lmi.link import LinkEmulator, LinkFaults
from ipc_lmi.ros.parameter_services import descriptor, ParameterServices
from ipc_lmi.ros.runner import run_node, spin_node
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, key_values, message_class
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

NODE_NAME = 'relay'
# Deep enough that the relay itself loses nothing it was not asked to lose.
RELAY_DEPTH = 100
IDLE_WAIT_S = 0.1


def _message_class(msgtype: str) -> Any:
    try:
        return message_class(msgtype)
    except ValueError as err:
        raise ConfigError(f'msg_type: {err}') from err


class RelayNode(Node):
    """Move raw messages from one topic to another through a LinkEmulator."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        declare = self.declare_parameter
        declare('input_topic', JOINT_STATES_TOPIC, descriptor('topic to read', read_only=True))
        declare('output_topic', JOINT_STATES_TOPIC + '_relayed', descriptor(
            'topic to write', read_only=True))
        declare('msg_type', JOINT_STATE_TYPE, descriptor(
            'message type of both topics', read_only=True))
        for name, text in (('loss', 'probability a message is dropped'),
                           ('duplicate', 'probability a message is delivered twice'),
                           ('reorder', 'probability a message is held back so that the next '
                            'overtakes it')):
            declare(name, 0.0, descriptor(text + ' (0..1)', read_only=True,
                                          float_range=(0.0, 1.0)))
        declare('delay', 0.0, descriptor('fixed delay of every message (s)', read_only=True,
                                         float_range=(0.0, 10.0)))
        declare('jitter', 0.0, descriptor('extra delay, uniform in [0, jitter] (s)',
                                          read_only=True, float_range=(0.0, 10.0)))
        declare('seed', 0, descriptor('random seed of the fault decisions', read_only=True))
        declare('reliable', True, descriptor(
            'RELIABLE QoS on both sides (false: BEST_EFFORT)', read_only=True))
        self._parameter_services = ParameterServices(self)
        value = self._value
        faults = LinkFaults(loss=value('loss'), delay=value('delay'), jitter=value('jitter'),
                            duplicate=value('duplicate'), reorder=value('reorder'))
        self._link: LinkEmulator[bytes] = LinkEmulator(faults, value('seed'))
        msg_class = _message_class(value('msg_type'))
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=RELAY_DEPTH,
            reliability=(ReliabilityPolicy.RELIABLE if value('reliable')
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=DurabilityPolicy.VOLATILE)
        self._pub = self.create_publisher(msg_class, value('output_topic'), qos)
        self.create_subscription(msg_class, value('input_topic'), self._on_message, qos,
                                 raw=True)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._wake = threading.Condition()
        self._running = True
        self._sender = threading.Thread(target=self._send_loop, name='relay-sender',
                                        daemon=True)
        self.get_logger().info(f'{value("input_topic")} -> {value("output_topic")}: '
                               f'{faults.describe()}')

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def start(self) -> None:
        """Start the sender thread."""
        self._sender.start()

    def stop(self) -> None:
        """Stop the sender thread."""
        with self._wake:
            self._running = False
            self._wake.notify()
        if self._sender.is_alive():
            self._sender.join(timeout=1.0)

    def _on_message(self, data: bytes) -> None:
        with self._wake:
            self._link.push(data, time.monotonic())
            self._wake.notify()

    def _send_loop(self) -> None:
        while True:
            with self._wake:
                if not self._running:
                    return
                now = time.monotonic()
                due = self._link.pop_due(now)
                if not due:
                    next_due = self._link.next_due()
                    self._wake.wait(IDLE_WAIT_S if next_due is None
                                    else min(IDLE_WAIT_S, max(0.0, next_due - now)))
                    continue
            for data in due:
                self._pub.publish(data)  # raw bytes: rclpy publishes them as they are

    def _publish_diagnostics(self) -> None:
        counters = self._link.counters
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=status_name(self.get_fully_qualified_name(), STATUS_LINK),
            message=self._link.faults.describe(), hardware_id='ipc_lmi',
            values=key_values({'received': counters.received, 'dropped': counters.dropped,
                               'duplicated': counters.duplicated,
                               'reordered': counters.reordered,
                               'delivered': counters.delivered}))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def main(args: list[str] | None = None) -> int:
    """Run the relay until SIGINT or SIGTERM; exit 1 on a bad configuration."""
    return run_node(NODE_NAME, args, RelayNode,
                    run=lambda node: spin_node(node, start=node.start), close=RelayNode.stop,
                    consequence='relaying nothing')
