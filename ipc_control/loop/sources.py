"""
Which publishers on a topic are not the node the controller is bound to.

Pure: works on the (node name, node namespace) pairs that ``get_publishers_info_by_topic``
lists. The ROS graph can list a publisher before it knows the publisher's node: rmw then names
it ``_NODE_NAME_UNKNOWN_`` (Jazzy's rmw_fastrtps, checked against rmw_dds_common 3.1). Such a
publisher is *undecided*, neither bound nor foreign, until its name arrives; one still unnamed
after ``UNKNOWN_NAME_GRACE_S`` (a DDS writer that is no ROS node, or a stuck discovery) counts as
foreign. Without the grace, the bound gain service's first gain was refused as foreign while the
graph was still learning its name (seen under load).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable, Iterable

UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'
UNKNOWN_NODE_NAMESPACE = '_NODE_NAMESPACE_UNKNOWN_'
# Discovery names a new node within a few heartbeats on loopback; 1 s is ample even under load
# and short next to the watchdog, so a gain offered meanwhile is judged at most this late.
UNKNOWN_NAME_GRACE_S = 1.0


@dataclass(frozen=True)
class SourceVerdict:
    """Publishers other than the bound node (full names), and whether one is still unnamed."""

    foreign: tuple[str, ...]
    undecided: bool


class SourceCheck:
    """Judge a topic's publishers against the one node (name and namespace) it should have."""

    def __init__(self, bound_name: str, bound_namespace: str,
                 grace_s: float = UNKNOWN_NAME_GRACE_S) -> None:
        self.bound_name = bound_name
        self.bound_namespace = bound_namespace
        self.grace_s = grace_s
        self._unnamed_since: float | None = None

    def check(self, publishers: Iterable[tuple[str, str]], now: float) -> SourceVerdict:
        """Return the verdict on ``publishers`` seen at ``now`` (monotonic seconds)."""
        foreign, unnamed = [], False
        for name, namespace in publishers:
            if name == self.bound_name and namespace == self.bound_namespace:
                continue
            if name == UNKNOWN_NODE_NAME or namespace == UNKNOWN_NODE_NAMESPACE:
                unnamed = True
                continue
            foreign.append(namespace.rstrip('/') + '/' + name)
        since = None
        if unnamed:
            since = now if self._unnamed_since is None else self._unnamed_since
        self._unnamed_since = since
        undecided = since is not None and now - since < self.grace_s
        if unnamed and not undecided:
            foreign.append(f'an unnamed node (no node name for {self.grace_s:g} s)')
        return SourceVerdict(tuple(sorted(foreign)), undecided)


# rmw's value for "this middleware does not number its messages" (rmw/types.h).
SEQUENCE_UNSUPPORTED = 0
# How far ahead of the bound series' last number a message may be and still be its next: the
# states lost in between (best effort, a lossy link). 1000 is 5 s at 200 Hz.
SEQUENCE_WINDOW = 1000


class PublisherSeries:
    """
    Take states from one publisher only, told apart by its message numbers.

    Jazzy's rclpy gives a subscription callback no publisher id, but every message comes with
    its ``publication_sequence_number``: each publisher numbers its own messages 1, 2, 3, ...
    The series is the numbers of the states used. A message is admitted (then checked like
    any state) only if its number is ahead of the series' last by at most ``window`` (later
    messages of the same publisher, some lost in between); only a message that gave a valid
    state moves the series on (``took``). Another publisher's numbers run on their own count
    and fall outside the window, message by message: a ``ros2 topic pub`` beside a running
    plant, a replayed bag. A fast flood whose count runs through the window meanwhile is
    checked as states are (and dropped when invalid) and cannot carry the series away with
    invalid states. With no state taken for ``rebind_after_s``, the next valid one binds
    afresh (a restarted plant counts from 1 again; by then the watchdog has latched). A
    publisher that sends plausible states numbered into the window on purpose is not caught
    (docs/security.md).
    """

    def __init__(self, rebind_after_s: float, window: int = SEQUENCE_WINDOW) -> None:
        self.rebind_after_s = rebind_after_s
        self.window = window
        self.dropped = 0
        self.binds = 0
        self._last: int | None = None
        self._last_time = 0.0

    def unbound(self, now: float) -> bool:
        """Tell whether the next valid state binds afresh (none taken for rebind_after_s)."""
        return self._last is None or now - self._last_time > self.rebind_after_s

    def admits(self, number: int, now: float) -> bool:
        """Tell whether message ``number``, received at ``now`` (s), may be the series' next."""
        if number == SEQUENCE_UNSUPPORTED or self.unbound(now):
            return True
        assert self._last is not None
        if self._last < number <= self._last + self.window:
            return True
        self.dropped += 1
        return False

    def took(self, number: int, now: float) -> None:
        """Note that message ``number`` gave the state in use: the series goes on from it."""
        if number == SEQUENCE_UNSUPPORTED:
            return
        if self.unbound(now):
            self.binds += 1
        self._last, self._last_time = number, now


# What the graph says about the writer (publisher GID) of one message.
WRITER_BOUND = 'bound'                # listed under the bound node's name and namespace
WRITER_FOREIGN = 'foreign'            # listed under another node
WRITER_UNIDENTIFIED = 'unidentified'  # not listed, or listed without a node name yet
# A writer the graph cannot name yet is asked about again at most this often (s): a flood from
# an unnamed writer costs one graph query per interval, not one per message.
GRAPH_RETRY_S = 0.01
# Writers remembered at most (a bound on memory whatever joins and leaves the domain).
MAX_WRITERS = 256

GraphEntry = tuple[bytes, str, str]  # (endpoint GID, node name, node namespace)


class WriterJudge:
    """
    Tell from the ROS graph whether a message's writer (its GID) is the bound node.

    The GID of each message comes with it (ipc_lmi/ros/gid_subscription.py); the graph
    (``get_publishers_info_by_topic``) lists each writer's GID with its node's name. A writer
    is judged when its message is: a writer the graph does not list under the bound node at
    that moment is not the bound node, whatever happens later (one that published and left is
    never taken for it). A named verdict is kept (a writer never changes its node); an
    unidentified one is asked again at most every ``retry_s``.
    """

    def __init__(self, bound_name: str, bound_namespace: str,
                 retry_s: float = GRAPH_RETRY_S) -> None:
        self.bound_name = bound_name
        self.bound_namespace = bound_namespace
        self.retry_s = retry_s
        self._named: dict[bytes, tuple[str, str]] = {}   # GID -> (verdict, full node name)
        self._asked_at = -math.inf

    def learn(self, graph: Iterable[GraphEntry], now: float) -> None:
        """Take the graph's current writers; forget the writers it no longer lists."""
        named: dict[bytes, tuple[str, str]] = {}
        for gid, name, namespace in graph:
            if name == UNKNOWN_NODE_NAME or namespace == UNKNOWN_NODE_NAMESPACE:
                continue
            bound = name == self.bound_name and namespace == self.bound_namespace
            named[bytes(gid)] = (WRITER_BOUND if bound else WRITER_FOREIGN,
                                 namespace.rstrip('/') + '/' + name)
            if len(named) >= MAX_WRITERS:
                break
        self._named = named
        self._asked_at = now

    def judge(self, gid: bytes, now: float,
              graph: Callable[[], Iterable[GraphEntry]]) -> tuple[str, str]:
        """Return (verdict, node name or '') of the writer ``gid``, asking ``graph`` if need be."""
        known = self._named.get(gid)
        if known is None and now - self._asked_at >= self.retry_s:
            self.learn(graph(), now)
            known = self._named.get(gid)
        return known if known is not None else (WRITER_UNIDENTIFIED, '')
