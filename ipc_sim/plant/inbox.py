"""
Hand-over from ROS callbacks (the executor's thread) to the simulation loop (the main thread).

Callbacks only put what they received here; the loop takes it at a period boundary, so the
physics is touched by one thread only. The loop can wait for the next item (lockstep), and
counts commands so it can tell a command received after a given moment from an older one.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum
import threading
from typing import Any


class Kind(enum.Enum):
    """What an item carries."""

    COMMAND = 'command'          # float volts
    DISTURBANCE = 'disturbance'  # float newtons
    RESET = 'reset'              # None
    PARAMETERS = 'parameters'    # dict of parameter name -> value


@dataclass(frozen=True)
class Item:
    """One received thing."""

    kind: Kind
    payload: Any


class Inbox:
    """A thread-safe first-in first-out queue with a count of commands put."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._items: deque[Item] = deque()
        self._commands = 0

    @property
    def commands_received(self) -> int:
        """Commands put since the start."""
        return self._commands

    def put(self, kind: Kind, payload: Any) -> None:
        """Queue an item and wake a waiting loop."""
        with self._condition:
            self._items.append(Item(kind, payload))
            if kind is Kind.COMMAND:
                self._commands += 1
            self._condition.notify_all()

    def take_all(self) -> list[Item]:
        """Return every queued item, oldest first, and empty the queue."""
        with self._condition:
            items = list(self._items)
            self._items.clear()
        return items

    def wait(self, timeout: float) -> bool:
        """Wait until an item is queued or ``timeout`` s pass; True if one is there."""
        with self._condition:
            return self._condition.wait_for(lambda: bool(self._items), timeout)
