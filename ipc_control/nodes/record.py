"""
The ``record`` executable: raw subscriptions into a rosbag2 bag, and ``record recover DIR``.

Usage::

    record [--output DIR] [--storage mcap|sqlite3] [--clock] [TOPIC ...] [--ros-args ...]
    record recover DIR

Default topics: everything the analysis uses: joint_states, motor_voltage, gain,
/diagnostics, controller/command_info and disturbance, and what a viewer replays:
robot_description and robot_markers (and /clock with --clock).
Receive timestamps are this node's clock: wall time by default (the middleware's arrival stamp
of each message, on the same system clock), sim time with ``--ros-args -p use_sim_time:=true``
(the node clock at the callback). The bag is flushed every 0.5 s, so a SIGKILL loses at
most the messages of the last 0.5 s; SIGINT or SIGTERM closes the bag with every message.
A bag that cannot be written (a full disk, a name the file system refuses, a folder that
cannot be created) ends the node with one FATAL line and exit 1 (docs/recording.md); what was
flushed before stays readable with ``record recover``.
"""
from __future__ import annotations

import argparse
from datetime import datetime
import functools
import sys
from typing import Any, Sequence

from ipc_control.bag.recovery import recover
from ipc_control.bag.writer import BagRecorder, FLUSH_PERIOD_S, qos_from_values, STORAGES
from ipc_lmi.contract import (
    basename as _basename, CLOCK_TOPIC, COMMAND_INFO_TOPIC, CONTROLLER_NODE, DIAGNOSTICS_TOPIC,
    DISTURBANCE_TOPIC, GAIN_TOPIC, JOINT_STATES_TOPIC, MARKERS_TOPIC, MOTOR_VOLTAGE_TOPIC,
    RECORD_DEPTH, RECORD_NODE, ROBOT_DESCRIPTION_TOPIC, TOPIC_TYPES)
from ipc_lmi.errors import BagError
from ipc_lmi.ros.parameter_services import ParameterServices
from ipc_lmi.ros.runner import run_node, spin_until_signal
from ipc_lmi.ros.wire import (
    LATCHED_QOS, message_class, RECORD_BEST_EFFORT_QOS, RECORD_STREAM_QOS, ROBOT_DESCRIPTION_QOS)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

# The controller's private ~/command_info, relative to the recorder's namespace like the rest.
CONTROLLER_COMMAND_INFO = f'{CONTROLLER_NODE}/{_basename(COMMAND_INFO_TOPIC)}'
# Everything the analysis uses: states, commands, gains, diagnostics, the controller's
# per-command records (set-point, gain version, the state each command answered) and pushes.
DEFAULT_TOPICS = (JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, GAIN_TOPIC, DIAGNOSTICS_TOPIC,
                  CONTROLLER_COMMAND_INFO, DISTURBANCE_TOPIC, ROBOT_DESCRIPTION_TOPIC,
                  MARKERS_TOPIC)
# Types of the project's topics, by the last component of the topic name, so each is
# subscribed at once (before its publisher exists) and loses nothing of its start.
KNOWN_TYPES = {_basename(topic): TOPIC_TYPES[topic] for topic in (
    JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC, GAIN_TOPIC, DIAGNOSTICS_TOPIC, CLOCK_TOPIC,
    DISTURBANCE_TOPIC, COMMAND_INFO_TOPIC, ROBOT_DESCRIPTION_TOPIC, MARKERS_TOPIC)}
STREAM_DEPTH = RECORD_DEPTH
# The gain and the URDF are latched (contract): match them, or a late recorder misses them.
DEFAULT_QOS = {_basename(GAIN_TOPIC): LATCHED_QOS,
               _basename(ROBOT_DESCRIPTION_TOPIC): ROBOT_DESCRIPTION_QOS,
               _basename(CLOCK_TOPIC): RECORD_BEST_EFFORT_QOS}
DISCOVERY_PERIOD_S = 0.5


def default_output() -> str:
    """Name a new bag like ros2 bag does: rosbag2_YYYY_MM_DD-HH_MM_SS."""
    return datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


class RecordNode(Node):
    """Subscribes raw to the requested topics and hands every message to a BagRecorder."""

    def __init__(self, recorder: BagRecorder, topics: Sequence[str]) -> None:
        super().__init__(RECORD_NODE, start_parameter_services=False)
        self._parameter_services = ParameterServices(self)
        self._recorder = recorder
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._pending: dict[str, str | None] = {}
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        # The first write that failed; the node stops spinning and raises it (never from a
        # callback: an exception out of the executor is a traceback).
        self.failure: BagError | None = None
        for topic in topics:
            resolved = self.resolve_topic_name(topic)
            self._pending[resolved] = KNOWN_TYPES.get(_basename(resolved))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discover()
        self.create_timer(DISCOVERY_PERIOD_S, self._discover, clock=steady)
        self.create_timer(FLUSH_PERIOD_S, self._flush, clock=steady)

    def _flush(self) -> None:
        if self.failure is None:
            try:
                self._recorder.flush()
            except BagError as err:
                self.failure = err

    def spin(self) -> None:
        """Spin until a signal or a failed write; raise the failure outside the executor."""
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        spin_until_signal(executor, until=lambda: self.failure is not None)
        if self.failure is not None:
            raise self.failure

    @property
    def clock_description(self) -> str:
        """Say what the receive timestamps are, for the bag's custom_data."""
        return ('sim time (node clock at the callback)' if self._sim_time
                else 'wall time (middleware arrival stamp)')

    @property
    def topics(self) -> list[str]:
        """Return the resolved names of every requested topic, subscribed or still pending."""
        return sorted([*self._pending, *self._subscriptions_by_topic])

    def _discover(self) -> None:
        """Subscribe to each pending topic once its type is known (table or ROS graph)."""
        if not self._pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic, msgtype in list(self._pending.items()):
            if msgtype is None and topic in graph:
                if len(graph[topic]) != 1:
                    self.get_logger().warn(f'{topic} has several types {graph[topic]}; skipped')
                    del self._pending[topic]
                    continue
                msgtype = graph[topic][0]
            if msgtype is not None:
                self._subscribe(topic, msgtype)
                del self._pending[topic]

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            self._recorder.type_hash(msgtype)
            cls = message_class(msgtype)
        except (BagError, ValueError) as err:
            self.get_logger().error(f'cannot record {topic} ({msgtype}): {err}')
            return
        qos = self._qos_for(topic)

        def incompatible_qos(info: Any, t: str = topic) -> None:
            self.get_logger().warn(
                f'{t}: a publisher offers QoS incompatible with {qos} (policy '
                f'{info.last_policy_kind}); its messages are not recorded')

        events = SubscriptionEventCallbacks(incompatible_qos=incompatible_qos)
        self._subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, functools.partial(self._on_message, topic, msgtype), qos,
            event_callbacks=events, raw=True)

    def _qos_for(self, topic: str) -> QoSProfile:
        """Match the publishers already there (like ros2 bag), else the topic's named profile."""
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        if not offered:
            return DEFAULT_QOS.get(_basename(topic), RECORD_STREAM_QOS)
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1 if latched else STREAM_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))

    def _offered_qos(self, topic: str, msgtype: str) -> list[Any]:
        """Offered QoS of the topic's publishers, as rosbag2 stores them; warn on a hash clash."""
        profiles = []
        expected = self._recorder.type_hash(msgtype)
        for info in self.get_publishers_info_by_topic(topic):
            q = info.qos_profile
            profiles.append(qos_from_values(
                q.history.value, q.depth, q.reliability.value, q.durability.value,
                q.deadline.nanoseconds, q.lifespan.nanoseconds, q.liveliness.value,
                q.liveliness_lease_duration.nanoseconds, q.avoid_ros_namespace_conventions))
            offered_hash = str(info.topic_type_hash)
            if offered_hash.startswith('RIHS01_') and offered_hash != expected:
                self.get_logger().warn(f'{topic}: publisher type hash {offered_hash} differs '
                                       f'from the Jazzy definition {expected}')
        return profiles

    def finish(self) -> None:
        """Close the bag (every message written) and print what it holds; BagError if not."""
        recorder = self._recorder
        if not recorder.is_open:
            return
        recorder.close()
        counts = ', '.join(f'{topic} {count}' for topic, count in sorted(recorder.counts.items()))
        total = sum(recorder.counts.values())
        print(f'record: {recorder.path}: {total} messages: {counts or "none"}', flush=True)

    def _on_message(self, topic: str, msgtype: str, data: bytes, info: dict[str, Any]) -> None:
        # Wall time: the middleware's arrival stamp (the same system clock as the node's, but
        # not delayed by the executor serving other subscriptions first). Sim time: the node
        # clock now, which /clock drives.
        if self.failure is not None:
            return
        stamp = info.get('received_timestamp') if not self._sim_time else None
        if not stamp:
            stamp = self.get_clock().now().nanoseconds
        try:
            if not self._recorder.has_topic(topic):
                self._recorder.add_topic(topic, msgtype, self._offered_qos(topic, msgtype))
            self._recorder.write(topic, stamp, data)
        except BagError as err:
            self.failure = err


def _record_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='record', description='Record topics into a rosbag2 bag (metadata v9). '
        '"record recover DIR" makes the bag of a killed recorder readable.')
    parser.add_argument('--output', '-o', help='new bag directory (default rosbag2_<time>)')
    parser.add_argument('--storage', '-s', choices=sorted(STORAGES), default='mcap',
                        help='storage format (default mcap, like Jazzy)')
    parser.add_argument('--clock', action='store_true', help='also record /clock')
    parser.add_argument('topics', nargs='*',
                        help=f'topics (default: {" ".join(DEFAULT_TOPICS)})')
    return parser


def _recover_main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog='record recover',
                                     description='Make the bag of a killed recorder readable.')
    parser.add_argument('bag', help='bag directory')
    args = parser.parse_args(argv)
    try:
        result = recover(args.bag)
    except BagError as err:
        print(f'record recover: error: {err}', file=sys.stderr)
        return 1
    if result.nothing_to_do:
        print(f'{result.path}: the bag opens already; nothing to recover')
    for action in result.actions:
        print(f'{result.path}: {action}')
    counts = ', '.join(f'{topic} {count}' for topic, count in sorted(result.topics.items()))
    print(f'{result.path}: {result.message_count} messages readable: {counts}')
    return 0


def _record_main(argv: Sequence[str], ros_args: Sequence[str]) -> int:
    args = _record_parser().parse_args(argv)
    topics = list(args.topics or DEFAULT_TOPICS)
    if args.clock and CLOCK_TOPIC not in topics:
        topics.append(CLOCK_TOPIC)
    output = args.output or default_output()

    def make_node() -> RecordNode:
        recorder = BagRecorder(output, args.storage, {'recorder': 'ipc_lmi record'})
        node = RecordNode(recorder, topics)
        try:
            recorder.set_custom_data('receive_clock', node.clock_description)
            recorder.create()
        except BaseException:
            node.destroy_node()
            raise
        print(f'record: recording {", ".join(node.topics)} to {output} ({args.storage}; '
              f'receive timestamps: {node.clock_description})', flush=True)
        return node

    # A bag that cannot be finished is an error (exit 1), not a clean stop.
    return run_node(RECORD_NODE, ros_args, make_node, run=RecordNode.spin,
                    close=RecordNode.finish)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``record``: record topics, or ``record recover DIR``."""
    argv = list(sys.argv if args is None else args)
    plain = remove_ros_args(argv)[1:]
    if plain[:1] == ['recover']:
        return _recover_main(plain[1:])
    return _record_main(plain, argv)


if __name__ == '__main__':
    sys.exit(main())
