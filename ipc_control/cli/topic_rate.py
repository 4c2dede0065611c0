"""
``ros2 topic hz``'s arithmetic (ros2topic's ROSTopicHz), handed only receive times: no ROS.

Each message's receive time (ns) adds the interval since the previous one to a window of the
last ``window`` intervals; ``report`` gives a line about once a second of those times, as
ros2topic prints it.
"""
from __future__ import annotations

from collections import deque
import math

DEFAULT_WINDOW = 10000   # ros2 topic hz's default --window
REPORT_PERIOD_NS = 1_000_000_000


class RateWindow:
    """Intervals between receive times, and the rate report of ros2topic's hz verb."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        if window < 1:
            raise ValueError(f'window must be >= 1, got {window}')
        self._times: deque[int] = deque(maxlen=window)
        self._first_ns = -1
        self._last_ns = 0
        self._printed_ns = 0

    def add(self, now_ns: int) -> None:
        """Count one message received at ``now_ns``; a clock that went back restarts."""
        if now_ns == 0:
            self._times.clear()
            return
        if self._first_ns < 0 or self._first_ns > now_ns:
            self._first_ns = now_ns
            self._times.clear()
        else:
            self._times.append(now_ns - self._last_ns)
        self._last_ns = now_ns

    def report(self) -> str | None:
        """Return the two lines ros2topic prints, once a second of receive time; else None."""
        if not self._times:
            return None
        if self._printed_ns == 0:
            self._printed_ns = self._last_ns
            return None
        if self._last_ns < self._printed_ns + REPORT_PERIOD_NS:
            return None
        times = list(self._times)
        n = len(times)
        mean = sum(times) / n
        rate = 1.0 / mean if mean > 0.0 else 0.0
        std_dev = math.sqrt(sum((t - mean) ** 2 for t in times) / n)
        self._printed_ns = self._last_ns
        return ('average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s'
                % (rate * 1e9, min(times) * 1e-9, max(times) * 1e-9, std_dev * 1e-9, n))
