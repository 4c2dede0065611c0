"""
Namespaces and remaps the ROS way; two complete robots run side by side.

Shipped parameter files apply under any namespace or node name, private services live under
their node.

The two robots (plant, gain_service, controller each, in /robot1 and /robot2) run in the
plant's lockstep mode, so each loop's result does not depend on machine load; wall timeouts
only bound how long the test waits for processes.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

from ipc_control.analysis.report import analyse
from ipc_control.bag.reader import read_bag
from ipc_lmi.contract import COMMAND_INFO_STAMP, COMMAND_INFO_X_REF
from ipc_lmi.physical import default_config_dir
from node_process import NodeProcess, spin_until
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
import yaml

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0   # wall s for processes to come up on a loaded machine
SIM_TIMEOUT = 120.0    # wall s for a stretch of lockstep sim time (two robots on two cores)
CALL_TIMEOUT = 30.0
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
THETA0 = 0.05           # rad, each robot starts tilted
BALANCED_THETA = 0.01   # rad: the paper's gain brings 0.05 rad below this within 3 s
X_REF = 0.1             # m, robot1's new set-point
X_TOLERANCE = 0.02      # m: after 6 s the cart is within 2 cm (rise time ~1.6 s, design.md)


def get_values(node: Node, target: str, *names: str) -> list[object]:
    client = AsyncParameterClient(node, target)
    assert client.wait_for_services(timeout_sec=START_TIMEOUT), target
    future = client.get_parameters(list(names))
    assert spin_until(node, future.done, CALL_TIMEOUT), target
    values = [parameter_value_to_python(v) for v in future.result().values]
    return [list(v) if hasattr(v, 'tolist') else v for v in values]


def set_values(node: Node, target: str, **values: object) -> list:
    client = AsyncParameterClient(node, target)
    assert client.wait_for_services(timeout_sec=START_TIMEOUT), target
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert spin_until(node, future.done, CALL_TIMEOUT), target
    return list(future.result().results)


def shipped_copy(tmp_path: Path, name: str, **changes: object) -> Path:
    """Return a copy of config/NAME.yaml (its `/**` key kept) with some values changed."""
    data = yaml.safe_load((default_config_dir() / f'{name}.yaml').read_text())
    assert list(data) == ['/**'], f'{name}.yaml must be keyed /** to apply under any name'
    data['/**']['ros__parameters'].update(changes)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.dump(data))
    return path


@pytest.mark.parametrize('remap, fqn', [
    (('-r', '__ns:=/robot3'), '/robot3/controller'),
    (('-r', '__node:=ctl4'), '/ctl4'),
    (('-r', '__ns:=/robot5', '-r', '__node:=ctl5'), '/robot5/ctl5'),
])
def test_shipped_parameter_files_apply_under_a_namespace_or_node_remap(
        remap, fqn, start_node, ros_node, tmp_path: Path) -> None:
    controller = start_node('controller', '--ros-args', *remap, '--params-file',
                            str(shipped_copy(tmp_path, 'controller', x_ref=0.3, lockstep=True)))
    namespace = fqn.rsplit('/', 1)[0] or '/'
    service = start_node('gain_service', '--ros-args', '-r', f'__ns:={namespace}',
                         '--params-file', str(shipped_copy(
                             tmp_path, 'gain_service', q=[400.0, 1.0, 2000.0, 1.0])))
    assert controller.wait_for_output('control loop mode', START_TIMEOUT), controller.output()
    assert service.wait_for_output('initial design', START_TIMEOUT), service.output()
    assert get_values(ros_node, fqn, 'x_ref', 'lockstep') == [0.3, True]
    gain_service = f'{namespace.rstrip("/")}/gain_service'
    assert get_values(ros_node, gain_service, 'q') == [[400.0, 1.0, 2000.0, 1.0]]
    # The private service follows the node: <namespace>/<node name>/rearm.
    names = dict(ros_node.get_service_names_and_types())
    assert spin_until(ros_node, lambda: f'{fqn}/rearm' in dict(
        ros_node.get_service_names_and_types()), START_TIMEOUT), sorted(names)


class Robot:
    """What the test sees of one robot: its states, gains and /clock publishers."""

    def __init__(self, node: Node, namespace: str) -> None:
        self.namespace = namespace
        self.states: list[tuple[float, float, float]] = []  # (stamp, x, theta)
        self.gains: list[list[float]] = []
        self.commands: list[list[float]] = []  # command_info records, when recorded
        node.create_subscription(JointState, f'{namespace}/joint_states', self._on_state, DEEP)
        node.create_subscription(Float64MultiArray, f'{namespace}/gain',
                                 lambda m: self.gains.append(list(m.data)), LATCHED)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.states.append((stamp, msg.position[0], msg.position[1]))

    def sim_time(self) -> float:
        return self.states[-1][0] if self.states else -math.inf

    def record_commands(self, node: Node) -> None:
        """Also keep the controller's command_info: which set-point each command used."""
        node.create_subscription(Float64MultiArray, f'{self.namespace}/controller/command_info',
                                 lambda m: self.commands.append(list(m.data)), DEEP)

    def first_state_stamp_with_x_ref(self, x_ref: float) -> float | None:
        """Return the plant stamp of the state the first command with this set-point used."""
        for record in self.commands:
            if record[COMMAND_INFO_X_REF] == x_ref:
                return record[COMMAND_INFO_STAMP]
        return None


def start_robot(start_node: Callable[..., NodeProcess], namespace: str,
                *plant_args: str, controller_args: tuple[str, ...] = ()) -> list[NodeProcess]:
    ns = ('-r', f'__ns:={namespace}')
    return [
        start_node('plant', '--ros-args', *ns, '-p', 'lockstep:=true',
                   '-p', 'lockstep_timeout:=5.0',
                   '-p', f'initial_state:=[0.0, 0.0, {THETA0}, 0.0]', *plant_args),
        start_node('gain_service', '--ros-args', *ns),
        start_node('controller', '--ros-args', *ns, '-p', 'lockstep:=true', *controller_args),
    ]


@pytest.mark.serial  # two real-time robots judged on their balance: not beside the parallel tests
def test_two_robots_in_two_namespaces_do_not_touch_each_other(
        start_node, ros_node, tmp_path: Path) -> None:
    robots = {ns: Robot(ros_node, ns) for ns in ('/robot1', '/robot2')}
    robots['/robot1'].record_commands(ros_node)
    # A recorder under each namespace, started first: each bag is one robot's (the shared
    # /diagnostics hold both robots' statuses; the analysis must use its own robot's).
    recorders = {ns: start_node('record', '--output', str(tmp_path / ns.strip('/')),
                                '--ros-args', '-r', f'__ns:={ns}') for ns in robots}
    for recorder in recorders.values():
        assert recorder.wait_for_output('record: recording', START_TIMEOUT), recorder.output()
    processes = start_robot(start_node, '/robot1',
                            controller_args=('-p', 'publish_command_info:=true'))
    processes += start_robot(start_node, '/robot2', '-p', 'publish_clock:=false')
    clocks: list[float] = []
    ros_node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock.sec), 10)

    def advance(seconds: float, after: dict[str, float] | None = None) -> None:
        """Wait until each robot's plant time is SECONDS past AFTER (default: its latest state)."""
        starts = {ns: robot.sim_time() for ns, robot in robots.items()} | (after or {})
        targets = {ns: start + seconds for ns, start in starts.items()}
        assert spin_until(ros_node, lambda: all(
            robots[ns].sim_time() >= t for ns, t in targets.items()), SIM_TIMEOUT), (
            {ns: r.sim_time() for ns, r in robots.items()},
            [p.output()[-1500:] for p in processes if not p.alive()])

    assert spin_until(ros_node, lambda: all(r.states and r.gains for r in robots.values()),
                      START_TIMEOUT), [p.output()[-1500:] for p in processes]
    advance(3.0)
    for robot in robots.values():
        assert abs(robot.states[-1][2]) < BALANCED_THETA, (robot.namespace, robot.states[-1])
        assert len(robot.gains) == 1
    # /clock: one publisher, robot1's plant (robot2's was started with publish_clock:=false).
    publishers = ros_node.get_publishers_info_by_topic('/clock')
    assert [(p.node_namespace, p.node_name) for p in publishers] == [('/robot1', 'plant')]
    assert clocks
    # Each robot's private services under its own names.
    services = dict(ros_node.get_service_names_and_types())
    for ns in robots:
        assert f'{ns}/plant/reset' in services and f'{ns}/controller/rearm' in services
    # Retune robot2 and move robot1's set-point: each change stays in its robot.
    assert set_values(ros_node, '/robot2/gain_service', q=[400.0, 1.0, 2000.0, 1.0])[0].successful
    assert set_values(ros_node, '/robot1/controller', x_ref=X_REF)[0].successful
    assert spin_until(ros_node, lambda: len(robots['/robot2'].gains) == 2, CALL_TIMEOUT)
    # The set-point took effect at some plant time that the states seen here may lag (a loaded
    # test process reads behind the plant): time robot1's 6 s from its first command with it.
    robot1 = robots['/robot1']
    assert spin_until(ros_node, lambda: robot1.first_state_stamp_with_x_ref(X_REF) is not None,
                      SIM_TIMEOUT), robot1.commands[-1:]
    advance(6.0, after={'/robot1': robot1.first_state_stamp_with_x_ref(X_REF)})
    assert len(robots['/robot1'].gains) == 1, 'robot2 retuning reached robot1'
    x1, theta1 = robots['/robot1'].states[-1][1:]
    x2, theta2 = robots['/robot2'].states[-1][1:]
    assert abs(x1 - X_REF) < X_TOLERANCE and abs(theta1) < BALANCED_THETA
    assert abs(x2) < X_TOLERANCE and abs(theta2) < BALANCED_THETA, 'robot1 set-point moved robot2'
    assert get_values(ros_node, '/robot2/controller', 'x_ref') == [0.0]
    # A reset of robot2's plant leaves robot1 running.
    client = ros_node.create_client(Trigger, '/robot2/plant/reset')
    assert client.wait_for_service(timeout_sec=START_TIMEOUT)
    future = client.call_async(Trigger.Request())
    assert spin_until(ros_node, future.done, CALL_TIMEOUT) and future.result().success
    assert processes[3].wait_for_output('reset to initial_state', CALL_TIMEOUT)
    assert all(p.alive() for p in processes)
    assert 'reset to initial_state' not in processes[0].output(), 'robot1 was reset'
    for recorder in recorders.values():
        assert recorder.stop() == 0, recorder.output()
    # robot1's set-point moved to X_REF (its command_info says where), robot2's stayed 0 while
    # robot1's statuses on the same /diagnostics reported X_REF: each analysis has its own.
    reports = {ns: analyse(read_bag(tmp_path / ns.strip('/'), progress=False))
               for ns in robots}
    one, two = reports['/robot1'], reports['/robot2']
    assert [seg.x_ref_m for seg in one.segments][-1] == X_REF, one.segments
    assert any(seg.kind == 'cart_step' and seg.x_ref_before_m == 0.0 for seg in one.segments)
    assert {seg.x_ref_m for seg in two.segments} == {0.0}, two.segments
    assert 'diagnostics' in two.x_ref_source  # robot2 has no command_info: /diagnostics
    for ns, report in reports.items():
        source = report.diagnostics_source
        assert source.robot_namespace == ns and set(robots) <= set(source.namespaces)
        assert source.note is not None and f'only those of {ns}' in source.note
