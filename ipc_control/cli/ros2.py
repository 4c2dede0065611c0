"""
The ``ros2`` stand-in of ``env.sh``: the commands the README asks for, without ros2cli.

The ``ros2`` command line is not on PyPI; ``env.sh`` defines a shell function ``ros2`` that
runs this module when no real ``ros2`` is on the PATH. It covers what a user of this package
does, with the first lines Jazzy's ros2cli prints (checked against its sources):

* ``ros2 run ipc_lmi EXE [ARGS]``: the package's executables (this process becomes the node);
* ``ros2 param set|get|list|describe|dump|load``: the ``param`` tool;
* ``ros2 service call SERVICE std_srvs/srv/Trigger``: e.g. ``/plant/reset``;
* ``ros2 topic pub --once TOPIC TYPE VALUES``: e.g. a push on ``disturbance``;
* ``ros2 topic echo --once TOPIC [TYPE]``.

Anything else is answered with one line saying what is available.
"""
from __future__ import annotations

import argparse
import importlib
import os
from pathlib import Path
import sys
from typing import Any, Sequence

from ipc_lmi.arguments import positive_float
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
import yaml

PACKAGE = 'ipc_lmi'
AVAILABLE = ('ros2 stand-in (env.sh; the ros2 CLI is not installed): available are '
             '`ros2 run ipc_lmi EXE`, `ros2 param set|get|list|describe|dump|load`, '
             '`ros2 service call SERVICE std_srvs/srv/Trigger`, '
             '`ros2 topic pub --once TOPIC TYPE VALUES`, `ros2 topic echo --once TOPIC`')
TRIGGER_TYPES = ('std_srvs/srv/Trigger', 'std_srvs/Trigger')
WAIT_S = 10.0            # wall s to wait for a service, a topic or a subscriber
PUB_KEEP_ALIVE_S = 0.1   # ros2 topic pub's default --keep-alive
SPIN_STEP_S = 0.05       # the longest one wait for callbacks blocks before a check


class StandInError(IpcLmiError, RuntimeError):
    """A failure the stand-in reports in one line on stderr (exit 1)."""


def _executables() -> tuple[Path, list[str]]:
    from ament_index_python.packages import get_package_prefix
    folder = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and os.access(p, os.X_OK))
    return folder, names


def run(argv: Sequence[str]) -> int:
    """``ros2 run PACKAGE EXE [ARGS]``: replace this process with the executable."""
    if len(argv) < 2:
        raise StandInError('usage: ros2 run ipc_lmi EXE [ARGS]')
    package, name, *args = argv
    if package != PACKAGE:
        raise StandInError(f"Package '{package}' not found (this stand-in runs {PACKAGE} only)")
    folder, names = _executables()
    if name not in names:
        raise StandInError(f"No executable found: {name!r} is not one of {PACKAGE}'s "
                           f'executables: {", ".join(names)}')
    path = folder / name
    os.execv(str(path), [str(path), *args])
    return EXIT_FAILED  # not reached: execv replaces the process or raises OSError


def message_class(type_name: str, kind: str = 'msg') -> Any:
    """Import ``package/msg/Type`` (or ``package/Type``) and return the class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or parts[1] != kind:
        raise StandInError(f"The passed {kind} type '{type_name}' is invalid")
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as err:
        raise StandInError(f"The passed {kind} type '{type_name}' is invalid") from err


def set_fields(msg: Any, values: Any, path: str = '') -> None:
    """Set the fields of ``msg`` from a mapping, recursively (like rosidl_runtime_py)."""
    if values is None:
        return
    if not isinstance(values, dict):
        raise StandInError(f'values of {path or "the message"} must be a mapping, '
                           f'got {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise StandInError(f"{type(msg).__name__} has no field '{name}' "
                               f'(fields: {", ".join(fields)})')
        current = getattr(msg, name)
        if hasattr(current, 'get_fields_and_field_types'):
            set_fields(current, value, f'{path}{name}.')
            continue
        if isinstance(current, float) and isinstance(value, int):
            value = float(value)
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as err:
            raise StandInError(f'{path}{name}: cannot set {value!r}: {err}') from err


def to_plain(msg: Any) -> Any:
    """Return a message as nested dicts and lists, in field order (for YAML)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [to_plain(item) for item in msg]
    return msg


def _init_node(name: str) -> Any:
    from ipc_lmi.ros.runner import init_ros
    import rclpy
    init_ros()
    return rclpy.create_node(f'{name}_{os.getpid()}')


def _shutdown(node: Any) -> None:
    import rclpy
    node.destroy_node()
    rclpy.try_shutdown()


def _spin_until(node: Any, predicate: Any, timeout: float) -> bool:
    from ipc_lmi.ros.runner import spin_until
    return spin_until(node, predicate, timeout, step=SPIN_STEP_S)


def service_call(argv: Sequence[str]) -> int:
    """``ros2 service call SERVICE std_srvs/srv/Trigger``: print request and response."""
    if len(argv) < 2 or argv[1] not in TRIGGER_TYPES:
        raise StandInError('this stand-in calls std_srvs/srv/Trigger services only, e.g. '
                           '`ros2 service call /plant/reset std_srvs/srv/Trigger`')
    from std_srvs.srv import Trigger
    node = _init_node('ros2_service_call')
    try:
        client = node.create_client(Trigger, argv[0])
        if not client.service_is_ready():
            print('waiting for service to become available...')
            if not client.wait_for_service(timeout_sec=WAIT_S):
                raise StandInError(f'service {argv[0]} not available after {WAIT_S:g} s')
        request = Trigger.Request()
        print(f'requester: making request: {request!r}\n')
        future = client.call_async(request)
        if not _spin_until(node, future.done, WAIT_S) or future.result() is None:
            raise StandInError(f'service {argv[0]} did not answer')
        print(f'response:\n{future.result()!r}\n')
        return EXIT_DONE
    finally:
        _shutdown(node)


def _echo_qos(node: Any, topic: str) -> Any:
    """Return a QoS that matches the publishers (latched ones are read from the start)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    publishers = node.get_publishers_info_by_topic(topic)
    qos = QoSProfile(depth=10)
    if publishers and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for p in publishers):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in publishers):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def topic_echo(args: argparse.Namespace) -> int:
    """``ros2 topic echo --once TOPIC [TYPE]``: print one message as YAML and ``---``."""
    node = _init_node('ros2_topic_echo')
    try:
        topic = node.resolve_topic_name(args.topic)

        def topic_type() -> str | None:
            types = dict(node.get_topic_names_and_types()).get(topic)
            return types[0] if types else None

        type_name = args.type or (topic_type() if _spin_until(node, topic_type, WAIT_S)
                                  else None)
        if type_name is None:
            raise StandInError(f'Could not determine the type for the passed topic {topic}')
        received: list[Any] = []
        node.create_subscription(message_class(type_name), topic, received.append,
                                 _echo_qos(node, topic))
        if not _spin_until(node, lambda: received, WAIT_S if args.timeout is None
                           else args.timeout):
            raise StandInError(f'no message on {topic}')
        print(yaml.dump(to_plain(received[0]), sort_keys=False, default_flow_style=False,
                        allow_unicode=True), end='')
        print('---')
        return EXIT_DONE
    finally:
        _shutdown(node)


def topic_pub(args: argparse.Namespace) -> int:
    """``ros2 topic pub --once TOPIC TYPE VALUES``: publish one message to a subscriber."""
    msg = message_class(args.type)()
    try:
        values = yaml.safe_load(args.values) if args.values else None
    except yaml.YAMLError as err:
        raise StandInError(f'the passed value needs to be a dictionary in YAML format: {err}')
    set_fields(msg, values)
    node = _init_node('ros2_topic_pub')
    try:
        publisher = node.create_publisher(type(msg), args.topic, 10)
        print('publisher: beginning loop')
        if not _spin_until(node, lambda: publisher.get_subscription_count() >= 1, WAIT_S):
            raise StandInError(f'no subscriber on {publisher.topic_name} after {WAIT_S:g} s; '
                               'nothing published')
        publisher.publish(msg)
        print(f'publishing #1: {msg!r}\n')
        _spin_until(node, lambda: False, PUB_KEEP_ALIVE_S)
        return EXIT_DONE
    finally:
        _shutdown(node)


def topic(argv: Sequence[str]) -> int:
    """``ros2 topic pub --once`` and ``ros2 topic echo --once``."""
    parser = argparse.ArgumentParser(prog='ros2 topic')
    verbs = parser.add_subparsers(dest='verb', required=True)
    pub = verbs.add_parser('pub')
    pub.add_argument('--once', '-1', action='store_true', required=True)
    pub.add_argument('topic')
    pub.add_argument('type')
    pub.add_argument('values', nargs='?', default='')
    echo = verbs.add_parser('echo')
    echo.add_argument('--once', action='store_true', required=True)
    echo.add_argument('--timeout', type=positive_float, default=None)
    echo.add_argument('topic')
    echo.add_argument('type', nargs='?', default=None)
    if not argv or argv[0] not in ('pub', 'echo') or '--once' not in argv and '-1' not in argv:
        raise StandInError(AVAILABLE)
    args = parser.parse_args(argv)
    return topic_pub(args) if args.verb == 'pub' else topic_echo(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``ros2 COMMAND ...``; exit 1 with one line for anything unavailable."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command, rest = (argv[0], argv[1:]) if argv else ('', [])

    def body() -> int:
        if command == 'run':
            return run(rest)
        if command == 'param':
            from ipc_control.cli.param import main as param_main
            return param_main(rest)
        if command == 'service' and rest[:1] == ['call']:
            return service_call(rest[1:])
        if command == 'topic':
            return topic(rest)
        raise StandInError(AVAILABLE)
    return run_command('ros2', body, verbatim=True)


if __name__ == '__main__':
    sys.exit(main())
