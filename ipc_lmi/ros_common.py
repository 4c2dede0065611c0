"""
Small ROS helpers shared by the nodes: QoS, parameter descriptors, diagnostics, signals.

Nodes stay thin: this module holds the few lines of rclpy boiler-plate they would repeat. It
also turns the contract's plain data into ROS objects (QoS profiles, message classes from type
names, the gain message), and holds the one ``spin_until`` of the tests, tools and benchmarks.
"""
from __future__ import annotations

import contextlib
import faulthandler
import importlib
import math
import signal
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence, TypeVar

from diagnostic_msgs.msg import KeyValue
from ipc_lmi import contract
from ipc_lmi.dds import use_project_profile
from ipc_lmi.errors import IpcLmiError
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ListParametersResult, Parameter as ParameterMsg,
    ParameterDescriptor, ParameterType, SetParametersResult)
from rcl_interfaces.srv import (
    DescribeParameters, GetParameters, GetParameterTypes, ListParameters, SetParameters,
    SetParametersAtomically)
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_profile_parameters, QoSProfile, ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout


def qos_profile(spec: contract.QosSpec) -> QoSProfile:
    """Return the rclpy QoSProfile of a contract QoS description (keep-last)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


# The contract's profiles, built once (see ipc_lmi.contract for what each is for).
LATCHED_QOS = qos_profile(contract.GAIN_QOS)
CONTROL_QOS = qos_profile(contract.CONTROL_QOS)
CONTROLLER_STATE_QOS = qos_profile(contract.CONTROLLER_STATE_QOS)
COMMAND_QOS = qos_profile(contract.COMMAND_QOS)
INFO_QOS = qos_profile(contract.COMMAND_INFO_QOS)
DIAGNOSTICS_QOS = qos_profile(contract.DIAGNOSTICS_QOS)
PLANT_STATE_QOS = qos_profile(contract.PLANT_STATE_QOS)
PLANT_CLOCK_QOS = qos_profile(contract.PLANT_CLOCK_QOS)
PLANT_INPUT_QOS = qos_profile(contract.PLANT_INPUT_QOS)
RECORD_STREAM_QOS = qos_profile(contract.RECORD_STREAM_QOS)
RECORD_BEST_EFFORT_QOS = qos_profile(contract.RECORD_BEST_EFFORT_QOS)


def message_class(type_name: str) -> Any:
    """
    Return the Python class of a message type named like the contract: 'pkg/msg/Type'.

    Raise ValueError, naming the type, when the name is malformed or no such class is
    installed.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'message type must be like sensor_msgs/msg/JointState, got '
                         f'{type_name!r}')
    package, kind, name = parts
    try:
        cls = getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f'no message type {type_name} is installed ({err})') from err
    if not isinstance(cls, type):
        raise ValueError(f'{type_name} is not a message class')
    return cls


def topic_message_class(topic: str) -> Any:
    """Return the message class of a contract topic (``contract.TOPIC_TYPES``)."""
    return message_class(contract.TOPIC_TYPES[topic])


def gain_message(gain: Iterable[float]) -> Float64MultiArray:
    """Return the message of a gain on ``gain``: its data with the contract's layout."""
    layout = MultiArrayLayout(
        dim=[MultiArrayDimension(label=label, size=size, stride=stride)
             for label, size, stride in contract.GAIN_LAYOUT],
        data_offset=contract.GAIN_DATA_OFFSET)
    return Float64MultiArray(layout=layout, data=[float(k) for k in gain])


def gain_layout_problem(msg: Float64MultiArray) -> str | None:
    """Return why a gain message's layout breaks the contract; None if it is fine."""
    return contract.gain_layout_problem(
        [(dim.label, dim.size, dim.stride) for dim in msg.layout.dim], msg.layout.data_offset)


# The longest an executor waits in C before Python's signal handlers get to run (s).
SIGNAL_POLL_S = 0.1
# Exit status of every node: 0 after SIGINT/SIGTERM or a shutdown, 1 when start-up, the run or
# the close failed with an expected error (one FATAL log line, no traceback).
EXIT_OK = 0
EXIT_FAILURE = 1
# What a node may fail with on purpose: the project's errors and rclpy's parameter errors (a
# start-up override of the wrong type or out of range).
EXPECTED_ERRORS = (IpcLmiError, ParameterException)

NodeT = TypeVar('NodeT', bound=Node)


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


def format_value(value: object) -> str:
    """Format a diagnostics value: floats to 6 significant digits, sequences element-wise."""
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(item) for item in value) + ']'
    return str(value)


def key_values(values: Mapping[str, object]) -> list[KeyValue]:
    """Return diagnostics KeyValue pairs for a mapping of names to values."""
    return [KeyValue(key=key, value=format_value(value)) for key, value in values.items()]


class _SignalDeferral:
    """How deep the main thread is in ``signals_deferred``, and the signals that came."""

    depth = 0
    pending: str | None = None   # came inside a deferred block, raised at its end
    received: str | None = None  # the first shutdown signal of the process


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    name = signal.Signals(signum).name
    _SignalDeferral.received = _SignalDeferral.received or name
    if _SignalDeferral.depth:
        _SignalDeferral.pending = name  # raised when the deferred section ends
        return
    raise KeyboardInterrupt(name)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """
    Hold a SIGINT/SIGTERM's KeyboardInterrupt until the block has run (main thread only).

    A Python signal handler runs between any two bytecodes of the main thread: a signal that
    came between a command and its ``command_info`` record would end the node with the command
    sent and its record lost (seen: the demo's last record, under load). Other threads are never
    interrupted by the handler, so there this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _SignalDeferral.depth += 1
    try:
        yield
    finally:
        _SignalDeferral.depth -= 1
    if _SignalDeferral.depth == 0 and _SignalDeferral.pending is not None:
        name, _SignalDeferral.pending = _SignalDeferral.pending, None
        raise KeyboardInterrupt(name)


def install_shutdown_signals() -> None:
    """
    Make SIGINT and SIGTERM raise KeyboardInterrupt in the main thread.

    The nodes initialise rclpy without its signal handlers and end through KeyboardInterrupt,
    so they can stop their own threads before the context goes away. Installing the handler
    explicitly also covers a shell that starts a node in the background with SIGINT ignored.
    """
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)


def spin_until_signal(executor: Executor) -> None:
    """
    Spin ``executor`` until the context shuts down or a signal raises KeyboardInterrupt.

    A Python signal handler runs only when the main thread returns from C; ``executor.spin()``
    may sit in one wait until the next timer (e.g. 30 s of diagnostics_period), so this spins
    in waits of at most ``SIGNAL_POLL_S`` and a signal ends the node within that time.
    """
    while executor.context.ok():
        try:
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
        except RuntimeError:
            # A KeyboardInterrupt raised in Python code that rclpy's C++ calls (converting a
            # message it takes) comes out of pybind11 as "RuntimeError: Unable to convert
            # call argument" (seen: a controller stopped with SIGINT exited 1, traceback).
            if _SignalDeferral.received is None:
                raise
            raise KeyboardInterrupt(_SignalDeferral.received) from None


def spin_node(node: Node, start: Callable[[], None] | None = None) -> None:
    """Spin ``node`` alone in a single-threaded executor until a signal; ``start`` runs first."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if start is not None:
        start()
    spin_until_signal(executor)


# The longest one wait for callbacks in ``spin_until`` blocks before the predicate is read (s).
SPIN_STEP_S = 0.01


def spin_until(node: Node, predicate: Callable[[], object], timeout: float,
               step: float = SPIN_STEP_S) -> bool:
    """
    Spin ``node`` until ``predicate()`` holds or ``timeout`` wall seconds pass; return it.

    Each round waits at most ``step`` seconds for one callback, then reads the predicate (at
    least one round, also when it holds already). ``spin_until(node, lambda: False, t)``
    spins for ``t`` seconds. For tests, tools and benchmarks; a node spins with ``spin_node``.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=step)
        if predicate():
            return True
    return bool(predicate())


def init_ros(args: Sequence[str] | None = None, **kwargs: Any) -> None:
    """``rclpy.init`` with the project's DDS profile in force (``ipc_lmi/dds.py``)."""
    use_project_profile()
    rclpy.init(args=None if args is None else list(args), **kwargs)


def run_node(name: str, args: Sequence[str] | None, make_node: Callable[[], NodeT], *,
             run: Callable[[NodeT], None] | None = None,
             close: Callable[[NodeT], None] | None = None,
             consequence: str = '', rclpy_signals: bool = False) -> int:
    """
    Run a node as every ``main()`` does: initialise, build, run until a signal, close.

    rclpy starts without its own signal handlers and SIGINT/SIGTERM raise KeyboardInterrupt in
    the main thread (``install_shutdown_signals``), so ``run`` (default: ``spin_node``) ends
    and the node's own ``close`` (stop threads, finish a file) runs before ``destroy_node`` and
    the context shutdown, whatever happened. Returns ``EXIT_OK`` after a signal or a shutdown;
    ``EXIT_FAILURE`` when building, running or closing fails with one of ``EXPECTED_ERRORS``,
    logged as one FATAL line (``consequence`` is appended, e.g. 'not commanding anything').

    ``rclpy_signals``: keep rclpy's own handlers instead (a signal shuts the context down and
    wakes every executor at once), for a node whose main thread runs its own loop on
    ``context.ok()`` while an executor spins in another thread (the plant).
    """
    # `kill -USR1 <pid>` prints every thread's Python stack to stderr: what a wedged node is
    # waiting on (the soak test asks for it when a node stops answering).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    if rclpy_signals:
        init_ros(args)
    else:
        init_ros(args, signal_handler_options=SignalHandlerOptions.NO)
        install_shutdown_signals()
    logger = get_logger(name)
    suffix = f'; {consequence}' if consequence else ''
    code = EXIT_OK
    node = None
    try:
        node = make_node()
        (run or spin_node)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except EXPECTED_ERRORS as err:
        logger.fatal(f'{err}{suffix}')
        code = EXIT_FAILURE
    finally:
        try:
            if node is not None and close is not None:
                close(node)
        except EXPECTED_ERRORS as err:
            logger.fatal(f'{err}')
            code = EXIT_FAILURE
        finally:
            if node is not None:
                wait_for_acks(node)
                node.destroy_node()
            rclpy.try_shutdown()
    return code


# Wall s a closing node waits, in all, until its readers acknowledge what it published.
ACK_WAIT_S = 2.0


def wait_for_acks(node: Node, budget_s: float = ACK_WAIT_S) -> bool:
    """
    Wait until the readers of every reliable publisher of ``node`` acknowledged all its samples.

    A writer destroyed with samples still unacknowledged loses them for a reader that is being
    repaired (a recorder that just stalled): the last commands of a run would be missing from
    the bag. Bounded by ``budget_s`` in all (a reader that died unannounced never answers).
    Returns False when the budget ran out, or when the context is already shut down (nothing
    can be waited for then).
    """
    end = time.monotonic() + budget_s
    try:
        for publisher in node.publishers:
            remaining = end - time.monotonic()
            if remaining <= 0.0 or not publisher.wait_for_all_acked(
                    Duration(nanoseconds=int(remaining * 1e9))):
                return False
    except (RuntimeError, InvalidHandle):
        return False
    return True


# Parameter types a ParameterValue may carry (rcl_interfaces/msg/ParameterType).
_ARRAY_TYPES = frozenset((
    ParameterType.PARAMETER_BYTE_ARRAY, ParameterType.PARAMETER_BOOL_ARRAY,
    ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY,
    ParameterType.PARAMETER_STRING_ARRAY))
_KNOWN_TYPES = frozenset(kind.value for kind in Parameter.Type)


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
        node.add_pre_set_parameters_callback(self._type_empty_arrays)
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
                f"parameter '{msg.name}': unknown ParameterValue type {msg.value.type} "
                f'(known: 0..{max(_KNOWN_TYPES)}, rcl_interfaces/msg/ParameterType)')
        if not msg.name:
            raise MalformedParameter('a parameter name must not be empty')
        if not self._node.has_parameter(msg.name):
            raise MalformedParameter(
                f"Invalid access to undeclared parameter(s): ['{msg.name}'] (node "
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

    # -- the services -----------------------------------------------------------------------
    def _set(self, request: SetParameters.Request,
             response: SetParameters.Response) -> SetParameters.Response:
        for msg in request.parameters:
            try:
                result = self._node.set_parameters_atomically([self._parameter(msg)])
            except (MalformedParameter, ParameterException) as err:
                result = SetParametersResult(successful=False, reason=str(err))
            response.results.append(result)
        return response

    def _set_atomically(self, request: SetParametersAtomically.Request,
                        response: SetParametersAtomically.Response) -> (
            SetParametersAtomically.Response):
        try:
            parameters = [self._parameter(msg) for msg in request.parameters]
            response.result = self._node.set_parameters_atomically(parameters)
        except (MalformedParameter, ParameterException) as err:
            response.result = SetParametersResult(
                successful=False, reason=f'{err}; nothing was set')
        return response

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
