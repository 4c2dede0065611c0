"""
One robot in one command: ``ros2 launch ipc_lmi bringup.launch.py [ARG:=VALUE ...]``.

Starts the plant, the gain service and the controller with the shipped parameter files (the
same ``ros2 run`` lines as the README's hand-run flow), and the recorder with ``record:=true``.
Arguments (``ros2 launch ipc_lmi bringup.launch.py --show-args`` lists them):

* ``namespace`` (default none): every node under it, e.g. ``namespace:=robot1``; a second
  robot on the domain also wants ``publish_clock:=false``;
* ``lockstep`` (``false``): the plant advances one control period per command (deterministic);
* ``initial_tilt`` (``0.1`` rad): the pendulum's start, the plant's ``initial_state[2]``;
* ``gain_file`` (none): the gain service publishes this file instead of its LMI design
  (looked up in the working directory, then in the package's config folder);
* ``record`` (``false``) and ``bag`` (the recorder's default ``rosbag2_<time>``): record what
  ``analyze`` uses; the plant then holds the robot still until the recorder reads its states,
  so the bag starts with the tilt recovery;
* ``publish_clock`` (``true``): ``/clock`` from this plant (one plant per domain).

Ctrl-C ends every node (each exits 0 on SIGINT; the recorder closes its bag).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'ipc_lmi'
# (name, default, description) of every launch argument.
ARGUMENTS = (
    ('namespace', '', 'namespace of every node, e.g. robot1 ('' = none)'),
    ('lockstep', 'false', 'deterministic: the plant advances one period per command'),
    ('initial_tilt', '0.1', 'initial pendulum angle (rad), initial_state[2] of the plant'),
    ('gain_file', '', "gain file the gain service publishes ('' = its LMI design)"),
    ('record', 'false', 'also start the recorder (what analyze uses)'),
    ('bag', '', "bag directory of the recorder ('' = rosbag2_<time> here)"),
    ('publish_clock', 'true', '/clock from this plant (false on all but one per domain)'),
)
BOOLEANS = {'true': True, 'false': False}
# With the recorder: the plant holds until the controller and the recorder read joint_states.
STATE_READERS_WITH_RECORDER = 2


def _flag(context: LaunchContext, name: str) -> bool:
    text = LaunchConfiguration(name).perform(context).strip().lower()
    if text not in BOOLEANS:
        raise ValueError(f"launch argument {name}:={text!r}: expected 'true' or 'false'")
    return BOOLEANS[text]


def _tilt(context: LaunchContext) -> float:
    text = LaunchConfiguration('initial_tilt').perform(context)
    try:
        return float(text)
    except ValueError as err:
        raise ValueError(f'launch argument initial_tilt:={text!r}: expected a number of '
                         'radians, e.g. 0.1') from err


def _nodes(context: LaunchContext, *_: Any) -> list[Node]:
    """The robot's nodes, from the launch arguments' values."""
    config = Path(get_package_share_directory(PACKAGE)) / 'config'
    policy = str(config / 'gain_policy.yaml')
    namespace = LaunchConfiguration('namespace').perform(context)
    lockstep = _flag(context, 'lockstep')
    record = _flag(context, 'record')
    plant_overrides: dict[str, Any] = {
        'initial_state': [0.0, 0.0, _tilt(context), 0.0],
        'lockstep': lockstep,
        'publish_clock': _flag(context, 'publish_clock'),
        'hold_until_subscribers': STATE_READERS_WITH_RECORDER if record else 0}
    gain_file = LaunchConfiguration('gain_file').perform(context)
    gain_overrides = [{'gain_file': gain_file}] if gain_file else []
    common = {'package': PACKAGE, 'namespace': namespace, 'output': 'screen'}
    nodes = [
        Node(executable='plant', parameters=[str(config / 'plant.yaml'), plant_overrides],
             **common),
        Node(executable='gain_service',
             parameters=[policy, str(config / 'gain_service.yaml'), *gain_overrides], **common),
        # Command records on: the analysis pairs each command with the state it answered.
        Node(executable='controller',
             parameters=[policy, str(config / 'controller.yaml'),
                         {'lockstep': lockstep, 'publish_command_info': True}], **common),
    ]
    if record:
        bag = LaunchConfiguration('bag').perform(context)
        nodes.append(Node(executable='record', arguments=['--output', bag] if bag else [],
                          **common))
    return nodes


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; the nodes are made once their values are known."""
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=description)
         for name, default, description in ARGUMENTS]
        + [OpaqueFunction(function=_nodes)])
