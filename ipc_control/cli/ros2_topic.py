"""
``ros2 topic list|echo|hz|pub`` of the stand-in: ros2topic's verbs, their output and exits.

Each verb follows ros2topic's (Jazzy) code path: the same defaults (echo subscribes with the
sensor-data profile, then asks for RELIABLE / TRANSIENT_LOCAL when every publisher offers it;
hz keeps a 10000-interval window; pub waits for its matching subscriptions, then publishes),
the same lines, and the same exit: 1 with one line on stderr for a refusal, 2 when Ctrl-C
ends a verb that runs until then (ros2cli returns ``signal.SIGINT``).
"""
from __future__ import annotations

import argparse
import signal
import time
from typing import Any, Sequence

from ipc_control.cli.ros2_graph import (
    cli_node, discover, message_class, message_to_yaml, NODE_WAIT_MIN_S, set_fields, spin,
    SPIN_STEP_S, StandInError, TRUNCATE_LENGTH)
from ipc_control.cli.topic_rate import DEFAULT_WINDOW, RateWindow
from ipc_lmi.arguments import (
    integer_at_least, non_negative_int, positive_float, positive_int)
from ipc_lmi.exit_status import EXIT_DONE
import yaml

PUB_WAIT_STEP_S = 0.1   # ros2 topic pub checks its matches every 0.1 s, says so every 1 s
EXIT_SIGINT = int(signal.SIGINT)   # what ros2cli returns when Ctrl-C ends a verb (2)


def _type_of(node: Any, topic: str) -> str | None:
    types = dict(node.get_topic_names_and_types()).get(node.resolve_topic_name(topic))
    return types[0] if types else None


def _until_interrupted(node: Any, done: Any = lambda: False) -> int:
    """Spin until ``done()`` or Ctrl-C (ros2cli's exit status then: 2)."""
    from rclpy.executors import ExternalShutdownException
    try:
        while not done():
            spin(node, lambda: False, SPIN_STEP_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_SIGINT
    except RuntimeError:
        # rclpy's SIGINT handler shuts the context down at any moment, also while a wait set
        # is in use: rcl then raises "context is not valid" (an RCLError, seen once in a
        # fresh-clone suite run). That is the Ctrl-C, not a failure.
        if node.context.ok():
            raise
        return EXIT_SIGINT
    return EXIT_DONE


def topic_list(args: argparse.Namespace) -> int:
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
    with cli_node() as node:
        discover(node, args.spin_time)
        topics = [(name, types) for name, types in node.get_topic_names_and_types()
                  if args.include_hidden_topics or not topic_or_service_is_hidden(name)]
    if args.count_topics:
        print(len(topics))
    for name, types in ([] if args.count_topics else topics):
        print(f'{name} [{", ".join(types)}]' if args.show_types else name)
    return EXIT_DONE


def _echo_qos(node: Any, topic: str) -> Any:
    """ros2topic echo's choose_qos: sensor data, made to match every publisher."""
    from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, ReliabilityPolicy
    from rclpy.qos import QoSProfile
    sensor = qos_profile_sensor_data
    qos = QoSProfile(history=sensor.history, depth=sensor.depth,
                     reliability=sensor.reliability, durability=sensor.durability)
    publishers = node.get_publishers_info_by_topic(topic)
    if not publishers:
        return qos
    reliable = sum(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = sum(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  for p in publishers)
    if reliable == len(publishers):
        qos.reliability = ReliabilityPolicy.RELIABLE
    else:
        if reliable:
            print('Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. '
                  'Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all '
                  'publishers')
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if latched == len(publishers):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        if latched:
            print('Some, but not all, publishers are offering '
                  'QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling back to '
                  'QoSDurabilityPolicy.VOLATILE as it will connect to all publishers')
        qos.durability = DurabilityPolicy.VOLATILE
    return qos


def topic_echo(args: argparse.Namespace) -> int:
    field = None if args.field is None else [f for f in args.field.split('.') if f]
    if field is not None and not field:
        raise StandInError(f"Invalid field value '{args.field}'")
    truncate = None if args.full_length else args.truncate_length
    with cli_node() as node:
        # A named topic is looked for as long as a named node (ros2_graph.wait_for_node), and
        # until a publisher of it is known: a subscriber alone names the type, but the QoS is
        # chosen from the publishers, and a volatile reader never gets a latched message (CI:
        # the controller's /gain reader was discovered first, 'topic echo /gain' printed
        # nothing in 12 s). A topic with no publisher yet falls back to the defaults.
        resolved = node.resolve_topic_name(args.topic_name)
        discover(node, max(args.spin_time, NODE_WAIT_MIN_S), lambda: (
            args.message_type or _type_of(node, args.topic_name)) and node.count_publishers(
                resolved))
        type_name = args.message_type or _type_of(node, args.topic_name)
        if type_name is None:
            raise StandInError('Could not determine the type for the passed topic')
        received: list[Any] = []
        failure: list[str] = []

        def show(msg: Any) -> None:
            if args.once and received:
                return   # more came in the same spin: --once prints the first only
            for name in field or []:
                try:
                    msg = getattr(msg, name)
                except AttributeError as err:
                    failure.append(f"Invalid field '{'.'.join(field or [])}': {err}")
                    return
            received.append(msg)
            if hasattr(msg, 'get_fields_and_field_types'):
                print(message_to_yaml(msg, truncate), end='---\n', flush=True)
            else:
                print(msg, end='\n---\n', flush=True)

        node.create_subscription(message_class(type_name), args.topic_name, show,
                                 _echo_qos(node, resolved))
        end = None if args.timeout is None else time.monotonic() + args.timeout
        status = _until_interrupted(node, lambda: bool(
            failure or (args.once and received) or (end is not None and time.monotonic() > end)))
    if failure:
        raise StandInError(failure[0])
    return status


def topic_hz(args: argparse.Namespace) -> int:
    from rclpy.qos import qos_profile_sensor_data
    with cli_node() as node:
        discover(node, args.spin_time, lambda: _type_of(node, args.topic_name))
        # ros2topic waits for the topic to appear (get_msg_class(blocking=True)).
        status = _until_interrupted(node, lambda: _type_of(node, args.topic_name) is not None)
        if status != EXIT_DONE:
            return status
        rate = RateWindow(args.window_size)
        type_name = str(_type_of(node, args.topic_name))
        node.create_subscription(message_class(type_name),
                                 args.topic_name,
                                 lambda _: rate.add(node.get_clock().now().nanoseconds),
                                 qos_profile_sensor_data)

        def report() -> bool:
            line = rate.report()
            if line is not None:
                print(line, flush=True)
            return False
        return _until_interrupted(node, report)


def topic_pub(args: argparse.Namespace) -> int:
    times = 1 if args.once else args.times
    wait_for = args.wait_matching_subscriptions
    wait_for = int(times != 0) if wait_for is None else wait_for
    with cli_node() as node:
        discover(node, args.spin_time)
        msg_type = message_class(args.message_type)
        try:
            values = yaml.safe_load(args.values)
        except yaml.YAMLError as err:
            raise StandInError(f'The passed value needs to be a dictionary in YAML format: '
                               f'{err}') from err
        if not isinstance(values, dict):
            raise StandInError('The passed value needs to be a dictionary in YAML format')
        from rclpy.qos import QoSProfile
        publisher = node.create_publisher(msg_type, args.topic_name, QoSProfile(depth=10))
        if wait_for == 0 and args.max_wait_time_secs is not None:
            raise StandInError('--max-wait-time-secs option is only effective with '
                               '--wait-matching-subscriptions, --once or --times')
        checks, waited = 0, 0.0
        while publisher.get_subscription_count() < wait_for:
            if checks % 10 == 0:
                print(f'Waiting for at least {wait_for} matching subscription(s)...', flush=True)
            if args.max_wait_time_secs is not None and args.max_wait_time_secs <= waited:
                raise StandInError(
                    f'Timed out waiting for subscribers: Expected {wait_for} subcribers but '
                    f'only got {publisher.get_subscription_count()} subscribers')
            checks += 1
            time.sleep(PUB_WAIT_STEP_S)
            waited += PUB_WAIT_STEP_S
        msg = msg_type()
        try:
            set_fields(msg, values)
        except StandInError as err:
            raise StandInError(f'Failed to populate field: {err}') from err
        print('publisher: beginning loop', flush=True)
        count = 0

        def publish() -> bool:
            nonlocal count
            count += 1
            if args.print and count % args.print == 0:
                print('publishing #%d: %r\n' % (count, msg), flush=True)
            publisher.publish(msg)
            return times != 0 and count >= times

        if not publish():
            from rclpy.executors import ExternalShutdownException
            try:
                while not publish():
                    time.sleep(1.0 / args.rate)
            except (KeyboardInterrupt, ExternalShutdownException):
                return EXIT_SIGINT
        time.sleep(args.keep_alive)   # let the message reach the wire before the node goes
        return EXIT_DONE


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='ros2 topic')
    verbs = parser.add_subparsers(dest='verb', required=True)
    listing = verbs.add_parser('list', help='Output a list of available topics')
    listing.add_argument('-t', '--show-types', action='store_true')
    listing.add_argument('-c', '--count-topics', action='store_true')
    listing.add_argument('--include-hidden-topics', action='store_true')
    echo = verbs.add_parser('echo', help='Output messages from a topic')
    echo.add_argument('topic_name')
    echo.add_argument('message_type', nargs='?')
    echo.add_argument('--field', default=None)
    echo.add_argument('--full-length', '-f', action='store_true')
    echo.add_argument('--truncate-length', '-l', type=non_negative_int,
                      default=TRUNCATE_LENGTH)
    echo.add_argument('--once', action='store_true')
    echo.add_argument('--timeout', type=positive_float, default=None)
    hz = verbs.add_parser('hz', help='Print the average publishing rate to screen')
    hz.add_argument('topic_name')
    hz.add_argument('--window', '-w', dest='window_size', type=positive_int,
                    default=DEFAULT_WINDOW)
    pub = verbs.add_parser('pub', help='Publish a message to a topic')
    pub.add_argument('topic_name')
    pub.add_argument('message_type')
    pub.add_argument('values', nargs='?', default='{}')
    pub.add_argument('-r', '--rate', type=positive_float, default=1.0)
    pub.add_argument('-p', '--print', type=integer_at_least(-1), default=1)   # -1: silent
    once = pub.add_mutually_exclusive_group()
    once.add_argument('-1', '--once', action='store_true')
    once.add_argument('-t', '--times', type=non_negative_int, default=0)
    pub.add_argument('-w', '--wait-matching-subscriptions', type=non_negative_int,
                     default=None)
    pub.add_argument('--max-wait-time-secs', type=positive_float, default=None)
    pub.add_argument('--keep-alive', type=positive_float, default=0.1)
    for verb in (listing, echo, hz, pub):
        verb.add_argument('--spin-time', type=positive_float, default=0.5,
                          help='Spin time in seconds to wait for discovery')
    return parser


VERBS = {'list': topic_list, 'echo': topic_echo, 'hz': topic_hz, 'pub': topic_pub}


def topic_command(argv: Sequence[str]) -> int:
    """Run ``ros2 topic VERB ...`` (inside ``ros2``'s own run_command)."""
    args = _parser().parse_args(list(argv))
    return VERBS[args.verb](args)
