"""
What ``ros2 run ipc_lmi foxglove`` serves: the robot's topics as Foxglove channels.

No ROS (the SDK's listener protocol only): the topics, how each is subscribed (latched or a
stream) and the schema a Foxglove client needs to decode the bytes. Messages are forwarded as
they come off the wire (CDR, ``raw=True`` subscriptions), so each channel has message encoding
``cdr`` and a ``ros2msg`` schema: the message definition with its dependencies, as rosbag2's
MCAP files store it (rosbags' Jazzy type store writes it; nothing is downloaded).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from foxglove.websocket import ServerListener
from ipc_lmi.contract import (
    basename, COMMAND_INFO_TOPIC, CONTROLLER_NODE, DIAGNOSTICS_TOPIC, DISTURBANCE_TOPIC,
    GAIN_TOPIC, JOINT_STATES_TOPIC, MARKERS_TOPIC, MOTOR_VOLTAGE_TOPIC, ROBOT_DESCRIPTION_TOPIC,
    TOPIC_TYPES)
from ipc_lmi.errors import ConfigError
from rosbags.typesys import get_typestore, Stores

HOST = '127.0.0.1'          # loopback only: the server has no authentication
DEFAULT_PORT = 8765         # Foxglove's usual WebSocket port
MAX_PORT = 65535
SUBPROTOCOL = 'foxglove.sdk.v1'   # what the SDK's server speaks (clients ask for it)
MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
# Latched topics: the last message reaches a viewer that connects later.
LATCHED = (ROBOT_DESCRIPTION_TOPIC, GAIN_TOPIC)
# The controller's private records, relative to this node's namespace like the rest.
CONTROLLER_COMMAND_INFO = f'{CONTROLLER_NODE}/{basename(COMMAND_INFO_TOPIC)}'


@dataclass(frozen=True)
class ServedTopic:
    """One topic served: its name (relative: namespaces apply), type, QoS kind and schema."""

    topic: str
    type_name: str
    latched: bool
    schema: str


def ros2msg_schema(type_name: str) -> str:
    """Return the ``ros2msg`` schema of a message type ('pkg/msg/Type'), dependencies included."""
    store = get_typestore(Stores.ROS2_JAZZY)
    if type_name not in store.fielddefs:
        raise ConfigError(f'no message definition of {type_name} in the Jazzy type store')
    text, _ = store.generate_msgdef(type_name, ros_version=2)
    return text


def served_topics() -> list[ServedTopic]:
    """Return every topic the bridge serves: the robot drawn, its state, input, gain, health."""
    topics = [(MARKERS_TOPIC, TOPIC_TYPES[MARKERS_TOPIC]),
              (ROBOT_DESCRIPTION_TOPIC, TOPIC_TYPES[ROBOT_DESCRIPTION_TOPIC]),
              (JOINT_STATES_TOPIC, TOPIC_TYPES[JOINT_STATES_TOPIC]),
              (MOTOR_VOLTAGE_TOPIC, TOPIC_TYPES[MOTOR_VOLTAGE_TOPIC]),
              (GAIN_TOPIC, TOPIC_TYPES[GAIN_TOPIC]),
              (DIAGNOSTICS_TOPIC, TOPIC_TYPES[DIAGNOSTICS_TOPIC]),
              (DISTURBANCE_TOPIC, TOPIC_TYPES[DISTURBANCE_TOPIC]),
              (CONTROLLER_COMMAND_INFO, TOPIC_TYPES[COMMAND_INFO_TOPIC])]
    return [ServedTopic(topic, type_name, topic in LATCHED, ros2msg_schema(type_name))
            for topic, type_name in topics]


def check_port(port: object) -> int:
    """Return ``port`` if it is a TCP port (0 = any free one); raise ConfigError otherwise."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= MAX_PORT:
        raise ConfigError(f'port must be an integer from 0 (any free port) to {MAX_PORT}, '
                          f'got {port!r}')
    return port


class LatchedReplay(ServerListener):
    """
    The last message of each latched channel, sent again when a client subscribes to it.

    A Foxglove server drops what is logged while no client listens; a latched ROS topic has
    published long before (the URDF at the plant's start). The server calls ``on_subscribe``
    (``foxglove.websocket.ServerListener``); the replay goes to every subscriber of that
    channel, so an earlier client gets the same latched message once more.
    """

    def __init__(self) -> None:
        self._last: dict[int, tuple[Any, bytes]] = {}

    def keep(self, channel: Any, data: bytes) -> None:
        """Remember ``data`` as the newest message of ``channel`` (a ``foxglove.Channel``)."""
        self._last[channel.id()] = (channel, data)

    def on_subscribe(self, client: Any, channel: Any) -> None:
        """Replay the kept message of the channel a client subscribed to, if any."""
        kept = self._last.get(channel.id)
        if kept is not None:
            kept[0].log(kept[1])

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """Nothing to do (the server stops sending by itself)."""
        return None
