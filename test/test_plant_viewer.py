"""
What a running plant publishes for a viewer: the latched URDF and the robot as markers.

A lockstep plant answered at 0 V by this test: ``robot_description`` reaches a subscriber that
joins late, markers come MARKER_RATE_HZ times per plant second stamped with the state they
draw, the set-point follows the controller status on /diagnostics and a push shows as an arrow.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Wrench
from ipc_lmi.contract import (
    CONTROLLER_NODE, DIAG_X_REF, MARKER_FRAME, MARKER_RATE_HZ, STATUS_CONTROL_LOOP, status_name)
from ipc_lmi.physical import load_physical_params
from ipc_lmi.ros.wire import RECORD_STREAM_QOS, ROBOT_DESCRIPTION_QOS
from ipc_sim.plant import scene
from ipc_sim.robot_description import build_urdf
from node_process import NodeProcess, spin_until
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from visualization_msgs.msg import Marker, MarkerArray

ROOT = Path(__file__).resolve().parent.parent
PHYSICAL = ROOT / 'config' / 'physical.yaml'
STARTUP_TIMEOUT = 30.0
NS = 1_000_000_000

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]


def _stamp(header: object) -> int:
    return header.stamp.sec * NS + header.stamp.nanosec  # type: ignore[attr-defined]


def _start_plant(start_node: Callable[..., NodeProcess]) -> NodeProcess:
    return start_node('plant', '--ros-args', '-p', f'physical_params_file:={PHYSICAL}', '-p',
                      'lockstep:=true', '-p', 'lockstep_timeout:=0.5')


def test_plant_publishes_the_urdf_and_markers_of_the_robot(start_node, ros_node: Node) -> None:
    plant = _start_plant(start_node)
    states: list[int] = []
    arrays: list[MarkerArray] = []
    voltage = ros_node.create_publisher(Float64, 'motor_voltage', RECORD_STREAM_QOS)

    def answer(msg: JointState) -> None:
        states.append(_stamp(msg.header))
        voltage.publish(Float64(data=0.0))

    ros_node.create_subscription(JointState, 'joint_states', answer, RECORD_STREAM_QOS)
    ros_node.create_subscription(MarkerArray, 'robot_markers', arrays.append, RECORD_STREAM_QOS)
    assert spin_until(ros_node, lambda: len(states) > 400, STARTUP_TIMEOUT), plant.output()
    # Joining late still gets the URDF (latched): the one the plant loaded.
    descriptions: list[String] = []
    ros_node.create_subscription(String, 'robot_description', descriptions.append,
                                 ROBOT_DESCRIPTION_QOS)
    assert spin_until(ros_node, lambda: bool(descriptions), 10.0)
    assert descriptions[0].data == build_urdf(load_physical_params(PHYSICAL))

    # The controller's set-point (its /diagnostics status) and a push appear.
    status = DiagnosticStatus(name=status_name(f'/{CONTROLLER_NODE}', STATUS_CONTROL_LOOP),
                              values=[KeyValue(key=DIAG_X_REF, value='0.15')])
    diagnostics = ros_node.create_publisher(DiagnosticArray, '/diagnostics', 10)
    diagnostics.publish(DiagnosticArray(status=[status]))
    push = Wrench()
    push.force.x = 10.0
    ros_node.create_publisher(Wrench, 'disturbance', 10).publish(push)

    def drawn(marker_id: int) -> list[Marker]:
        return [m for a in arrays for m in a.markers
                if m.id == marker_id and m.action == Marker.ADD]

    assert spin_until(ros_node, lambda: drawn(scene.SET_POINT) and drawn(scene.PUSH), 20.0)
    assert drawn(scene.SET_POINT)[-1].pose.position.x == pytest.approx(0.15)
    arrow = drawn(scene.PUSH)[0]
    assert arrow.points[1].x - arrow.points[0].x == pytest.approx(
        10.0 * scene.PUSH_ARROW_M_PER_N)
    # Every array draws one state the plant published, in the fixed frame; one array per
    # 1 / MARKER_RATE_HZ of plant time. The plant sends a state, then its markers: the two
    # topics may arrive here in either order, so the last state may still be on its way.
    stamps = [_stamp(a.markers[0].header) for a in arrays]
    assert spin_until(ros_node, lambda: set(stamps) <= set(states), 10.0), (
        sorted(set(stamps) - set(states)))
    assert {m.header.frame_id for a in arrays for m in a.markers} == {MARKER_FRAME}
    span = (stamps[-1] - stamps[0]) / NS
    assert abs(len(stamps) - 1 - span * MARKER_RATE_HZ) <= 1.0
    assert plant.alive(), plant.output()
    assert plant.stop() == 0, plant.output()
