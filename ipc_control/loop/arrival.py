"""
When a state taken at a deadline came: its receive stamp on the monotonic clock. No ROS here.

The controller's loop thread takes the states that came since its last poll only at each
deadline, so the take time says nothing about a state's age. The middleware stamps each message
as it receives it (rmw ``received_timestamp``, ns on the system clock); :class:`PollWindow`
maps that stamp onto the monotonic clock with the offset between the two clocks read at the
poll, and keeps it within what is certain: after the previous poll (what came before was taken
then), not after this one, and in order. A missing stamp (0) counts as the poll time.
"""
from __future__ import annotations

import time
from typing import Callable

NS = 1e-9


class PollWindow:
    """Arrival times (monotonic s) of the messages taken by one poll after another."""

    def __init__(self, realtime_ns: Callable[[], int] = time.time_ns,
                 monotonic_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._realtime_ns = realtime_ns
        self._monotonic_ns = monotonic_ns
        self._offset_ns = 0       # system clock minus monotonic clock, read at the poll
        self._earliest: float | None = None   # the previous poll's time (s)
        self._now: float | None = None        # this poll's time (s)
        self._last = float('-inf')   # the latest arrival given

    def begin(self, now: float) -> None:
        """Start a poll at ``now`` (monotonic s); the previous one's time bounds the arrivals."""
        self._earliest = self._now
        self._offset_ns = self._realtime_ns() - self._monotonic_ns()
        self._now = now

    def arrival(self, received_ns: int) -> float:
        """Return when a message stamped ``received_ns`` (system clock) came, monotonic s."""
        now = self._now
        if now is None:
            raise RuntimeError('PollWindow.arrival before begin: no poll is open')
        if received_ns <= 0:
            came = now
        else:
            came = min((received_ns - self._offset_ns) * NS, now)
            if self._earliest is not None:
                came = max(came, self._earliest)
        came = max(came, self._last)
        self._last = came
        return came
