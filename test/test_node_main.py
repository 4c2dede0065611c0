"""The one main() shape of every node (ipc_lmi.ros.runner.run_node), run in this process."""
from __future__ import annotations

import ast
from pathlib import Path
import signal
from typing import Iterator

from ipc_lmi.contract import EXECUTORS
from ipc_lmi.errors import BagError, ConfigError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED
from ipc_lmi.ros import runner
from ipc_lmi.ros.runner import (
    install_shutdown_signals, make_executor, run_node, signals_deferred, spin_until_signal)
import pytest
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


@pytest.fixture(autouse=True)
def keep_signal_handlers() -> Iterator[None]:
    """run_node installs SIGINT/SIGTERM handlers: give pytest its own back afterwards."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)
    runner._SignalDeferral.received = None  # this process goes on: no signal pending


class Probe:
    """Builds a node and records what run_node did with it."""

    def __init__(self, run_error: BaseException | None = None,
                 close_error: BaseException | None = None) -> None:
        self.run_error = run_error
        self.close_error = close_error
        self.events: list[str] = []
        self.node: Node | None = None

    def make(self) -> Node:
        self.node = Node('run_node_probe')
        self.events.append('made')
        return self.node

    def run(self, node: Node) -> None:
        self.events.append('ran')
        if self.run_error is not None:
            raise self.run_error

    def close(self, node: Node) -> None:
        assert rclpy.ok(), 'close must run before the context goes'
        self.events.append('closed')
        if self.close_error is not None:
            raise self.close_error


@pytest.mark.parametrize('run_error, close_error, code', [
    (KeyboardInterrupt('SIGINT'), None, EXIT_DONE),
    (None, None, EXIT_DONE),
    (ConfigError('bad value'), None, EXIT_FAILED),
    (KeyboardInterrupt('SIGINT'), BagError('cannot finish bag'), EXIT_FAILED),
])
def test_exit_status_and_close_always_runs(run_error, close_error, code: int) -> None:
    probe = Probe(run_error, close_error)
    assert run_node('probe', [], probe.make, run=probe.run, close=probe.close) == code
    assert probe.events == ['made', 'ran', 'closed']
    assert not rclpy.ok(), 'the context is shut down at the end'


def test_a_failed_start_up_exits_1_without_close() -> None:
    def make() -> Node:
        raise ConfigError('x_ref out of range')

    closed: list[Node] = []
    assert run_node('probe', [], make, close=closed.append) == EXIT_FAILED
    assert closed == [] and not rclpy.ok()


def test_signals_become_keyboard_interrupt_in_the_main_thread() -> None:
    """SIGTERM ends the default spin like SIGINT: exit 0, close ran."""
    probe = Probe()

    def run(node: Node) -> None:
        probe.events.append('ran')
        signal.raise_signal(signal.SIGTERM)

    assert run_node('probe', [], probe.make, run=run, close=probe.close) == EXIT_DONE
    assert probe.events == ['made', 'ran', 'closed']


def test_a_signal_inside_signals_deferred_ends_the_block_first() -> None:
    """A command and its record are never split by SIGINT (the KeyboardInterrupt waits)."""
    install_shutdown_signals()
    done = []
    with pytest.raises(KeyboardInterrupt, match='SIGINT'):
        with signals_deferred():
            signal.raise_signal(signal.SIGINT)
            done.append('command')
            with signals_deferred():  # nested: held until the outermost block ends
                done.append('record')
            done.append('after the inner block')
    assert done == ['command', 'record', 'after the inner block']
    # Outside a deferred block a signal interrupts at once, and nothing is left pending.
    with pytest.raises(KeyboardInterrupt, match='SIGTERM'):
        signal.raise_signal(signal.SIGTERM)
        done.append('never')
    with signals_deferred():
        done.append('quiet')
    assert done[-1] == 'quiet'


class _ExecutorRaising:
    """Stands in for an executor whose spin_once fails as pybind11 does."""

    class context:  # noqa: N801 - the attribute rclpy's executors have
        @staticmethod
        def ok() -> bool:
            return True

    def spin_once(self, timeout_sec: float) -> None:
        raise RuntimeError('Unable to convert call argument 0 to Python object')


def test_a_signal_mangled_by_pybind11_still_ends_the_spin_as_keyboard_interrupt() -> None:
    with pytest.raises(RuntimeError):  # no signal came: a real error, not hidden
        spin_until_signal(_ExecutorRaising())
    install_shutdown_signals()
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt, match='SIGINT'):
        spin_until_signal(_ExecutorRaising())


def test_an_unexpected_error_is_not_hidden() -> None:
    probe = Probe(run_error=ZeroDivisionError('bug'))
    with pytest.raises(ZeroDivisionError):
        run_node('probe', [], probe.make, run=probe.run, close=probe.close)
    assert probe.events == ['made', 'ran', 'closed'] and not rclpy.ok()


def test_every_node_main_is_run_node() -> None:
    """Each node module's main() hands its node to run_node: one shape, one exit-code rule."""
    root = Path(__file__).resolve().parent.parent
    modules = [*sorted((root / 'ipc_control' / 'nodes').glob('[!_]*.py')),
               root / 'ipc_sim' / 'plant' / 'node.py']
    other_shape, nodes = [], 0
    for path in modules:
        tree = ast.parse(path.read_text())
        main = next((n for n in tree.body if isinstance(n, ast.FunctionDef)
                     and n.name == 'main'), None)
        if main is None:
            continue   # a node's helper module (e.g. controller_sources.py)
        nodes += 1
        calls = {getattr(n.func, 'id', '') for n in ast.walk(tree)
                 if isinstance(n, ast.Call)}
        init = any(isinstance(n, ast.Attribute) and n.attr == 'init' for n in ast.walk(main))
        if 'run_node' not in calls or init:
            other_shape.append(path.name)
    assert nodes >= 6 and not other_shape, f'main() not through runner.run_node: {other_shape}'


@pytest.mark.parametrize('kind', EXECUTORS)
def test_a_signal_during_a_callback_lets_it_finish_then_ends_the_spin(kind: str) -> None:
    """Ctrl-C while a timer's callback runs: the callback completes, no error is logged."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)   # as run_node: ours only
    install_shutdown_signals()
    node = Node('signal_in_callback')
    executor = make_executor(kind)
    executor.add_node(node)
    done: list[str] = []

    def on_timer() -> None:
        if not done:
            signal.raise_signal(signal.SIGINT)   # the handler runs at the next bytecode
            done.append('the rest of the callback')

    node.create_timer(0.01, on_timer)
    try:
        with pytest.raises(KeyboardInterrupt, match='SIGINT'):
            spin_until_signal(executor)
        assert done == ['the rest of the callback']
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
