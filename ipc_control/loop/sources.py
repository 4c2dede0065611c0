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
from typing import Iterable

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
        if not unnamed:
            self._unnamed_since = None
        elif self._unnamed_since is None:
            self._unnamed_since = now
        undecided = unnamed and now - self._unnamed_since < self.grace_s
        if unnamed and not undecided:
            foreign.append(f'an unnamed node (no node name for {self.grace_s:g} s)')
        return SourceVerdict(tuple(sorted(foreign)), undecided)
