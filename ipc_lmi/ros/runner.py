"""
How every node starts, spins and ends.

rclpy initialised with the project's DDS profile, SIGINT/SIGTERM as KeyboardInterrupt in the
main thread, one FATAL line for an expected error, acknowledged samples before the close; and
the one ``spin_until`` of the tests, tools and benchmarks.
"""
from __future__ import annotations

import faulthandler
import signal
import threading
import time
from typing import Any, Callable, Sequence, TypeVar

from ipc_lmi.contract import (
    DEFAULT_EXECUTOR, EXECUTOR_EVENTS, EXECUTOR_SINGLE_THREADED, EXECUTORS)
from ipc_lmi.dds import use_project_profile
from ipc_lmi.errors import ConfigError, IpcLmiError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED
from ipc_lmi.parameters import EXECUTOR_SPEC
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


# The longest an executor waits in C before Python's signal handlers get to run (s).
SIGNAL_POLL_S = 0.1
# What a node may fail with on purpose: the project's errors and rclpy's parameter errors (a
# start-up override of the wrong type or out of range).
EXPECTED_ERRORS = (IpcLmiError, ParameterException)

NodeT = TypeVar('NodeT', bound=Node)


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


class signals_deferred:  # noqa: N801 - used as a function: ``with signals_deferred():``
    """
    Hold a SIGINT/SIGTERM's KeyboardInterrupt until the block has run (main thread only).

    A Python signal handler runs between any two bytecodes of the main thread: a signal that
    came between a command and its ``command_info`` record would end the node with the command
    sent and its record lost (seen: the demo's last record, under load). Other threads are never
    interrupted by the handler, so there this does nothing. A class, not a generator
    ``contextmanager``: it is entered for every command and every plant state, and costs a
    fraction of one.
    """

    __slots__ = ('_main',)

    def __enter__(self) -> None:
        self._main = threading.current_thread() is threading.main_thread()
        if self._main:
            _SignalDeferral.depth += 1

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if not self._main:
            return
        _SignalDeferral.depth -= 1
        # A block that raised ends with its own error; the signal waits for the next block.
        if exc_type is None and _SignalDeferral.depth == 0 and (
                _SignalDeferral.pending is not None):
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


def spin_until_signal(executor: Executor, until: Callable[[], bool] | None = None) -> None:
    """
    Spin ``executor`` until the context shuts down or a signal raises KeyboardInterrupt.

    A Python signal handler runs only when the main thread returns from C; ``executor.spin()``
    may sit in one wait until the next timer (e.g. 30 s of diagnostics_period), so this spins
    in waits of at most ``SIGNAL_POLL_S`` and a signal ends the node within that time.
    ``until``: also stop once it returns True (read after each wait), e.g. a node whose
    callback recorded a failure that the caller raises outside the executor.

    Each ``spin_once`` runs in ``signals_deferred``: a signal that comes while a callback's
    Python code runs lets the callback finish and ends the spin after it. Raised inside the
    callback, the KeyboardInterrupt would leave it half done, and the events executor logs it as
    "[FATAL] Exception in 'timers' callback: SIGINT" with a traceback (seen: a controller
    stopped with Ctrl-C under load).
    """
    while executor.context.ok() and not (until is not None and until()):
        try:
            with signals_deferred():
                executor.spin_once(timeout_sec=SIGNAL_POLL_S)
        except Exception:  # noqa: B902 - re-raised unless a signal caused it
            # A KeyboardInterrupt raised in Python code that C calls (rclpy converting a
            # message it takes or deserializes) comes out as another error, e.g. pybind11's
            # "RuntimeError: Unable to convert call argument" (seen: a controller stopped with
            # SIGINT exited 1, traceback).
            if _SignalDeferral.received is None:
                raise
            _SignalDeferral.pending = None   # raised here: not once more at a later block
            raise KeyboardInterrupt(_SignalDeferral.received) from None
        if _SignalDeferral.received is not None and not _SignalDeferral.depth:
            # The C code may also have swallowed it (seen: a controller that went on after
            # SIGINT, taking states through ipc_lmi/ros/gid_subscription.py).
            raise KeyboardInterrupt(_SignalDeferral.received)


# The start-up parameter that names a node's executor (one of ``EXECUTORS``).
EXECUTOR_PARAMETER = EXECUTOR_SPEC.name


def make_executor(kind: str) -> Executor:
    """
    Return a new executor of ``kind`` (one of ``EXECUTORS``) on the default context.

    ``EXECUTOR_EVENTS`` is ``rclpy.experimental.EventsExecutor`` (C++; about 3x less CPU per
    message taken than the single-threaded executor, which rebuilds its wait set each time).
    Spin it with ``spin_once`` from the main thread, as ``spin_until_signal`` does: its
    ``spin()`` takes nothing in this rclpy (7.1.6) and burns a core. It runs callbacks one at a
    time in the spinning thread and ignores callback groups; docs/controller.md, "Executors".
    """
    if kind == EXECUTOR_EVENTS:
        return EventsExecutor()
    if kind == EXECUTOR_SINGLE_THREADED:
        return SingleThreadedExecutor()
    raise ConfigError(f'executor {kind!r} is not one of {", ".join(EXECUTORS)}')


def node_executor_kind(node: Node) -> str:
    """Return the node's ``executor`` parameter, or ``DEFAULT_EXECUTOR`` if it has none."""
    if node.has_parameter(EXECUTOR_PARAMETER):
        return str(node.get_parameter(EXECUTOR_PARAMETER).value)
    return DEFAULT_EXECUTOR


def spin_node(node: Node, start: Callable[[], None] | None = None,
              kind: str | None = None) -> None:
    """
    Spin ``node`` alone until a signal; ``start`` runs first.

    ``kind``: the executor (``make_executor``); None = the node's ``executor`` parameter,
    else ``DEFAULT_EXECUTOR``. The node leaves the executor when the spin ends, whatever ended it.
    """
    executor = make_executor(kind or node_executor_kind(node))
    executor.add_node(node)
    try:
        if start is not None:
            start()
        spin_until_signal(executor)
    finally:
        executor.remove_node(node)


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
             consequence: str = '') -> int:
    """
    Run a node as every ``main()`` does: initialise, build, run until a signal, close.

    rclpy starts without its own signal handlers and SIGINT/SIGTERM raise KeyboardInterrupt in
    the main thread (``install_shutdown_signals``), so ``run`` (default: ``spin_node``) ends
    and the node's own ``close`` (stop threads, finish a file) runs before ``destroy_node`` and
    the context shutdown, whatever happened. Returns ``EXIT_DONE`` after a signal or a shutdown;
    ``EXIT_FAILED`` when building, running or closing fails with one of ``EXPECTED_ERRORS``,
    logged as one FATAL line (``consequence`` is appended, e.g. 'not commanding anything').
    """
    # `kill -USR1 <pid>` prints every thread's Python stack to stderr: what a wedged node is
    # waiting on (the soak test asks for it when a node stops answering).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    init_ros(args, signal_handler_options=SignalHandlerOptions.NO)
    install_shutdown_signals()
    logger = get_logger(name)
    suffix = f'; {consequence}' if consequence else ''
    code = EXIT_DONE
    node = None
    try:
        node = make_node()
        (run or spin_node)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except EXPECTED_ERRORS as err:
        logger.fatal(f'{err}{suffix}')
        code = EXIT_FAILED
    finally:
        try:
            if node is not None and close is not None:
                close(node)
        except EXPECTED_ERRORS as err:
            logger.fatal(f'{err}')
            code = EXIT_FAILED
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
