"""
Viewer markers as plain data: what ``visualization_msgs/Marker`` carries, without ROS.

The plant's scene (``ipc_sim.plant.scene``) describes the robot as ``MarkerSpec`` values and
``ipc_lmi.ros.markers`` turns them into a ``MarkerArray``; so the geometry is tested without ROS
and the node only publishes. Shape codes are those of ``visualization_msgs/Marker``.
``MarkerClock`` picks the states whose markers are sent (``rate_hz`` per plant second) and
``set_point_of`` reads the controller's set-point from /diagnostics statuses.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Iterable, Mapping

from ipc_lmi.contract import CONTROLLER_NODE, DIAG_X_REF, status_node

# visualization_msgs/Marker type codes used here.
ARROW = 0
CUBE = 1
CYLINDER = 3

Vector = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]   # x, y, z, w
Colour = tuple[float, float, float, float]       # r, g, b, a in 0..1
IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class MarkerSpec:
    """
    One marker: namespace and id (its identity in a viewer), shape, pose, size and colour.

    ``scale`` is the box size or (diameter, diameter, height) of a cylinder; for an arrow drawn
    by ``points`` (start, end) it is (shaft diameter, head diameter, head length).
    """

    ns: str
    marker_id: int
    shape: int
    position: Vector = (0.0, 0.0, 0.0)
    orientation: Quaternion = IDENTITY
    scale: Vector = (1.0, 1.0, 1.0)
    colour: Colour = (1.0, 1.0, 1.0, 1.0)
    points: tuple[Vector, ...] = ()
    visible: bool = True     # False: sent as a DELETE of this ns and id (the part is gone)


class MarkerClock:
    """Say which states get markers: the first in each 1 / ``rate_hz`` of plant time."""

    def __init__(self, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f'marker rate must be finite and > 0 Hz, got {rate_hz!r}')
        self._rate = rate_hz
        self._last: int | None = None

    def due(self, sim_time_ns: int) -> bool:
        """Tell whether the state at ``sim_time_ns`` starts a new marker period."""
        tick = math.floor(sim_time_ns * self._rate / 1e9)
        if self._last is not None and tick == self._last:
            return False
        self._last = tick  # also after time went back (a new plant): start again
        return True


def set_point_of(statuses: Iterable[tuple[str, Mapping[str, str]]],
                 namespace: str) -> float | None:
    """
    Return the set-point the controller of ``namespace`` reports; None if none of ``statuses``.

    ``statuses`` are /diagnostics (name, key-values) pairs; a status counts when it names the
    node ``contract.CONTROLLER_NODE`` in ``namespace`` (``/robot1/controller: control loop``),
    or carries no namespace (an older node's ``controller: ...``) while ``namespace`` is the
    root. The last finite ``contract.DIAG_X_REF`` of those wins.
    """
    accepted = {namespace, None} if namespace == '/' else {namespace}
    found = None
    for name, values in statuses:
        raw = values.get(DIAG_X_REF)
        where, node = status_node(name)
        if raw is None or node != CONTROLLER_NODE or where not in accepted:
            continue
        try:
            value = float(raw)
        except ValueError:
            continue
        found = value if math.isfinite(value) else found
    return found
