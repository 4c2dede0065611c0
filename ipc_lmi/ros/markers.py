"""The plain ``MarkerSpec`` values of ``ipc_lmi.markers`` on ROS: messages and the publisher."""
from __future__ import annotations

from typing import Callable, Iterable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from ipc_lmi.contract import (
    DIAGNOSTICS_TOPIC, MARKER_FRAME, MARKER_RATE_HZ, MARKERS_TOPIC, ROBOT_DESCRIPTION_TOPIC)
from ipc_lmi.markers import MarkerClock, MarkerSpec, set_point_of
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, MARKERS_QOS, ROBOT_DESCRIPTION_QOS
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

NANOSECONDS = 1_000_000_000


def fill_marker(marker: Marker, spec: MarkerSpec, frame_id: str, stamp_ns: int) -> Marker:
    """Write ``spec`` into ``marker`` (ADD, or DELETE when not visible); return ``marker``."""
    marker.header.frame_id = frame_id
    marker.header.stamp.sec, marker.header.stamp.nanosec = divmod(stamp_ns, NANOSECONDS)
    marker.ns, marker.id = spec.ns, spec.marker_id
    marker.type = spec.shape
    marker.action = Marker.ADD if spec.visible else Marker.DELETE
    position, orientation = marker.pose.position, marker.pose.orientation
    position.x, position.y, position.z = spec.position
    orientation.x, orientation.y, orientation.z, orientation.w = spec.orientation
    marker.scale.x, marker.scale.y, marker.scale.z = spec.scale
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = spec.colour
    if spec.points or marker.points:
        marker.points = [Point(x=p[0], y=p[1], z=p[2]) for p in spec.points]
    return marker


def marker_array(specs: Iterable[MarkerSpec], frame_id: str, stamp_ns: int) -> MarkerArray:
    """Return the markers of ``specs``, all stamped ``stamp_ns`` in ``frame_id``."""
    return MarkerArray(markers=[fill_marker(Marker(), spec, frame_id, stamp_ns)
                                for spec in specs])


class MarkerArrayWriter:
    """
    One ``MarkerArray`` rewritten in place for each new list of specs.

    Building a Marker costs about as much as writing all of its fields, and the plant sends
    the same parts every time: this keeps one message per part (by ns and id) and only
    writes the new values, which is several times cheaper than ``marker_array``.
    """

    def __init__(self) -> None:
        self._array = MarkerArray()
        self._by_key: dict[tuple[str, int], Marker] = {}

    def update(self, specs: Iterable[MarkerSpec], frame_id: str, stamp_ns: int) -> MarkerArray:
        """Return the array holding exactly ``specs``, in their order."""
        markers = []
        for spec in specs:
            key = (spec.ns, spec.marker_id)
            marker = self._by_key.get(key)
            if marker is None:
                marker = self._by_key[key] = Marker()
            markers.append(fill_marker(marker, spec, frame_id, stamp_ns))
        if markers != self._array.markers:
            self._array.markers = markers
        return self._array


# The robot's markers at a state: (cart x m, rod theta rad, set-point m or None, push N).
Draw = Callable[[float, float, float | None, float], list[MarkerSpec]]


class RobotViewer:
    """
    What a viewer needs from a plant: the latched URDF and the robot drawn as markers.

    Publishes ``robot_description`` once (latched) and, from ``publish``, the markers of
    ``draw`` for the first state of each 1 / MARKER_RATE_HZ of plant time in MARKER_FRAME.
    The set-point drawn is the one the controller of the node's namespace reports on
    /diagnostics (``set_point_of``): display only, one assignment from the callback thread.
    """

    def __init__(self, node: Node, urdf: str, draw: Draw,
                 event_callbacks: PublisherEventCallbacks | None = None) -> None:
        self._description = node.create_publisher(String, ROBOT_DESCRIPTION_TOPIC,
                                                  ROBOT_DESCRIPTION_QOS,
                                                  event_callbacks=event_callbacks)
        self._description.publish(String(data=urdf))
        self._markers = node.create_publisher(MarkerArray, MARKERS_TOPIC, MARKERS_QOS,
                                              event_callbacks=event_callbacks)
        self._draw, self._clock, self._writer = draw, MarkerClock(MARKER_RATE_HZ), (
            MarkerArrayWriter())
        self._namespace = node.get_namespace()
        self.x_ref: float | None = None
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        found = set_point_of(((s.name, {v.key: v.value for v in s.values}) for s in msg.status),
                             self._namespace)
        self.x_ref = self.x_ref if found is None else found

    def publish(self, stamp_ns: int, x: float, theta: float, push_force: float) -> None:
        """Send the markers of this state if it starts a new marker period and has readers."""
        # Volatile: a reader gets nothing sent before it matched, so nothing is lost by not
        # building markers for nobody (they cost more than the state).
        if self._clock.due(stamp_ns) and self._markers.get_subscription_count():
            self._markers.publish(self._writer.update(
                self._draw(x, theta, self.x_ref, push_force), MARKER_FRAME, stamp_ns))
