"""
Bounded logging of refusals: one short line per cause per interval, never the payload.

A refused message or request may be megabytes (a 1e6-element gain, a 1 MB string) or a file's
text; logging it whole turns every attacker into a log flood. Callers describe what they
refused with :func:`shape_of` (type, size, shape) and a reason they wrote themselves, and log
through :class:`RateLimitedLog`, which also cuts each line to MAX_LINE characters. No ROS
import: the nodes pass their logger's method.
"""
from __future__ import annotations

from collections.abc import Callable, Sized
from dataclasses import dataclass, field
import time

# The longest line a refusal may log (characters); longer text is cut and marked.
MAX_LINE = 240
# One line per cause at most this often (seconds); the lines held back are counted.
LOG_INTERVAL_S = 5.0


def clip(text: str, limit: int = MAX_LINE) -> str:
    """Return ``text`` on one line and at most ``limit`` characters (cut text ends in '…')."""
    one_line = ' '.join(str(text).split())
    if len(one_line) <= limit:
        return one_line
    return one_line[:limit - 1] + '…'


def shape_of(value: object) -> str:
    """Describe ``value`` by type and size only, e.g. 'double array of 1000000 entries'."""
    kind = type(value).__name__
    if isinstance(value, (str, bytes, bytearray)):
        return f'{kind} of {len(value)} characters'
    if isinstance(value, Sized):
        return f'{kind} of {len(value)} entries'
    return kind


@dataclass
class RateLimitedLog:
    """
    Log at most one line per cause per ``interval_s``; count what it held back.

    ``emit`` is the logger's method (e.g. ``node.get_logger().warning``). The first line of a
    cause is logged at once; later ones within the interval are counted, and the next line
    that is logged says how many were held back since.
    """

    emit: Callable[[str], object]
    interval_s: float = LOG_INTERVAL_S
    clock: Callable[[], float] = time.monotonic
    _last: dict[str, float] = field(default_factory=dict)
    _held: dict[str, int] = field(default_factory=dict)

    def __call__(self, cause: str, text: str) -> bool:
        """Log ``text`` under ``cause`` unless one was logged within the interval."""
        now = self.clock()
        last = self._last.get(cause)
        if last is not None and now - last < self.interval_s:
            self._held[cause] = self._held.get(cause, 0) + 1
            return False
        held = self._held.pop(cause, 0)
        since = 0.0 if last is None else now - last
        suffix = f' ({held} more like this in the last {since:.0f} s)' if held else ''
        self._last[cause] = now
        self.emit(clip(text) + suffix)
        return True

    def held_back(self, cause: str) -> int:
        """How many lines of ``cause`` are held back since the last one logged."""
        return self._held.get(cause, 0)
