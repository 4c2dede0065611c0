"""
What ROS callbacks received, kept for the simulation loop's next period boundary.

The loop and the callbacks run in one thread (the loop spins the executor while it waits,
``plant/node.py``), so callbacks only put what they received here and the loop applies it at a
period boundary: the physics changes only between two periods. The loop counts commands, so it
can tell a command received after a given moment from an older one.
"""
from __future__ import annotations

from collections import deque
import enum
from typing import Any, NamedTuple


class Kind(enum.Enum):
    """What an item carries."""

    COMMAND = 'command'          # float volts; None for bytes that were no Float64
    DISTURBANCE = 'disturbance'  # float newtons
    RESET = 'reset'              # None
    PARAMETERS = 'parameters'    # dict of parameter name -> value


class Item(NamedTuple):
    """One received thing (a tuple: built in every command callback, on the lockstep path)."""

    kind: Kind
    payload: Any


class Inbox:
    """A first-in first-out queue with a count of commands put (one thread)."""

    def __init__(self) -> None:
        self._items: deque[Item] = deque()
        self._commands = 0
        self._received = 0

    @property
    def commands_received(self) -> int:
        """Commands put since the start."""
        return self._commands

    @property
    def received(self) -> int:
        """Items of any kind put since the start."""
        return self._received

    def __bool__(self) -> bool:
        """Tell whether anything waits to be taken."""
        return bool(self._items)

    def put(self, kind: Kind, payload: Any) -> None:
        """Queue an item."""
        self._items.append(Item(kind, payload))
        self._received += 1
        if kind is Kind.COMMAND:
            self._commands += 1

    def take_all(self) -> list[Item]:
        """Return every queued item, oldest first, and empty the queue."""
        items = list(self._items)
        self._items.clear()
        return items
