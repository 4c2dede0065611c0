"""
The process helpers of the tests: the package's own (ipc_control.demo.processes).

Also the one way to spin a test's own node until something holds: ``spin_until`` of
``ipc_lmi.ros.runner``, the same the tools and benchmarks use; and how a lockstep run waits
for discovery before it starts (``ReaderCounts``, ``set_pause_at``).
"""
from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray
from ipc_control.demo.processes import (  # noqa: F401
    executable, NodeProcess, ros_env, run_executable, wait_until)
from ipc_lmi.contract import DIAGNOSTICS_TOPIC, PLANT_NODE
from ipc_lmi.ros.runner import spin_until  # noqa: F401
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient


class ReaderCounts:
    """
    The readers each writer has matched, as the plant and the controller report them.

    They are on ``/diagnostics`` (``joint_states_readers``, ``motor_voltage_readers``, ...). A
    lockstep run started before every writer matched its readers loses what it sent before:
    volatile topics deliver nothing sent before the match, and a run of seconds of plant time
    may be over in less wall time than discovery takes on a loaded machine. Start the plant
    paused (``pause_at:=0.0``), wait for ``matched``, then let it go.
    """

    def __init__(self, node: Node, needed: Mapping[str, int]) -> None:
        self.needed = dict(needed)
        self.counts: dict[str, int] = {}
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.counts.update({key: int(values[key]) for key in self.needed if key in values})

    def matched(self) -> bool:
        """Tell whether every writer reported at least its needed readers."""
        return all(self.counts.get(key, 0) >= count for key, count in self.needed.items())


def set_pause_at(node: Node, pause_at: float, timeout: float = 60.0) -> None:
    """Set the plant's ``pause_at`` (negative: run on) and check that it took."""
    client = AsyncParameterClient(node, PLANT_NODE)
    assert client.wait_for_services(timeout_sec=timeout)
    future = client.set_parameters([Parameter('pause_at', value=pause_at)])
    assert spin_until(node, future.done, timeout)
    assert future.result().results[0].successful, future.result().results[0].reason
