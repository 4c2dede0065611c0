"""A retune survives a gain service restart when persist_file is set (issue 14 item 8)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from ipc_control.design.persist import load_design, save_design
from ipc_control.design.request import DESIGN_PARAMETERS
from ipc_lmi.contract import GAIN_TOPIC
from ipc_lmi.errors import ConfigError
from node_process import NodeProcess, spin_until
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

START_TIMEOUT = 60.0
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RETUNED_Q = [400.0, 1.0, 2000.0, 1.0]   # K_x doubles to 20 (K_x = sqrt(q_x / r))


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    path = tmp_path / 'deep' / 'design.yaml'
    save_design(path, {'q': RETUNED_Q, 'r': 1.0, 'q_full': []}, [20.0, 21.9, 73.0, 11.6])
    values, saved = load_design(path, DESIGN_PARAMETERS)
    assert values == {'q': RETUNED_Q, 'r': 1.0, 'q_full': []} and saved
    assert load_design(tmp_path / 'none.yaml', DESIGN_PARAMETERS) is None
    path.write_text('just: text\n')
    with pytest.raises(ConfigError, match='design'):
        load_design(path, DESIGN_PARAMETERS)


@pytest.mark.ros
def test_a_retune_survives_a_restart(start_node: Callable[..., NodeProcess], ros_node: Node,
                                     tmp_path: Path) -> None:
    path = tmp_path / 'design.yaml'
    gains: list[list[float]] = []
    ros_node.create_subscription(Float64MultiArray, GAIN_TOPIC,
                                 lambda msg: gains.append(list(msg.data)), LATCHED)
    first = start_node('gain_service', '--ros-args', '-p', f'persist_file:={path}')
    assert spin_until(ros_node, lambda: gains, START_TIMEOUT), first.output()
    assert gains[-1][0] == pytest.approx(10.0, rel=1e-3)
    client = AsyncParameterClient(ros_node, 'gain_service')
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    future = client.set_parameters([Parameter('q', value=RETUNED_Q)])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=30.0)
    assert future.result().results[0].successful, future.result().results[0].reason
    assert spin_until(ros_node, lambda: gains[-1][0] == pytest.approx(20.0, rel=1e-3), 10.0)
    assert path.exists()
    assert first.stop() == 0
    gains.clear()
    second = start_node('gain_service', '--ros-args', '-p', f'persist_file:={path}')
    assert spin_until(ros_node, lambda: gains, START_TIMEOUT), second.output()
    assert gains[-1][0] == pytest.approx(20.0, rel=1e-3), 'the restart reverted the retune'
    assert 'restored the design' in second.output()
    client = AsyncParameterClient(ros_node, 'gain_service')
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    future = client.get_parameters(['q'])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=30.0)
    assert list(future.result().values[0].double_array_value) == RETUNED_Q
