"""
GidSubscription: each message with its writer's GID, taken by an executor or polled.

In this process: a publisher and a subscription on a topic of the test's own. The GID a message
comes with must be the one the graph lists for its writer (``graph_writers``), and a polled
subscription is never taken by an executor: only ``poll`` takes, in order, at most its limit.
"""
from __future__ import annotations

from typing import Any

from ipc_lmi.contract import EXECUTORS
from ipc_lmi.ros.gid_subscription import (
    GidSubscription, graph_writers, PUBLISHER_GID, RECEIVED_TIMESTAMP, SEQUENCE_NUMBER)
from ipc_lmi.ros.runner import make_executor
from node_process import wait_until
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

pytestmark = pytest.mark.ros

QOS = QoSProfile(depth=64)
WAIT_S = 30.0   # wall s for discovery and delivery on a loaded machine


def _topic(node: Any, kind: str) -> str:
    return f'/gid_{kind}_{node.get_name()}'


def _spin(executor: Any, predicate: Any, timeout: float) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or ``timeout`` wall s pass; return it."""
    return wait_until(lambda: bool(executor.spin_once(timeout_sec=0.05) or predicate()),
                      timeout, step=0.0)


def test_an_executor_takes_each_message_with_its_writers_gid(ros_node) -> None:
    topic = _topic(ros_node, 'executor')
    got: list[tuple[str, dict[str, Any]]] = []
    subscription = GidSubscription(ros_node, String, topic,
                                   lambda msg, info: got.append((msg.data, info)), QOS)
    publisher = ros_node.create_publisher(String, topic, QOS)
    executor = make_executor(EXECUTORS[0])
    executor.add_node(ros_node)
    try:
        assert wait_until(lambda: subscription.get_publisher_count() == 1, WAIT_S)
        for k in range(3):
            publisher.publish(String(data=f'm{k}'))
        assert _spin(executor, lambda: len(got) == 3, WAIT_S)
    finally:
        executor.remove_node(ros_node)
        subscription.destroy()
    (gid, *_), = graph_writers(ros_node, topic)
    assert [data for data, _ in got] == ['m0', 'm1', 'm2']
    assert all(info[PUBLISHER_GID] == gid for _, info in got)
    assert [info[SEQUENCE_NUMBER] for _, info in got] == [1, 2, 3]


@pytest.mark.parametrize('kind', EXECUTORS)
def test_a_polled_subscription_is_taken_by_poll_only(ros_node, kind: str) -> None:
    topic = _topic(ros_node, f'polled_{kind}')
    got: list[tuple[bytes, dict[str, Any]]] = []
    subscription = GidSubscription(ros_node, String, topic,
                                   lambda data, info: got.append((data, info)), QOS, raw=True,
                                   polled=True)
    publisher = ros_node.create_publisher(String, topic, QOS)
    executor = make_executor(kind)
    executor.add_node(ros_node)
    try:
        assert wait_until(lambda: subscription.get_publisher_count() == 1, WAIT_S)
        for k in range(5):
            publisher.publish(String(data=f'm{k}'))
        # The executor spins with the messages waiting and takes none of them.
        _spin(executor, lambda: False, 1.0)
        assert got == []
        taken: list[int] = []
        assert wait_until(lambda: bool(taken.append(subscription.poll(2)) or
                                       sum(taken) == 5), WAIT_S)
    finally:
        executor.remove_node(ros_node)
        subscription.destroy()
        subscription.destroy()   # idempotent
    assert max(taken) <= 2   # the limit bounds each poll
    assert [deserialize_message(data, String).data for data, _ in got] == [
        f'm{k}' for k in range(5)]
    (gid, *_), = graph_writers(ros_node, topic)
    assert all(info[PUBLISHER_GID] == gid for _, info in got)
    assert all(info[RECEIVED_TIMESTAMP] > 0 for _, info in got)
    assert subscription.poll(10) == 0   # destroyed: nothing is taken
