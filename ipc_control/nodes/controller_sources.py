"""
The controller's view of who publishes on ``joint_states`` and ``gain`` (ROS graph queries).

The decisions are pure (``ipc_control/loop/sources.py``: ``SourceCheck`` names foreign
publishers, ``WriterJudge`` tells whether one message's writer GID is the bound node); this
asks the graph for them. The bound nodes are ``state_source_node`` and ``gain_source_node`` in
the controller's namespace (docs/security.md, what identifies the plant and the gain service).
"""
from __future__ import annotations

import time
from typing import Callable

from ipc_control.loop.controller_core import ControllerCore
from ipc_control.loop.sources import GraphEntry, SourceCheck, SourceVerdict, WriterJudge
from ipc_lmi.contract import GAIN_TOPIC, JOINT_STATES_TOPIC
from ipc_lmi.ros.gid_subscription import graph_writers
from rclpy.node import Node


class ControllerSources:
    """Judge the publishers and the message writers of the controller's two inputs."""

    def __init__(self, node: Node, core: ControllerCore, state_source: str,
                 gain_source: str) -> None:
        self._node = node
        self._core = core
        namespace = node.get_namespace()
        bound = {JOINT_STATES_TOPIC: state_source, GAIN_TOPIC: gain_source}
        self._checks = {topic: SourceCheck(name, namespace) for topic, name in bound.items()}
        # A gain's writer is asked about every time (gains are rare); a state's at most every
        # GRAPH_RETRY_S while the graph cannot name it (a flood costs no query per message).
        self._judges = {JOINT_STATES_TOPIC: WriterJudge(state_source, namespace),
                        GAIN_TOPIC: WriterJudge(gain_source, namespace, retry_s=0.0)}

    def writers(self, topic: str) -> list[GraphEntry]:
        """Return (GID, node name, namespace) of each publisher on ``topic`` now."""
        return graph_writers(self._node, self._node.resolve_topic_name(topic))

    def verdict(self, topic: str) -> SourceVerdict:
        """Judge the publishers on ``topic`` against its bound node; note the foreign ones."""
        return self._core.note_foreign(topic, self._checks[topic].check(
            ((name, namespace) for _, name, namespace in self.writers(topic)),
            time.monotonic()))

    def state_writer(self, gid: bytes, wall: float) -> str:
        """Return the verdict (WRITER_*) on the writer of one state message."""
        return self._judges[JOINT_STATES_TOPIC].judge(
            gid, wall, lambda: self.writers(JOINT_STATES_TOPIC))[0]

    def gain_writer(self, gid: bytes) -> Callable[[], tuple[str, str]]:
        """Return how to judge the writer of one gain: by the graph at the time it is asked."""
        judge = self._judges[GAIN_TOPIC]
        return lambda: judge.judge(gid, time.monotonic(), lambda: self.writers(GAIN_TOPIC))
