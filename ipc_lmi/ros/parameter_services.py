"""
Parameter plumbing on rclpy's public API.

Descriptors, typed declaration, and the node's parameter services that refuse a malformed
request with a reason instead of dying.
"""
from __future__ import annotations

from collections.abc import Callable

from ipc_lmi.bounded_log import clip, RateLimitedLog
from ipc_lmi.errors import ConfigError
from ipc_lmi.parameters import BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, ParameterSpec, STRING
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ListParametersResult, Parameter as ParameterMsg,
    ParameterDescriptor, ParameterType, SetParametersResult)
from rcl_interfaces.srv import (
    DescribeParameters, GetParameters, GetParameterTypes, ListParameters, SetParameters,
    SetParametersAtomically)
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameters


def descriptor(description: str, read_only: bool = False,
               float_range: tuple[float, float] | None = None,
               integer_range: tuple[int, int] | None = None,
               dynamic_typing: bool = False) -> ParameterDescriptor:
    """Return a ParameterDescriptor with a description (units!), range and read-only flag."""
    desc = ParameterDescriptor(description=description, read_only=read_only,
                               dynamic_typing=dynamic_typing)
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(float_range[0]), to_value=float(float_range[1]), step=0.0)]
    if integer_range is not None:
        desc.integer_range = [IntegerRange(
            from_value=int(integer_range[0]), to_value=int(integer_range[1]), step=0)]
    return desc


# Parameter types a ParameterValue may carry (rcl_interfaces/msg/ParameterType).
_ARRAY_TYPES = frozenset((
    ParameterType.PARAMETER_BYTE_ARRAY, ParameterType.PARAMETER_BOOL_ARRAY,
    ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY,
    ParameterType.PARAMETER_STRING_ARRAY))
_KNOWN_TYPES = frozenset(kind.value for kind in Parameter.Type)


# rclpy's own parameters that every node declares live, whose change is refused here once the
# node runs: why.
START_UP_ONLY = {
    'use_sim_time': 'a live switch would move the loop, its deadlines and the staleness '
                    'checks to another clock under a running robot',
}


class MalformedParameter(ValueError):
    """A parameter of a request that cannot even be read (unknown type, no or unknown name)."""


class ParameterServices:
    """
    The six standard parameter services of ``node``, with rclpy's semantics and no crash.

    They answer as rclpy's own ``ParameterService`` does: ``set_parameters`` gives one result
    per parameter (each set on its own, so a read-only or bad entry is refused with its own
    reason and the others are applied); ``set_parameters_atomically`` is all or nothing; get,
    describe and types answer nothing if any name is undeclared; list filters by prefix and
    depth. Unlike rclpy 7.1 (Jazzy), a malformed entry is answered with a refusal instead of
    ending the node: a ParameterValue type outside rcl_interfaces/msg/ParameterType (rclpy
    raises ValueError in the executor), and an empty or undeclared name (named in the reason;
    rclpy says ``undeclared parameter(s): []`` and lets an empty name through).

    Also, an empty array of any element type is taken as an empty array of the parameter's
    declared array type: ``[]`` has no element type, so ``ros2 param set ... "[]"`` and
    ``ros2 param load`` send it as a bool array, and a params file leaves it without a value.

    Built on rclpy's public API only. Create the node with ``start_parameter_services=False``,
    declare its parameters, then ``ParameterServices(node)``.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self._log = RateLimitedLog(node.get_logger().error)
        node.add_pre_set_parameters_callback(self._type_empty_arrays)
        node.add_on_set_parameters_callback(self._refuse_start_up_only)
        services = (
            (DescribeParameters, 'describe_parameters', self._describe),
            (GetParameters, 'get_parameters', self._get),
            (GetParameterTypes, 'get_parameter_types', self._get_types),
            (ListParameters, 'list_parameters', self._list),
            (SetParameters, 'set_parameters', self._set),
            (SetParametersAtomically, 'set_parameters_atomically', self._set_atomically),
        )
        for srv_type, name, callback in services:
            node.create_service(srv_type, f'~/{name}', callback,
                                qos_profile=qos_profile_parameters)

    # -- what every service shares ----------------------------------------------------------
    def _declared(self, names: list[str]) -> bool:
        return all(self._node.has_parameter(name) for name in names)

    def _parameter(self, msg: ParameterMsg) -> Parameter:
        """Return the Parameter of ``msg``; raise MalformedParameter with a reason."""
        if msg.value.type not in _KNOWN_TYPES:
            raise MalformedParameter(
                f"parameter '{clip(msg.name, 120)}': unknown ParameterValue type {msg.value.type} "
                f'(known: 0..{max(_KNOWN_TYPES)}, rcl_interfaces/msg/ParameterType)')
        if not msg.name:
            raise MalformedParameter('a parameter name must not be empty')
        if not self._node.has_parameter(msg.name):
            raise MalformedParameter(
                f"Invalid access to undeclared parameter(s): ['{clip(msg.name, 120)}'] (node "
                f'{self._node.get_fully_qualified_name()}; `ros2 param list` shows its '
                'parameters)')
        return Parameter.from_parameter_msg(msg)

    def _type_empty_arrays(self, parameters: list[Parameter]) -> list[Parameter]:
        typed = []
        for param in parameters:
            if (param.type_.value in _ARRAY_TYPES and len(param.value) == 0
                    and self._node.has_parameter(param.name)):
                declared = self._node.describe_parameter(param.name).type
                if declared in _ARRAY_TYPES:
                    param = Parameter(param.name, Parameter.Type(declared), [])
            typed.append(param)
        return typed

    def _refuse_start_up_only(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a change (not a re-set to the same value, as a dump loaded back) of these."""
        for param in parameters:
            if (param.name in START_UP_ONLY
                    and param.value != self._node.get_parameter(param.name).value):
                return SetParametersResult(successful=False, reason=(
                    f'{param.name} is start-up only in ipc_lmi nodes (set it with --ros-args '
                    f'-p {param.name}:=...): {START_UP_ONLY[param.name]}'))
        return SetParametersResult(successful=True)

    # -- the services -----------------------------------------------------------------------
    def _set(self, request: SetParameters.Request,
             response: SetParameters.Response) -> SetParameters.Response:
        for msg in request.parameters:
            response.results.append(self._apply(lambda: [self._parameter(msg)], ''))
        return response

    def _set_atomically(self, request: SetParametersAtomically.Request,
                        response: SetParametersAtomically.Response) -> (
            SetParametersAtomically.Response):
        response.result = self._apply(
            lambda: [self._parameter(msg) for msg in request.parameters], '; nothing was set')
        return response

    def _apply(self, parameters: Callable[[], list[Parameter]],
               refused: str) -> SetParametersResult:
        """
        Set the parameters as one; a refusal, never an exception, leaves this service.

        An unexpected exception in a node's callback (a bug, or an input nobody foresaw) is
        answered as a refusal and logged in one bounded line: the node keeps running.
        """
        try:
            return self._node.set_parameters_atomically(parameters())
        except (MalformedParameter, ParameterException) as err:
            return SetParametersResult(successful=False, reason=f'{err}{refused}')
        except Exception as err:    # noqa: B902 - the service boundary: refuse, never die
            reason = clip(f'the request could not be checked ({type(err).__name__}: {err})'
                          f'{refused}')
            self._log('unexpected', f'parameter request refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)

    def _get(self, request: GetParameters.Request,
             response: GetParameters.Response) -> GetParameters.Response:
        if self._declared(request.names):
            response.values = [self._node.get_parameter(name).get_parameter_value()
                               for name in request.names]
        return response

    def _get_types(self, request: GetParameterTypes.Request,
                   response: GetParameterTypes.Response) -> GetParameterTypes.Response:
        if self._declared(request.names):
            response.types = [self._node.get_parameter_type(name) for name in request.names]
        return response

    def _describe(self, request: DescribeParameters.Request,
                  response: DescribeParameters.Response) -> DescribeParameters.Response:
        if self._declared(request.names):
            response.descriptors = [self._node.describe_parameter(name)
                                    for name in request.names]
        return response

    def _list(self, request: ListParameters.Request,
              response: ListParameters.Response) -> ListParameters.Response:
        try:
            response.result = self._node.list_parameters(
                list(request.prefixes), request.depth)
        except (TypeError, ValueError):
            response.result = ListParametersResult()
        return response


def declare_typed(node: Node, name: str, kind: Parameter.Type, value: object,
                  descriptor: ParameterDescriptor) -> Parameter:
    """
    Declare ``name`` with the fixed type ``kind`` and a value, also when ``value`` is empty.

    ``declare_parameter(name, [])`` would type the parameter a byte array, and a params file
    entry ``name: []`` (what ``ros2 param dump`` writes for an empty list) comes without any
    value. Here the type is fixed first and such a parameter gets ``value``, so it is never
    without one (a dump writes no ``null``). Not for read-only parameters.
    """
    node.declare_parameter(name, kind, descriptor)
    if node.get_parameter_or(name).type_ is Parameter.Type.NOT_SET:
        node.set_parameters([Parameter(name, kind, value)])
    return node.get_parameter(name)


# The ROS type of each ParameterSpec kind.
ROS_TYPES = {BOOL: ParameterType.PARAMETER_BOOL, INTEGER: ParameterType.PARAMETER_INTEGER,
             DOUBLE: ParameterType.PARAMETER_DOUBLE, STRING: ParameterType.PARAMETER_STRING,
             DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY}
# How to write a value of each type on the command line (for start-up type errors).
TYPE_HINTS = {
    ParameterType.PARAMETER_INTEGER: 'write an integer, e.g. 3',
    ParameterType.PARAMETER_DOUBLE: 'write doubles with a decimal point, e.g. 1.0',
    ParameterType.PARAMETER_DOUBLE_ARRAY:
        'write a list of doubles with decimal points, e.g. [0.0, 0.0, 0.1, 0.0]',
    ParameterType.PARAMETER_BOOL: 'write true or false',
    ParameterType.PARAMETER_STRING: 'write a string; quote one that looks like a number',
}


def spec_descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the ROS descriptor of a table entry: description, range, read-only, type."""
    desc = descriptor(**spec.descriptor_args())
    desc.type = ROS_TYPES[spec.kind]
    return desc


def declare_spec(node: Node, spec: ParameterSpec) -> Parameter:
    """
    Declare a table entry (the plant, the controller and the gain service all do).

    A start-up value of the wrong type, or a string not among its ``choices``, is a ConfigError
    (with a hint of how to write it).
    """
    desc = spec_descriptor(spec)
    if spec.kind == DOUBLE_ARRAY and not spec.default and not spec.read_only:
        # [] has no element type: fix the type first.
        return declare_typed(node, spec.name, Parameter.Type.DOUBLE_ARRAY, [], desc)
    hint = TYPE_HINTS[desc.type]
    try:
        parameter = node.declare_parameter(spec.name, spec.default, desc)
    except InvalidParameterTypeException as err:
        raise ConfigError(f'{err} ({hint})') from err
    # An untyped override (e.g. an empty list) declares the parameter without a value.
    if parameter.type_ is Parameter.Type.NOT_SET:
        raise ConfigError(f'{spec.name} was given no value (an empty list has no type); {hint}')
    if (problem := spec.choice_problem(parameter.value)) is not None:
        raise ConfigError(f'{spec.name}: {problem}')
    return parameter
