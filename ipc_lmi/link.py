"""
A lossy, delaying link in user space: the fault-injection core of the ``relay`` node. No ROS.

``tc netem`` is not available on these machines (no ``sch_netem``), and Fast DDS talks over
shared memory between local processes anyway, so faults are injected by a relay that sits on a
topic. :class:`LinkEmulator` decides, for every message handed to it, whether it is dropped,
when it is delivered (a fixed delay plus uniform jitter), whether it is delivered twice and
whether it is held back so that later messages overtake it. The relay node only moves the
bytes; this class is deterministic for a given seed and clock, and is tested directly.
"""
from __future__ import annotations

from dataclasses import dataclass
import heapq
import itertools
import math
import random
from typing import Generic, TypeVar

from ipc_lmi.errors import ConfigError

Payload = TypeVar('Payload')
# A reordered message is held back by this much more (1.5 periods of the fastest stream
# here, 5 ms, so the next message overtakes it).
REORDER_HOLD_S = 0.0075


@dataclass(frozen=True)
class LinkFaults:
    """Fault rates (probabilities per message, 0..1) and delays (s) of one link."""

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0

    def __post_init__(self) -> None:
        for name in ('loss', 'duplicate', 'reorder'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f'{name} must be a probability in [0, 1], got {value!r}')
        for name in ('delay', 'jitter'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and 0.0 <= value <= 10.0):
                raise ConfigError(f'{name} must be in [0, 10] s, got {value!r}')

    def describe(self) -> str:
        """Return a one-line summary, e.g. for a log or a report table."""
        return (f'loss {self.loss:.1%}, delay {self.delay * 1e3:g} ms, jitter '
                f'{self.jitter * 1e3:g} ms, duplicate {self.duplicate:.1%}, reorder '
                f'{self.reorder:.1%}')


@dataclass
class LinkCounters:
    """What the link did: messages in, dropped, duplicated, reordered, delivered."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0


class LinkEmulator(Generic[Payload]):
    """Queue messages with their fault decisions; hand them out when they are due."""

    def __init__(self, faults: LinkFaults, seed: int = 0) -> None:
        self.faults = faults
        self.counters = LinkCounters()
        self._random = random.Random(seed)
        self._queue: list[tuple[float, int, Payload]] = []
        self._order = itertools.count()  # ties keep arrival order

    def _delay(self) -> float:
        return self.faults.delay + self._random.uniform(0.0, self.faults.jitter)

    def push(self, payload: Payload, now: float) -> None:
        """Take one message that arrived at ``now`` (s, any monotonic clock)."""
        faults, counters = self.faults, self.counters
        counters.received += 1
        if self._random.random() < faults.loss:
            counters.dropped += 1
            return
        due = now + self._delay()
        if self._random.random() < faults.reorder:
            counters.reordered += 1
            due += REORDER_HOLD_S + faults.delay
        heapq.heappush(self._queue, (due, next(self._order), payload))
        if self._random.random() < faults.duplicate:
            counters.duplicated += 1
            heapq.heappush(self._queue, (now + self._delay(), next(self._order), payload))

    def pop_due(self, now: float) -> list[Payload]:
        """Return the messages due at ``now``, in delivery order."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self.counters.delivered += len(out)
        return out

    def next_due(self) -> float | None:
        """Return when the next message is due, None if none is queued."""
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        """Return the number of messages waiting."""
        return len(self._queue)
