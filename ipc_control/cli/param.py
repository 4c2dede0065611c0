"""
``param``: set, get and list ROS parameters of a running node, like ``ros2 param``.

The ``ros2`` command line is not on PyPI, so this environment lacks ``ros2 param``; this tool
calls the same services (SetParameters, GetParameters, ListParameters) and parses values the
same way (YAML: ``1`` is an integer, ``1.0`` a double, ``[1.0, 2.0]`` a double array).
``env.sh`` maps ``ros2 param ...`` to it when no ``ros2`` command exists::

    param set /gain_service q "[400.0, 1.0, 2000.0, 1.0]"
    param get /controller x_ref
    param list /gain_service

Like ``ros2 param set`` it prints the node's reason when a value is refused; unlike it, the
exit status is then 1, so scripts can tell.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

from ipc_lmi.arguments import positive_float
from ipc_lmi.errors import ConfigError, NodeTimeoutError
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
import yaml

DEFAULT_TIMEOUT = 10.0  # s wall: finding the node's services, then each call


def parse_value(text: str) -> Any:
    """Parse a value as ``ros2 param set`` does (YAML), refusing what ROS cannot hold."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as err:
        problem = getattr(err, 'problem', None) or 'not valid YAML'
        raise ConfigError(f'cannot parse {text!r} as a value: {problem}') from err
    if isinstance(value, list) and len({type(v) for v in value}) > 1:
        raise ConfigError(f'{text!r} mixes types; write every entry alike (e.g. 1.0, not 1)')
    if value is None or isinstance(value, dict):
        raise ConfigError(f'{text!r} is not a bool, number, string or array of them')
    return value


def _call(node: Node, future: Any, timeout: float) -> Any:
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done() or future.result() is None:
        raise NodeTimeoutError('the node did not answer')
    return future.result()


def run(args: argparse.Namespace, node: Node) -> int:
    client = AsyncParameterClient(node, args.node)
    if not client.wait_for_services(timeout_sec=args.timeout):
        print(f'Node not found: {args.node}', file=sys.stderr)
        return 1
    if args.verb == 'set':
        try:
            value = parse_value(args.value)
        except ConfigError as err:
            print(f'Setting parameter failed: {err}', file=sys.stderr)
            return 1
        result = _call(node, client.set_parameters([Parameter(args.name, value=value)]),
                       args.timeout)
        outcome = result.results[0]
        if outcome.successful:
            print('Set parameter successful')
            return 0
        print(f'Setting parameter failed: {outcome.reason}', file=sys.stderr)
        return 1
    if args.verb == 'get':
        result = _call(node, client.get_parameters([args.name]), args.timeout)
        value = parameter_value_to_python(result.values[0])
        if hasattr(value, 'tolist'):
            value = value.tolist()
        print(f'Parameter value is: {value}' if value is not None
              else f'Parameter not set: {args.name}')
        return 0 if value is not None else 1
    result = _call(node, client.list_parameters(), args.timeout)
    for name in sorted(result.result.names):
        print(f'  {name}')
    return 0


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='param', description='Set, get or list parameters '
                                     'of a running node (what `ros2 param` does).')
    parser.add_argument('--timeout', type=positive_float, default=DEFAULT_TIMEOUT,
                        help='seconds to wait for the node (default %(default)s)')
    verbs = parser.add_subparsers(dest='verb', required=True)
    set_verb = verbs.add_parser('set', help='set one parameter')
    set_verb.add_argument('node')
    set_verb.add_argument('name')
    set_verb.add_argument('value', help='YAML: 1.0 is a double, 1 an integer, [1.0, 2.0] an array')
    get_verb = verbs.add_parser('get', help='print one parameter')
    get_verb.add_argument('node')
    get_verb.add_argument('name')
    list_verb = verbs.add_parser('list', help="list a node's parameters")
    list_verb.add_argument('node')
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    rclpy.init()
    node = rclpy.create_node('ipc_lmi_param_cli')
    try:
        return run(args, node)
    except NodeTimeoutError as err:
        print(f'{args.node}: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `param list NODE | head`
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
