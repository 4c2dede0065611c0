"""
``ros2 run ipc_lmi foxglove``: a WebSocket client sees the robot's channels and live messages.

A plant (holding at its initial state, so publishing states and markers) and the foxglove node
(``port:=0``: any free port, read from its log) run as processes; this test is the Foxglove
client (the ``websockets`` package speaking the SDK's ``foxglove.sdk.v1`` subprotocol). The
messages it receives are the plant's CDR bytes, decoded here with rclpy.
"""
from __future__ import annotations

import asyncio
import json
from pathlib import Path
import re
import struct

from ipc_control.viewer.foxglove_topics import (
    check_port, HOST, MESSAGE_ENCODING, SCHEMA_ENCODING, served_topics, SUBPROTOCOL)
from ipc_lmi.contract import (
    CART_JOINT, JOINT_NAMES, JOINT_STATES_TOPIC, MARKER_FRAME, MARKERS_TOPIC, MOTOR_VOLTAGE_TOPIC,
    PENDULUM_JOINT)
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import load_physical_params
from ipc_sim.robot_description import build_urdf
from node_process import NodeProcess, run_executable
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray
import websockets

ROOT = Path(__file__).resolve().parent.parent
PHYSICAL = ROOT / 'config' / 'physical.yaml'
STARTUP_TIMEOUT = 30.0   # wall s for the nodes to start on a loaded machine
RECEIVE_TIMEOUT = 30.0
MESSAGE_DATA = 1         # binary opcode of a server's message: op, subscription, time, payload
HEADER = struct.Struct('<BIQ')
WANTED = {'/joint_states': JointState, '/robot_markers': MarkerArray,
          '/robot_description': String}

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


async def _client(port: int, per_topic: int) -> tuple[dict[str, dict], dict[str, list]]:
    """Connect, collect the advertised channels, subscribe to WANTED, receive messages."""
    async with websockets.connect(f'ws://{HOST}:{port}', subprotocols=[SUBPROTOCOL],
                                  max_size=None) as ws:
        channels: dict[str, dict] = {}
        while not set(WANTED) <= set(channels):
            reply = await asyncio.wait_for(ws.recv(), RECEIVE_TIMEOUT)
            if isinstance(reply, str) and json.loads(reply)['op'] == 'advertise':
                channels.update({c['topic']: c for c in json.loads(reply)['channels']})
        by_id = dict(enumerate(WANTED))
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': index, 'channelId': channels[topic]['id']} for index, topic in by_id.items()]}))
        received: dict[str, list] = {topic: [] for topic in WANTED}
        while min(len(v) for v in received.values()) < per_topic:
            reply = await asyncio.wait_for(ws.recv(), RECEIVE_TIMEOUT)
            if isinstance(reply, bytes) and reply[0] == MESSAGE_DATA:
                _, subscription, _ = HEADER.unpack_from(reply)
                topic = by_id[subscription]
                received[topic].append(deserialize_message(reply[HEADER.size:], WANTED[topic]))
        return channels, received


def test_a_websocket_client_gets_the_channels_and_live_messages(start_node) -> None:
    plant = start_node('plant', '--ros-args', '-p', f'physical_params_file:={PHYSICAL}', '-p',
                       'initial_state:=[0.1, 0.0, 0.05, 0.0]')
    bridge: NodeProcess = start_node('foxglove', '--ros-args', '-p', 'port:=0')
    assert bridge.wait_for_output('foxglove: serving', STARTUP_TIMEOUT), bridge.output()
    found = re.search(rf'ws://{re.escape(HOST)}:(\d+)', bridge.output())
    assert found, bridge.output()
    channels, received = asyncio.run(_client(int(found.group(1)), per_topic=1))
    # Every served topic is advertised with its ROS type and the schema to decode it.
    for served in served_topics():
        channel = channels['/' + served.topic.lstrip('/')]
        assert (channel['schemaName'], channel['encoding'], channel['schemaEncoding']) == (
            served.type_name, MESSAGE_ENCODING, SCHEMA_ENCODING)
        assert channel['schema'] == served.schema
    # Live: the held plant's states, its markers and the latched URDF.
    state = received['/joint_states'][-1]
    assert list(state.position) == pytest.approx([0.1, 0.05])
    markers = received['/robot_markers'][-1].markers
    assert markers and markers[0].header.frame_id == 'rail'
    assert received['/robot_description'][0].data == build_urdf(load_physical_params(PHYSICAL))
    assert plant.alive() and bridge.alive()
    assert bridge.stop() == 0, bridge.output()


def test_a_bad_or_busy_port_ends_the_node_with_one_fatal_line(start_node) -> None:
    result = run_executable('foxglove', ['--ros-args', '-p', 'port:=70000'], timeout=60.0)
    assert result.returncode == 1
    assert 'FATAL' in result.stdout + result.stderr and 'port' in result.stderr + result.stdout
    with pytest.raises(ConfigError, match='port must be an integer'):
        check_port(True)


def test_the_shipped_layout_shows_served_topics_in_the_marker_frame() -> None:
    layout = json.loads((ROOT / 'config' / 'foxglove_layout.json').read_text())
    served = {'/' + s.topic.lstrip('/') for s in served_topics()}
    panels = layout['configById']
    three_d = [config for key, config in panels.items() if key.startswith('3D!')]
    assert len(three_d) == 1 and three_d[0]['followTf'] == MARKER_FRAME
    assert set(three_d[0]['topics']) == {'/' + MARKERS_TOPIC}
    paths = [path['value'] for key, config in panels.items() if key.startswith('Plot!')
             for path in config['paths']]
    # x and theta are the joints' positions in the contract's order, V the command.
    assert paths == [f'/{JOINT_STATES_TOPIC}.position[{JOINT_NAMES.index(CART_JOINT)}]',
                     f'/{JOINT_STATES_TOPIC}.position[{JOINT_NAMES.index(PENDULUM_JOINT)}]',
                     f'/{MOTOR_VOLTAGE_TOPIC}.data']
    assert {path.split('.')[0] for path in paths} <= served

    def leaves(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict)
        return leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(panels), 'every panel is placed once'
