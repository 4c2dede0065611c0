"""
The ``foxglove`` node: the robot's topics, live, over the Foxglove WebSocket protocol.

Usage::

    ros2 run ipc_lmi foxglove [--ros-args -p port:=8765]

then in the Foxglove app (desktop or https://app.foxglove.dev): Open connection -> Foxglove
WebSocket -> ``ws://localhost:8765``, and import the shipped layout
(``share/ipc_lmi/config/foxglove_layout.json``). It subscribes raw to the topics of
``ipc_control.viewer.foxglove_topics`` (markers, robot_description, joint_states,
motor_voltage, gain, /diagnostics, disturbance, controller/command_info) in its namespace and
logs each message's bytes, unchanged, on a channel of the same resolved name (CDR with its
``ros2msg`` schema), using the ``foxglove-sdk`` server bound to 127.0.0.1 only. ``port:=0``
takes any free port; the log line says which. A port that cannot be bound ends the node with
one FATAL line and exit 1. The last message of a latched topic (robot_description, gain) is
sent again to each client that subscribes to it.
"""
from __future__ import annotations

import functools
import sys
from typing import Any

import foxglove
from ipc_control.viewer.foxglove_topics import (
    check_port, DEFAULT_PORT, HOST, LatchedReplay, MAX_PORT, MESSAGE_ENCODING, SCHEMA_ENCODING,
    served_topics)
from ipc_lmi.contract import FOXGLOVE_NODE
from ipc_lmi.errors import ConfigError
from ipc_lmi.ros.parameter_services import descriptor, ParameterServices
from ipc_lmi.ros.runner import run_node
from ipc_lmi.ros.wire import message_class, ROBOT_DESCRIPTION_QOS, VIEWER_STREAM_QOS
from rclpy.node import Node

NODE_NAME = FOXGLOVE_NODE
SERVER_NAME = 'ipc_lmi'


class FoxgloveNode(Node):
    """Forward the robot's topics to Foxglove WebSocket clients."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        self.declare_parameter('port', DEFAULT_PORT, descriptor(
            f'TCP port of the WebSocket server on {HOST} (0 = any free port)', read_only=True,
            integer_range=(0, MAX_PORT)))
        self._parameter_services = ParameterServices(self)
        port = check_port(self.get_parameter('port').value)
        self._latched = LatchedReplay()
        try:
            self._server = foxglove.start_server(name=SERVER_NAME, host=HOST, port=port,
                                                 server_listener=self._latched)
        except RuntimeError as err:  # the SDK's error for an address it cannot bind
            raise ConfigError(f'cannot serve on {HOST}:{port}: {err}') from err
        self._channels: list[foxglove.Channel] = []
        names = []
        for served in served_topics():
            name = self.resolve_topic_name(served.topic)
            channel = foxglove.Channel(name, message_encoding=MESSAGE_ENCODING, schema=(
                foxglove.Schema(name=served.type_name, encoding=SCHEMA_ENCODING,
                                data=served.schema.encode())))
            self._channels.append(channel)
            self.create_subscription(
                message_class(served.type_name), served.topic,
                functools.partial(self._forward_latched if served.latched else self._forward,
                                  channel),
                ROBOT_DESCRIPTION_QOS if served.latched else VIEWER_STREAM_QOS, raw=True)
            names.append(name)
        self.get_logger().info(
            f'foxglove: serving {", ".join(names)} on ws://{HOST}:{self._server.port} '
            f'(Foxglove: Open connection -> Foxglove WebSocket)')

    @staticmethod
    def _forward(channel: Any, data: bytes) -> None:
        channel.log(data)

    def _forward_latched(self, channel: Any, data: bytes) -> None:
        self._latched.keep(channel, data)
        channel.log(data)

    def close(self) -> None:
        """Stop the WebSocket server (clients are disconnected)."""
        self._server.stop()


def main(args: list[str] | None = None) -> int:
    """Serve until SIGINT/SIGTERM (exit 0); a bad port or one in use exits 1."""
    return run_node(NODE_NAME, args, FoxgloveNode, close=FoxgloveNode.close,
                    consequence='not serving')


if __name__ == '__main__':
    sys.exit(main())
