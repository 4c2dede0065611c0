"""
A retune survives a gain service restart when persist_file is set (issue 14 item 8).

Persistence is off unless asked for, and keyed by the node's fully qualified name: two gain
services given the same persist_file (one shipped params file for /robot1 and /robot2) each
save to and restore from a file of their own, never each other's.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from ipc_control.design.persist import load_design, node_file, save_design
from ipc_control.design.request import DESIGN_PARAMETERS
from ipc_lmi.contract import GAIN_TOPIC
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import default_config_dir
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
PAPER_Q = [100.0, 1.0, 2000.0, 1.0]
RETUNED_Q = [400.0, 1.0, 2000.0, 1.0]   # K_x doubles to 20 (K_x = sqrt(q_x / r))
ROBOT1, ROBOT2 = '/robot1/gain_service', '/robot2/gain_service'
GAIN = [20.0, 21.9, 73.0, 11.6]


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    path = tmp_path / 'deep' / 'design.yaml'
    save_design(path, {'q': RETUNED_Q, 'r': 1.0, 'q_full': []}, GAIN, node=ROBOT1)
    values, saved = load_design(path, DESIGN_PARAMETERS, node=ROBOT1)
    assert values == {'q': RETUNED_Q, 'r': 1.0, 'q_full': []} and saved
    assert load_design(tmp_path / 'none.yaml', DESIGN_PARAMETERS, node=ROBOT1) is None
    path.write_text('just: text\n')
    with pytest.raises(ConfigError, match='design'):
        load_design(path, DESIGN_PARAMETERS, node=ROBOT1)


def test_each_node_has_a_file_of_its_own(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv('IPC_TEST_DIR', str(tmp_path))
    setting = '$IPC_TEST_DIR/design.yaml'
    assert node_file(setting, ROBOT1) == tmp_path / 'design.robot1.gain_service.yaml'
    assert node_file(setting, '/gain_service') == tmp_path / 'design.gain_service.yaml'
    assert node_file(setting, '/a/b_c/gs') == tmp_path / 'design.a.b_c.gs.yaml'
    assert len({node_file(setting, n) for n in (ROBOT1, ROBOT2, '/gain_service',
                                                '/robot1_gain_service')}) == 4
    with pytest.raises(ConfigError, match='names no file'):
        node_file('/', ROBOT1)


def test_two_nodes_with_one_setting_never_restore_each_other(tmp_path: Path) -> None:
    setting = str(tmp_path / 'design.yaml')
    save_design(node_file(setting, ROBOT1), {'q': RETUNED_Q}, GAIN, node=ROBOT1)
    assert load_design(node_file(setting, ROBOT2), DESIGN_PARAMETERS, node=ROBOT2) is None
    assert load_design(node_file(setting, ROBOT1), DESIGN_PARAMETERS,
                       node=ROBOT1)[0] == {'q': RETUNED_Q}
    # A file of another node, copied or pointed at, is refused rather than restored.
    (tmp_path / 'design.robot2.gain_service.yaml').write_bytes(
        node_file(setting, ROBOT1).read_bytes())
    with pytest.raises(ConfigError, match='belongs to node'):
        load_design(node_file(setting, ROBOT2), DESIGN_PARAMETERS, node=ROBOT2)
    # A file of before the node was recorded (e.g. the old shared one) is refused too.
    save_design(tmp_path / 'old.yaml', {'q': RETUNED_Q}, GAIN, node=ROBOT1)
    text = (tmp_path / 'old.yaml').read_text().replace(f'node: {ROBOT1}\n', '')
    (tmp_path / 'old.yaml').write_text(text)
    with pytest.raises(ConfigError, match='belongs to node None'):
        load_design(tmp_path / 'old.yaml', DESIGN_PARAMETERS, node=ROBOT1)


def _get_q(node: Node, target: str) -> list[float]:
    client = AsyncParameterClient(node, target)
    assert client.wait_for_services(timeout_sec=START_TIMEOUT), target
    future = client.get_parameters(['q'])
    rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
    return list(future.result().values[0].double_array_value)


@pytest.mark.ros
def test_a_retune_survives_a_restart_and_stays_with_its_robot(
        start_node: Callable[..., NodeProcess], ros_node: Node, tmp_path: Path) -> None:
    """Two robots, the shipped params file and one persist_file: each restores its own."""
    setting = str(tmp_path / 'design.yaml')
    shipped = str(default_config_dir() / 'gain_service.yaml')
    gains: dict[str, list[list[float]]] = {ROBOT1: [], ROBOT2: []}
    for fqn, received in gains.items():
        ros_node.create_subscription(
            Float64MultiArray, f'{fqn.rsplit("/", 1)[0]}/{GAIN_TOPIC}',
            lambda msg, received=received: received.append(list(msg.data)), LATCHED)

    def start_both() -> dict[str, NodeProcess]:
        procs = {fqn: start_node('gain_service', '--ros-args', '-r',
                                 f'__ns:={fqn.rsplit("/", 1)[0]}', '--params-file', shipped,
                                 '-p', f'persist_file:={setting}') for fqn in gains}
        for fqn, proc in procs.items():
            assert spin_until(ros_node, lambda: gains[fqn], START_TIMEOUT), proc.output()
            assert f'persistence on: the accepted design of {fqn} is saved to ' \
                   f'{node_file(setting, fqn)}' in proc.output(), proc.output()
        return procs

    first = start_both()
    assert all(g[-1][0] == pytest.approx(10.0, rel=1e-3) for g in gains.values())
    client = AsyncParameterClient(ros_node, ROBOT1)
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    future = client.set_parameters([Parameter('q', value=RETUNED_Q)])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=30.0)
    assert future.result().results[0].successful, future.result().results[0].reason
    assert spin_until(ros_node, lambda: gains[ROBOT1][-1][0] == pytest.approx(20.0, rel=1e-3),
                      10.0)
    assert node_file(setting, ROBOT1).exists() and not node_file(setting, ROBOT2).exists()
    assert not Path(setting).exists(), 'the setting itself is no node file'
    assert all(proc.stop() == 0 for proc in first.values())
    for received in gains.values():
        received.clear()
    second = start_both()
    assert gains[ROBOT1][-1][0] == pytest.approx(20.0, rel=1e-3), 'the restart reverted it'
    assert 'restored the design' in second[ROBOT1].output()
    assert _get_q(ros_node, ROBOT1) == RETUNED_Q
    # robot2 never retuned: it starts from its parameters, not from robot1's design.
    assert gains[ROBOT2][-1][0] == pytest.approx(10.0, rel=1e-3), second[ROBOT2].output()
    assert 'restored the design' not in second[ROBOT2].output()
    assert 'no saved design at ' in second[ROBOT2].output()
    assert _get_q(ros_node, ROBOT2) == PAPER_Q


@pytest.mark.ros
def test_the_shipped_file_leaves_persistence_off(start_node: Callable[..., NodeProcess],
                                                 tmp_path: Path) -> None:
    proc = start_node('gain_service', '--ros-args', '--params-file',
                      str(default_config_dir() / 'gain_service.yaml'),
                      env={'HOME': str(tmp_path)})
    assert proc.wait_for_output('initial design', START_TIMEOUT), proc.output()
    assert 'persistence off (persist_file is empty)' in proc.output()
    assert proc.stop() == 0
    assert not any(tmp_path.rglob('*.yaml')), 'nothing is saved with the shipped file'
