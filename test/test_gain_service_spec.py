"""The gain service switches live to the spec-designed gain file and back (issue 13)."""
from __future__ import annotations

from typing import Callable

from ipc_control.design.gain_file import read_gain_file
from ipc_lmi.contract import GAIN_TOPIC
from ipc_lmi.physical import default_config_dir
from ipc_lmi.ros.wire import LATCHED_QOS
from node_process import NodeProcess, spin_until
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0
SET_TIMEOUT = 30.0
# The design of the shipped parameters (LQR of the paper's Q, R): K[0] = sqrt(q[0] / r) = 10
# exactly, which the polished plain design gives to 1e-12; rel 1e-4 is the CARE bar.
PAPER_K0 = 10.0


def set_parameter(node: Node, client: AsyncParameterClient, name: str, value: object):
    future = client.set_parameters([Parameter(name, value=value)])
    rclpy.spin_until_future_complete(node, future, timeout_sec=SET_TIMEOUT)
    assert future.done(), f'setting {name} timed out'
    return future.result().results[0]


def test_start_on_the_spec_gain_then_back_to_the_design_live(
        start_node: Callable[..., NodeProcess], ros_node: Node) -> None:
    spec = read_gain_file(default_config_dir() / 'gain_spec.yaml').K
    gains: list[np.ndarray] = []
    ros_node.create_subscription(Float64MultiArray, GAIN_TOPIC,
                                 lambda msg: gains.append(np.array(msg.data)), LATCHED_QOS)
    service = start_node('gain_service', '--ros-args', '-p', 'gain_file:=gain_spec.yaml')
    assert spin_until(ros_node, lambda: gains, START_TIMEOUT), service.output()
    # The file's gain is published as written (YAML floats round-trip exactly).
    assert np.array_equal(gains[-1], spec)
    client = AsyncParameterClient(ros_node, 'gain_service')
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    refused = set_parameter(ros_node, client, 'q', [400.0, 1.0, 2000.0, 1.0])
    assert not refused.successful and 'gain_file' in refused.reason
    back = set_parameter(ros_node, client, 'gain_file', '')
    assert back.successful, back.reason
    assert spin_until(ros_node, lambda: gains[-1][0] == pytest.approx(PAPER_K0, rel=1e-4),
                      SET_TIMEOUT), gains[-1]
    again = set_parameter(ros_node, client, 'gain_file', 'gain_spec.yaml')
    assert again.successful, again.reason
    assert spin_until(ros_node, lambda: np.array_equal(gains[-1], spec), SET_TIMEOUT)
    bad = set_parameter(ros_node, client, 'gain_file', '/nonexistent/gain.yaml')
    assert not bad.successful and 'cannot read' in bad.reason
    assert np.array_equal(gains[-1], spec), 'a refused file changed the gain'
