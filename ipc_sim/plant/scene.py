"""
The robot as viewer markers: rail, cart, wheels, rod, set-point and the current push.

Pure (no ROS, no pybullet): ``robot_markers`` places the URDF's visual parts
(``ipc_sim.robot_description``: same sizes, offsets and colours) at a state, in the URDF's root
frame (``contract.MARKER_FRAME``, the fixed rail): the cart at ``x``, the rod about the pivot
on the cart's deck at ``theta`` from upright (positive toward +x, a rotation about +y), the
set-point as a thin upright post at ``x_ref`` and a push as an arrow ending at the rod's centre
of mass, as long as ``PUSH_ARROW_M_PER_N`` per newton. A part that is not there (no set-point
known yet, no push acting) is sent with ``visible=False`` so a viewer deletes it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

from ipc_lmi.markers import ARROW, Colour, CUBE, CYLINDER, MarkerSpec, Quaternion
from ipc_lmi.physical import PhysicalParams
from ipc_sim.robot_description import (
    CART_SIZE, MATERIALS, pivot_height, RAIL_SIZE, ROD_RADIUS, TRACK_HALF, WHEEL_BASE_HALF,
    WHEEL_RADIUS, WHEEL_WIDTH)

NAMESPACE = 'ipc_robot'
PUSH_ARROW_M_PER_N = 0.01        # arrow length per newton of push (30 N -> 0.3 m)
PUSH_ARROW_MAX = 1.0             # m: a huge push is drawn no longer than this
PUSH_ARROW_SCALE = (0.02, 0.04, 0.05)   # shaft diameter, head diameter, head length (m)
SET_POINT_DIAMETER = 0.01        # m
SET_POINT_COLOUR: Colour = (0.17, 0.63, 0.17, 0.6)
PUSH_COLOUR: Colour = (0.85, 0.1, 0.1, 1.0)
# A wheel is a cylinder about y: the marker's z axis turned onto y (a quarter turn about x).
WHEEL_ORIENTATION: Quaternion = (math.sin(math.pi / 4.0), 0.0, 0.0, math.cos(math.pi / 4.0))
# Marker ids, one per part (a viewer replaces a marker of the same ns and id).
RAIL, CART, ROD, SET_POINT, PUSH = range(5)
FIRST_WHEEL = 10


@dataclass(frozen=True)
class SceneGeometry:
    """The sizes that depend on the physical parameters: the rod and the rail."""

    rod_length: float
    travel_limit: float

    @classmethod
    def of(cls, params: PhysicalParams, travel_limit: float) -> SceneGeometry:
        """Return the geometry of the robot built from ``params``."""
        return cls(2.0 * params.rod_half_length, travel_limit)


def rod_orientation(theta: float) -> Quaternion:
    """Return the rotation about +y by ``theta`` (the rod's z axis onto (sin, 0, cos))."""
    return (0.0, math.sin(theta / 2.0), 0.0, math.cos(theta / 2.0))


def rod_centre(x: float, theta: float, rod_length: float) -> tuple[float, float, float]:
    """Return the rod's centre (its centre of mass, uniform rod) in the rail frame (m)."""
    half = rod_length / 2.0
    return (x + half * math.sin(theta), 0.0, pivot_height() + half * math.cos(theta))


def robot_markers(geometry: SceneGeometry, x: float, theta: float, x_ref: float | None,
                  push_force: float) -> list[MarkerSpec]:
    """Return the markers of the robot at cart position ``x`` (m) and rod angle ``theta``."""
    rail_length = 2.0 * geometry.travel_limit + CART_SIZE[0]
    rod = geometry.rod_length
    parts = [
        MarkerSpec(NAMESPACE, RAIL, CUBE, (0.0, 0.0, -WHEEL_RADIUS - RAIL_SIZE[1] / 2.0),
                   scale=(rail_length, *RAIL_SIZE), colour=MATERIALS['rail_grey']),
        MarkerSpec(NAMESPACE, CART, CUBE, (x, 0.0, CART_SIZE[2] / 2.0), scale=CART_SIZE,
                   colour=MATERIALS['cart_blue']),
        MarkerSpec(NAMESPACE, ROD, CYLINDER, rod_centre(x, theta, rod),
                   rod_orientation(theta), (2.0 * ROD_RADIUS, 2.0 * ROD_RADIUS, rod),
                   MATERIALS['rod_orange']),
    ]
    wheel_scale = (2.0 * WHEEL_RADIUS, 2.0 * WHEEL_RADIUS, WHEEL_WIDTH)
    wheel = 0
    for along in (WHEEL_BASE_HALF, -WHEEL_BASE_HALF):
        for across in (TRACK_HALF, -TRACK_HALF):
            parts.append(MarkerSpec(NAMESPACE, FIRST_WHEEL + wheel, CYLINDER,
                                    (x + along, across, 0.0), WHEEL_ORIENTATION, wheel_scale,
                                    MATERIALS['wheel_black']))
            wheel += 1
    post = pivot_height() + rod
    parts.append(MarkerSpec(
        NAMESPACE, SET_POINT, CYLINDER, (0.0 if x_ref is None else x_ref, 0.0, post / 2.0),
        scale=(SET_POINT_DIAMETER, SET_POINT_DIAMETER, post), colour=SET_POINT_COLOUR,
        visible=x_ref is not None and math.isfinite(x_ref)))
    parts.append(push_arrow(x, theta, rod, push_force))
    return parts


def push_arrow(x: float, theta: float, rod_length: float, force: float) -> MarkerSpec:
    """Return the arrow of a push ``force`` (N, along +x) at the rod's centre of mass."""
    end = rod_centre(x, theta, rod_length)
    length = math.copysign(min(abs(force) * PUSH_ARROW_M_PER_N, PUSH_ARROW_MAX), force)
    start = (end[0] - length, end[1], end[2])
    arrow = MarkerSpec(NAMESPACE, PUSH, ARROW, scale=PUSH_ARROW_SCALE, colour=PUSH_COLOUR,
                       points=(start, end))
    return arrow if force != 0.0 and math.isfinite(force) else replace(arrow, visible=False)
