"""
``param``: ``ros2 param set|get|list|describe|dump|load`` for this environment.

The ``ros2`` command line is not on PyPI, so this environment lacks ``ros2 param``; this tool
calls the same services and prints what Jazzy's ``ros2param`` verbs print (first lines
checked against ros2cli's sources): values are parsed as ros2cli parses them (rclpy's
``get_parameter_value``: YAML, so ``1`` is an integer, ``1.0`` a double, ``[]`` a bool array),
``dump`` writes the YAML ``ros2 param dump`` writes (keyed by the node's full name) and
``load`` sends a file's parameters in one SetParameters call, one line per parameter.
``env.sh`` maps ``ros2 param ...`` to it when no ``ros2`` command exists::

    param set /gain_service q "[400.0, 1.0, 2000.0, 1.0]"
    param get /controller x_ref
    param dump /gain_service > gain_service.yaml
    param load /gain_service gain_service.yaml

As ``ros2 param`` (the stand-in) a refused ``set`` or ``load`` exits 0, as ros2cli does (the
reason is printed); as the ``param`` executable the exit status is 1 then, so scripts can
tell. A node not in the graph is "Node not found" after ``--timeout`` seconds (default 1, as
ros2param) once the graph has stopped changing: with no ros2 daemon holding the graph, each
call discovers it itself (``ros2_graph.discover``).
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Sequence

from ipc_control.cli.ros2_graph import SPIN_TIME_S
from ipc_lmi.arguments import positive_float
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
from ipc_lmi.ros.runner import init_ros
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterDescriptor, ParameterType
import rclpy
from rclpy.node import Node
from rclpy.parameter import (
    get_parameter_value, parameter_dict_from_yaml_file, PARAMETER_SEPARATOR_STRING,
    parameter_value_to_python)
from rclpy.parameter_client import AsyncParameterClient
import yaml

NODE_TIMEOUT = 1.0      # s wall: the node's wait in the graph (ros2param's --timeout)
SERVICE_TIMEOUT = 5.0   # s wall: its parameter services, then each call (as ros2param)

# What ``ros2 param get`` prints before a value of each type (ros2param/verb/get.py).
GET_LABELS = {
    ParameterType.PARAMETER_BOOL: ('Boolean value is:', 'bool_value'),
    ParameterType.PARAMETER_INTEGER: ('Integer value is:', 'integer_value'),
    ParameterType.PARAMETER_DOUBLE: ('Double value is:', 'double_value'),
    ParameterType.PARAMETER_STRING: ('String value is:', 'string_value'),
    ParameterType.PARAMETER_BYTE_ARRAY: ('Byte values are:', 'byte_array_value'),
    ParameterType.PARAMETER_BOOL_ARRAY: ('Boolean values are:', 'bool_array_value'),
    ParameterType.PARAMETER_INTEGER_ARRAY: ('Integer values are:', 'integer_array_value'),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ('Double values are:', 'double_array_value'),
    ParameterType.PARAMETER_STRING_ARRAY: ('String values are:', 'string_array_value'),
}
# ``ros2 param describe`` / ``list --param-type`` names of the types (ros2param/api).
TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: 'not set',
    ParameterType.PARAMETER_BOOL: 'boolean',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'boolean array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
}


class CliError(IpcLmiError, RuntimeError):
    """A failure ``ros2 param`` reports in one line on stderr (exit 1)."""


def absolute_name(node_name: str) -> str:
    """Return the node name with a leading slash, as ros2cli's get_absolute_node_name does."""
    return node_name if node_name.startswith('/') else '/' + node_name


def _graph_nodes(node: Node, spin_time: float) -> list[Any]:
    from ipc_control.cli.ros2_graph import discover, node_names
    discover(node, spin_time)
    return sorted(node_names(node))


def _call(node: Node, future: Any, timeout: float) -> Any:
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done() or future.result() is None:
        raise CliError('the node did not answer')
    return future.result()


def _print_result(prefix: str, successful: bool, reason: str) -> None:
    line = prefix + (f': {reason}' if reason else '')
    print(line, file=sys.stdout if successful else sys.stderr)


def _dump(node: Node, client: AsyncParameterClient, node_name: str, timeout: float) -> str:
    names = sorted(_call(node, client.list_parameters(), timeout).result.names)
    values = _call(node, client.get_parameters(names), timeout).values
    if len(values) != len(names):
        raise CliError(f"Exception while calling service of node '{node_name}'")
    parameters: dict[str, Any] = {}
    for name, value in zip(names, values):
        # ros2param's insert_dict: 'a.b' is nested under 'a'.
        *groups, leaf = name.split(PARAMETER_SEPARATOR_STRING)
        target = parameters
        for group in groups:
            target = target.setdefault(group, {})
        target[leaf] = parameter_value_to_python(value)
    return yaml.dump({node_name: {'ros__parameters': parameters}}, default_flow_style=False)


def _describe(descriptor: ParameterDescriptor) -> list[str]:
    lines = [f'Parameter name: {descriptor.name}',
             f'  Type: {TYPE_NAMES.get(descriptor.type, descriptor.type)}']
    if descriptor.description:
        lines.append(f'  Description: {descriptor.description}')
    lines.append('  Constraints:')
    if descriptor.read_only:
        lines.append('    Read only: true')
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if ranges:
        lines += [f'    Min value: {ranges[0].from_value}',
                  f'    Max value: {ranges[0].to_value}']
        if ranges[0].step:
            lines.append(f'    Step: {ranges[0].step}')
    if descriptor.additional_constraints:
        lines.append(f'    Additional constraints: {descriptor.additional_constraints}')
    return lines


def _value_text(value: Any) -> Any:
    """Return what ``ros2 param get`` prints of a value (integer and double arrays as lists)."""
    label, field = GET_LABELS[value.type]
    shown = getattr(value, field)
    return label, shown.tolist() if hasattr(shown, 'tolist') else shown


def run(args: argparse.Namespace, node: Node) -> int:
    """Carry out one verb against a running node; return the exit status."""
    if args.verb == 'list' and not args.node:
        return _list_all(args, node)
    from ipc_control.cli.ros2_graph import wait_for_node
    node_name = absolute_name(args.node)
    if not wait_for_node(node, node_name, args.timeout):
        raise CliError('Node not found')
    client = AsyncParameterClient(node, node_name)
    if not client.wait_for_services(timeout_sec=SERVICE_TIMEOUT):
        raise CliError('Wait for service timed out waiting for parameter services for node '
                       f'{node_name}')
    if args.verb == 'set':
        msg = ParameterMsg(name=args.name, value=get_parameter_value(args.value))
        outcome = _call(node, client.set_parameters([msg]), SERVICE_TIMEOUT).results[0]
        _print_result('Set parameter successful' if outcome.successful
                      else 'Setting parameter failed', outcome.successful, outcome.reason)
        return EXIT_DONE if outcome.successful or args.ros2cli else EXIT_FAILED
    if args.verb == 'get':
        values = _call(node, client.get_parameters([args.name]), SERVICE_TIMEOUT).values
        if not values:
            raise CliError('Parameter not set')
        value = values[0]
        if value.type == ParameterType.PARAMETER_NOT_SET:
            print('Parameter not set.')
            return EXIT_DONE
        if value.type not in GET_LABELS:
            raise CliError(f"Unknown parameter type '{value.type}'")
        label, shown = _value_text(value)
        print(shown) if args.hide_type else print(label, shown)
        return EXIT_DONE
    if args.verb == 'list':
        _print_names(node, client, args)
        return EXIT_DONE
    if args.verb == 'describe':
        descriptors = _call(node, client.describe_parameters(args.names), SERVICE_TIMEOUT)
        for descriptor in descriptors.descriptors:
            print('\n'.join(_describe(descriptor)))
        return EXIT_DONE
    if args.verb == 'dump':
        print(_dump(node, client, node_name, SERVICE_TIMEOUT))
        return EXIT_DONE
    return _load(args, node, client)


def _print_names(node: Node, client: AsyncParameterClient, args: argparse.Namespace,
                 heading: str = '') -> None:
    names = sorted(_call(node, client.list_parameters(), SERVICE_TIMEOUT).result.names)
    if heading and names:
        print(heading)
    types = {}
    if args.param_type:
        descriptors = _call(node, client.describe_parameters(names), SERVICE_TIMEOUT)
        types = {d.name: TYPE_NAMES.get(d.type, d.type) for d in descriptors.descriptors}
    for name in names:
        print(f'  {name} (type: {types[name]})' if args.param_type else f'  {name}')


def _list_all(args: argparse.Namespace, node: Node) -> int:
    """``ros2 param list`` with no node: every visible node's, sorted as ros2param sorts."""
    for found in _graph_nodes(node, args.spin_time):
        client = AsyncParameterClient(node, found.full_name)
        if not client.wait_for_services(timeout_sec=SERVICE_TIMEOUT):
            print('Wait for service timed out waiting for parameter services for node '
                  f'{found}')  # sic: ros2param prints the NodeName tuple here
            continue
        _print_names(node, client, args, heading=f'{found.full_name}:')
    return EXIT_DONE


def _load(args: argparse.Namespace, node: Node, client: AsyncParameterClient) -> int:
    try:
        parameters = list(parameter_dict_from_yaml_file(
            args.parameter_file, not args.no_use_wildcard).values())
    except (OSError, RuntimeError, yaml.YAMLError) as err:
        raise CliError(f'cannot load {args.parameter_file}: {err}') from err
    results = _call(node, client.set_parameters(parameters), SERVICE_TIMEOUT).results
    for parameter, outcome in zip(parameters, results):
        verdict = 'successful' if outcome.successful else 'failed'
        _print_result(f'Set parameter {parameter.name} {verdict}', outcome.successful,
                      outcome.reason)
    return EXIT_DONE if args.ros2cli or all(outcome.successful for outcome in results) \
        else EXIT_FAILED


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse the command line: a verb and its arguments, as ``ros2 param`` takes them."""
    parser = argparse.ArgumentParser(prog='param', description='Set, get, list, describe, '
                                     'dump or load parameters of a running node (what `ros2 '
                                     'param` does).')
    wait_help = f'Wait for N seconds until node becomes available (default {NODE_TIMEOUT:g})'
    parser.add_argument('--timeout', type=positive_float, default=NODE_TIMEOUT, metavar='N',
                        help=wait_help)
    verbs = parser.add_subparsers(dest='verb', required=True, metavar='VERB')
    set_verb = verbs.add_parser('set', help='Set parameter')
    set_verb.add_argument('node')
    set_verb.add_argument('name')
    set_verb.add_argument('value', help='YAML: 1.0 is a double, 1 an integer, [1.0, 2.0] an array')
    get_verb = verbs.add_parser('get', help='Get parameter')
    get_verb.add_argument('node')
    get_verb.add_argument('name')
    get_verb.add_argument('--hide-type', action='store_true', help='Hide the type information')
    list_verb = verbs.add_parser('list', help='Output a list of available parameters')
    list_verb.add_argument('node', nargs='?', default='')
    list_verb.add_argument('--param-type', action='store_true',
                           help='Print parameter types with parameter names')
    list_verb.add_argument('--spin-time', type=positive_float, default=SPIN_TIME_S,
                           help='Spin time in seconds to wait for discovery')
    describe_verb = verbs.add_parser(
        'describe', help='Show descriptive information about declared parameters')
    describe_verb.add_argument('node')
    describe_verb.add_argument('names', nargs='+')
    dump_verb = verbs.add_parser(
        'dump', help='Show all of the parameters of a node in a YAML file format')
    dump_verb.add_argument('node')
    load_verb = verbs.add_parser('load', help='Load parameter file for a node')
    load_verb.add_argument('node')
    load_verb.add_argument('parameter_file')
    load_verb.add_argument('--no-use-wildcard', action='store_true',
                           help="Do not load parameters in the '/**' namespace into the node")
    for verb in (set_verb, get_verb, list_verb, describe_verb, dump_verb, load_verb):
        # ros2param takes --timeout after the verb; the global one before it stays.
        verb.add_argument('--timeout', dest='verb_timeout', type=positive_float, default=None,
                          metavar='N', help=wait_help)
    args = parser.parse_args(argv)
    if args.verb_timeout is not None:
        args.timeout = args.verb_timeout
    return args


def main(argv: Sequence[str] | None = None, ros2cli: bool = False) -> int:
    """
    Run one ``param`` verb; exit 1 with one line on stderr if it fails.

    ``ros2cli``: exit as ``ros2 param`` does (0 after a refused set or load).
    """
    args = parse_args(sys.argv[1:] if argv is None else argv)
    args.ros2cli = ros2cli
    init_ros()
    node = rclpy.create_node(f'_ros2cli_{os.getpid()}')
    try:
        return run_command('param', lambda: run(args, node), verbatim=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
