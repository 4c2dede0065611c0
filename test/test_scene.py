"""
The viewer's picture of the robot: markers placed like the URDF's parts, at the state's pose.

Pure tests of ``ipc_sim.plant.scene`` (geometry, set-point, push, marker rate) and of their
conversion to ``visualization_msgs`` (``ipc_lmi.ros.markers``); ``test_plant_viewer_topics``
checks what a running plant publishes.
"""
from __future__ import annotations

import math
from pathlib import Path
import xml.etree.ElementTree as ElementTree

from ipc_lmi import markers
from ipc_lmi.contract import CONTROLLER_NODE, DIAG_X_REF, STATUS_CONTROL_LOOP, status_name
from ipc_lmi.physical import load_physical_params
from ipc_lmi.ros.markers import marker_array, MarkerArrayWriter
from ipc_sim.plant import scene
from ipc_sim.robot_description import (
    build_urdf, DEFAULT_TRAVEL_LIMIT, pivot_height, WHEEL_JOINTS)
import numpy as np
import pytest
from visualization_msgs.msg import Marker

ROOT = Path(__file__).resolve().parent.parent
PARAMS = load_physical_params(ROOT / 'config' / 'physical.yaml')
GEOMETRY = scene.SceneGeometry.of(PARAMS, DEFAULT_TRAVEL_LIMIT)


def _rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _by_id(parts: list[markers.MarkerSpec]) -> dict[int, markers.MarkerSpec]:
    return {part.marker_id: part for part in parts}


def _urdf_visuals() -> dict[str, list[tuple[list[float], ElementTree.Element]]]:
    """Link name -> [(visual origin xyz, geometry element)] of the URDF the plant loads."""
    root = ElementTree.fromstring(build_urdf(PARAMS, DEFAULT_TRAVEL_LIMIT))
    found: dict[str, list[tuple[list[float], ElementTree.Element]]] = {}
    for link in root.iter('link'):
        for visual in link.iter('visual'):
            xyz = [float(v) for v in visual.find('origin').get('xyz').split()]
            found.setdefault(link.get('name'), []).append((xyz, visual.find('geometry')[0]))
    return found


@pytest.mark.parametrize('x, theta', [(0.0, 0.0), (0.3, 0.4), (-0.7, -1.2), (0.1, math.pi / 2)])
def test_the_rod_runs_from_the_pivot_on_the_cart_along_theta(x: float, theta: float) -> None:
    rod = _by_id(scene.robot_markers(GEOMETRY, x, theta, None, 0.0))[scene.ROD]
    length = 2.0 * PARAMS.rod_half_length
    assert rod.shape == markers.CYLINDER and rod.scale[2] == pytest.approx(length)
    half = _rotate(rod.orientation, np.array([0.0, 0.0, length / 2.0]))
    pivot = np.array(rod.position) - half
    tip = np.array(rod.position) + half
    assert pivot == pytest.approx([x, 0.0, pivot_height()], abs=1e-12)
    # theta > 0 tilts the top toward +x (the plant's convention).
    assert tip == pytest.approx([x + length * math.sin(theta), 0.0,
                                 pivot_height() + length * math.cos(theta)], abs=1e-12)


def test_cart_wheels_and_rail_sit_where_the_urdf_draws_them() -> None:
    x = 0.25
    parts = _by_id(scene.robot_markers(GEOMETRY, x, 0.0, None, 0.0))
    visuals = _urdf_visuals()
    (cart_xyz, cart_box), = visuals['cart']
    cart = parts[scene.CART]
    assert cart.position == pytest.approx((x + cart_xyz[0], cart_xyz[1], cart_xyz[2]))
    assert cart.scale == pytest.approx([float(v) for v in cart_box.get('size').split()])
    (rail_xyz, rail_box), = visuals['rail']
    assert parts[scene.RAIL].position == pytest.approx(rail_xyz)
    assert parts[scene.RAIL].scale == pytest.approx(
        [float(v) for v in rail_box.get('size').split()])
    urdf = build_urdf(PARAMS, DEFAULT_TRAVEL_LIMIT)
    joints = {j.get('name'): [float(v) for v in j.find('origin').get('xyz').split()]
              for j in ElementTree.fromstring(urdf).iter('joint')}
    expected = sorted((x + joints[joint][0] + xyz[0], xyz[1], xyz[2])
                      for joint in WHEEL_JOINTS
                      for xyz, _ in visuals[joint.replace('_joint', '_axle')])
    wheels = sorted(part.position for i, part in parts.items() if i >= scene.FIRST_WHEEL)
    assert np.array(wheels) == pytest.approx(np.array(expected))
    # A wheel's axis (the marker's z) is across the rail, along y.
    axis = _rotate(parts[scene.FIRST_WHEEL].orientation, np.array([0.0, 0.0, 1.0]))
    assert abs(axis[1]) == pytest.approx(1.0)


def test_set_point_and_push_appear_only_when_there() -> None:
    none = _by_id(scene.robot_markers(GEOMETRY, 0.0, 0.0, None, 0.0))
    assert not none[scene.SET_POINT].visible and not none[scene.PUSH].visible
    both = _by_id(scene.robot_markers(GEOMETRY, 0.2, 0.1, -0.3, -30.0))
    assert both[scene.SET_POINT].visible and both[scene.SET_POINT].position[0] == -0.3
    push = both[scene.PUSH]
    assert push.visible and push.shape == markers.ARROW
    start, end = (np.array(p) for p in push.points)
    # It ends at the rod's centre of mass and points along the force (-x), 1 cm per newton.
    assert end == pytest.approx(scene.rod_centre(0.2, 0.1, GEOMETRY.rod_length))
    assert end - start == pytest.approx([-30.0 * scene.PUSH_ARROW_M_PER_N, 0.0, 0.0])
    huge = scene.push_arrow(0.0, 0.0, GEOMETRY.rod_length, 1e6)
    assert huge.points[1][0] - huge.points[0][0] == pytest.approx(scene.PUSH_ARROW_MAX)
    assert not scene.push_arrow(0.0, 0.0, 0.6, math.nan).visible


def test_marker_clock_picks_rate_states_per_plant_second() -> None:
    clock = markers.MarkerClock(30.0)
    stamps = [k * 5_000_000 for k in range(2001)]  # 10 s of 200 Hz states
    due = [t for t in stamps if clock.due(t)]
    assert len(due) == 301  # one in each 1/30 s of [0, 10 s], both ends
    assert np.diff(due).max() <= 35_000_000 and np.diff(due).min() >= 30_000_000
    assert clock.due(0), 'time going back (a new run) starts the clock again'
    with pytest.raises(ValueError, match='marker rate'):
        markers.MarkerClock(0.0)


def test_set_point_comes_from_this_namespaces_controller() -> None:
    def status(node: str, x_ref: str) -> tuple[str, dict[str, str]]:
        return status_name(node, STATUS_CONTROL_LOOP), {DIAG_X_REF: x_ref}

    mixed = [status(f'/robot1/{CONTROLLER_NODE}', '0.1'), status(f'/robot2/{CONTROLLER_NODE}',
                                                                 '0.2'),
             (status_name('/robot1/plant', 'simulation'), {DIAG_X_REF: '9.0'})]
    assert markers.set_point_of(mixed, '/robot1') == 0.1
    assert markers.set_point_of(mixed, '/robot2') == 0.2
    assert markers.set_point_of(mixed, '/') is None
    old = [(f'{CONTROLLER_NODE}: {STATUS_CONTROL_LOOP}', {DIAG_X_REF: '0.05'})]
    assert markers.set_point_of(old, '/') == 0.05, 'a name without namespace: the root robot'
    assert markers.set_point_of(old, '/robot1') is None
    bad = [status(f'/{CONTROLLER_NODE}', 'nan'), status(f'/{CONTROLLER_NODE}', 'x')]
    assert markers.set_point_of(bad, '/') is None


def test_marker_messages_carry_the_specs() -> None:
    parts = scene.robot_markers(GEOMETRY, 0.2, 0.3, 0.1, 5.0)
    array = marker_array(parts, 'rail', 1_234_567_890_123)
    assert len(array.markers) == len(parts)
    for spec, msg in zip(parts, array.markers):
        assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == (
            'rail', 1234, 567_890_123)
        assert (msg.ns, msg.id, msg.type, msg.action) == (spec.ns, spec.marker_id, spec.shape,
                                                          Marker.ADD)
        pose = msg.pose
        assert (pose.position.x, pose.position.y, pose.position.z) == spec.position
        assert (pose.orientation.x, pose.orientation.y, pose.orientation.z,
                pose.orientation.w) == spec.orientation
        assert (msg.scale.x, msg.scale.y, msg.scale.z) == spec.scale
        assert [(p.x, p.y, p.z) for p in msg.points] == list(spec.points)
    hidden = marker_array(scene.robot_markers(GEOMETRY, 0.0, 0.0, None, 0.0), 'rail', 0)
    assert {m.id for m in hidden.markers if m.action == Marker.DELETE} == {
        scene.SET_POINT, scene.PUSH}


def test_the_writer_rewrites_one_array_in_place_to_the_same_messages() -> None:
    writer = MarkerArrayWriter()
    first = writer.update(scene.robot_markers(GEOMETRY, 0.1, 0.1, 0.1, 5.0), 'rail', 10)
    kept = list(first.markers)
    again = writer.update(scene.robot_markers(GEOMETRY, -0.2, 0.3, None, 0.0), 'rail', 20)
    assert again is first and all(a is b for a, b in zip(again.markers, kept))
    assert list(again.markers) == list(marker_array(
        scene.robot_markers(GEOMETRY, -0.2, 0.3, None, 0.0), 'rail', 20).markers)
