"""
What the ``ros2`` stand-in shares: its hidden node, graph discovery and messages as YAML.

ros2cli's own helpers, re-done for the PyPI wheels (ros2cli and rosidl_runtime_py are not on
PyPI): the node is hidden (``_ros2cli_<pid>``, as ros2cli's DirectNode), so ``node list``
never shows it; with no ros2 daemon holding the graph, each call discovers it itself
(``discover``: DirectNode's 0.5 s ``--spin-time``, then on while the graph still changes);
``message_to_yaml`` prints what rosidl_runtime_py's of the same name prints.
"""
from __future__ import annotations

from collections import OrderedDict
from contextlib import contextmanager
import importlib
import os
import sys
import time
from typing import Any, Callable, Iterator, NamedTuple

from ipc_lmi.errors import IpcLmiError
from ipc_lmi.ros.runner import init_ros, spin_until
import yaml

SPIN_TIME_S = 0.5       # ros2cli DirectNode's --spin-time: discovery before a graph query
SETTLE_S = 1.0          # ... and on until the graph has not changed for this long
DISCOVERY_MAX_S = 5.0   # ... but never longer (a graph that keeps changing)
# A named node is looked for this long at least: on a loaded machine (load 12 on 2 cores) the
# last of three nodes was discovered 3.4 s after a process started (measured).
NODE_WAIT_MIN_S = 3.0
SPIN_STEP_S = 0.05      # the longest one wait for callbacks blocks before a check
TRUNCATE_LENGTH = 128   # ros2 topic echo's default --truncate-length


class StandInError(IpcLmiError, RuntimeError):
    """A failure the stand-in reports in one line on stderr (exit 1), as ros2cli does."""


class NodeName(NamedTuple):
    """ros2node's NodeName: sorted by name first, as ``ros2 param list`` sorts."""

    name: str
    namespace: str
    full_name: str


@contextmanager
def cli_node() -> Iterator[Any]:
    """Yield the stand-in's own node, hidden like ros2cli's; rclpy shut down after."""
    import rclpy
    init_ros()
    node = rclpy.create_node(f'_ros2cli_{os.getpid()}')
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def spin(node: Any, predicate: Callable[[], object], timeout: float) -> bool:
    """Spin until ``predicate()`` holds or ``timeout`` wall seconds pass; return it."""
    return bool(spin_until(node, predicate, timeout, step=SPIN_STEP_S))


def _graph(node: Any) -> tuple[Any, ...]:
    return (tuple(sorted(node.get_node_names_and_namespaces())),
            tuple(node.get_topic_names_and_types()))


def discover(node: Any, spin_time: float = SPIN_TIME_S,
             found: Callable[[], object] = lambda: False) -> bool:
    """
    Spin ``spin_time``, then until the graph has been still for ``SETTLE_S``; or ``found()``.

    With no daemon holding the graph, a loaded machine can take seconds to announce every
    node; a graph that stopped changing is taken as complete (on a busy machine a listing can
    still miss a node, as the real CLI without its daemon can: ``--spin-time`` waits longer).
    Returns ``found()``.
    """
    start = time.monotonic()
    seen, still_since = _graph(node), start
    while not found():
        now = time.monotonic()
        if now - start >= DISCOVERY_MAX_S + spin_time or (
                now - start >= spin_time and now - still_since >= SETTLE_S):
            break
        spin(node, lambda: False, SPIN_STEP_S)
        graph = _graph(node)
        if graph != seen:
            seen, still_since = graph, time.monotonic()
    return bool(found())


def node_names(node: Any) -> list[NodeName]:
    """Return the visible nodes of the graph (a name starting with ``_`` is hidden)."""
    return [NodeName(name, namespace, namespace.rstrip('/') + '/' + name)
            for name, namespace in node.get_node_names_and_namespaces()
            if name and not name.startswith('_')]


def wait_for_node(node: Any, full_name: str, timeout: float) -> bool:
    """Wait for the node in the graph: ``timeout`` s, and on while the graph still changes."""
    return discover(node, max(timeout, NODE_WAIT_MIN_S),
                    lambda: full_name in {n.full_name for n in node_names(node)})


def message_class(type_name: str, kind: str = 'msg') -> Any:
    """Import ``package/msg/Type`` (or ``package/Type``) and return the class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or parts[1] != kind:
        raise StandInError(f'The passed {kind} type is invalid')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as err:
        raise StandInError(f'The passed {kind} type is invalid') from err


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


def _represent_ordereddict(dumper: yaml.Dumper, data: OrderedDict[str, Any]) -> yaml.Node:
    return dumper.represent_mapping('tag:yaml.org,2002:map', list(data.items()))


class _Dumper(yaml.Dumper):
    """yaml.Dumper with rosidl_runtime_py's OrderedDict representer (fields in order)."""


_Dumper.add_representer(OrderedDict, _represent_ordereddict)


def _convert(value: Any, truncate: int | None) -> Any:
    """rosidl_runtime_py's _convert_value, without --no-arr/--no-str."""
    if isinstance(value, (bool, float, int)):
        return value
    if hasattr(value, 'get_fields_and_field_types'):
        return message_to_ordereddict(value, truncate)
    if hasattr(value, 'item') and not hasattr(value, '__len__'):
        return value.item()   # a numpy scalar
    cut = truncate is not None and len(value) > truncate
    part = value[:truncate] if cut else value
    if isinstance(value, bytes):
        return ''.join(chr(c) for c in part) + ('...' if cut else '')
    if isinstance(value, str):
        return part + ('...' if cut else '')
    kind = tuple if isinstance(value, tuple) else list
    return kind([_convert(v, truncate) for v in part] + (['...'] if cut else []))


def message_to_ordereddict(msg: Any, truncate: int | None = TRUNCATE_LENGTH
                           ) -> OrderedDict[str, Any]:
    """Return a message's fields, in order, as rosidl_runtime_py converts them."""
    return OrderedDict((name, _convert(getattr(msg, name), truncate))
                       for name in msg.get_fields_and_field_types())


def message_to_yaml(msg: Any, truncate: int | None = TRUNCATE_LENGTH) -> str:
    """Return what ``ros2 topic echo`` prints of a message (block style, no line wrapping)."""
    return yaml.dump(message_to_ordereddict(msg, truncate), Dumper=_Dumper,
                     allow_unicode=True, width=sys.maxsize, default_flow_style=False)
