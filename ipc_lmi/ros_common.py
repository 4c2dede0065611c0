"""
Small ROS helpers shared by the nodes: QoS, parameter descriptors, diagnostics, signals.

Nodes stay thin: this module holds the few lines of rclpy boiler-plate they would repeat.
"""
from __future__ import annotations

import math
import signal
from typing import Callable, Mapping, Sequence, TypeVar

from diagnostic_msgs.msg import KeyValue
from ipc_lmi import contract
from ipc_lmi.errors import IpcLmiError
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult)
import rclpy
from rclpy.exceptions import ParameterException, ParameterNotDeclaredException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions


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


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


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
        executor.spin_once(timeout_sec=SIGNAL_POLL_S)


def spin_node(node: Node, start: Callable[[], None] | None = None) -> None:
    """Spin ``node`` alone in a single-threaded executor until a signal; ``start`` runs first."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if start is not None:
        start()
    spin_until_signal(executor)


def run_node(name: str, args: Sequence[str] | None, make_node: Callable[[], NodeT], *,
             run: Callable[[NodeT], None] | None = None,
             close: Callable[[NodeT], None] | None = None,
             consequence: str = '') -> int:
    """
    Run a node as every ``main()`` does: initialise, build, run until a signal, close.

    rclpy starts without its own signal handlers and SIGINT/SIGTERM raise KeyboardInterrupt in
    the main thread (``install_shutdown_signals``), so ``run`` (default: ``spin_node``) ends
    and the node's own ``close`` (stop threads, finish a file) runs before ``destroy_node`` and
    the context shutdown, whatever happened. Returns ``EXIT_OK`` after a signal or a shutdown;
    ``EXIT_FAILURE`` when building, running or closing fails with one of ``EXPECTED_ERRORS``,
    logged as one FATAL line (``consequence`` is appended, e.g. 'not commanding anything').
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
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
                node.destroy_node()
            rclpy.try_shutdown()
    return code


class AtomicParameterService(ParameterService):
    """
    The standard parameter services, with SetParameters applied all-or-nothing.

    rclpy's SetParameters (what ``ros2 param set`` and ``ros2 param load`` call) sets the
    parameters of one request one by one, so a request with a valid ``q`` and an invalid ``r``
    would apply ``q``. For a node whose parameters only make sense together (the gain service:
    one design from all of them) this service applies the whole request in one
    ``set_parameters_atomically`` call and gives every parameter the same result. Create the
    node with ``start_parameter_services=False`` and then ``AtomicParameterService(node)``.
    """

    def _set_parameters_callback(self, request, response):  # noqa: D102 (rclpy's signature)
        node = self._get_node()
        try:
            result = node.set_parameters_atomically(
                [Parameter.from_parameter_msg(p) for p in request.parameters])
        except ParameterNotDeclaredException as err:
            result = SetParametersResult(successful=False, reason=str(err))
        response.results = [result] * len(request.parameters)
        return response
