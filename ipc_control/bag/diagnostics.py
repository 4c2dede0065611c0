"""
What the analysis reads from ``/diagnostics``: one robot's statuses out of a shared topic.

Pure (no ROS); works on decoded ``diagnostic_msgs/DiagnosticArray`` messages (rosbags' or
rclpy's: only ``status``, ``name``, ``level``, ``message`` and ``values`` are read).

Every robot publishes on the one ``/diagnostics``; a status name carries the publishing node's
fully qualified name (``/robot1/controller: control loop``, ``ipc_lmi.contract.status_name``).
A bag of one robot (its ``joint_states`` under ``/robot1``) uses the statuses of that
namespace only, and counts the others it leaves out. Names without a namespace (bags of older
runs: ``controller: control loop``) cannot be told apart and are always used.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Iterable

from ipc_control.bag.cdr import NS_PER_S
from ipc_lmi.contract import (
    DIAG_FAULT, DIAG_FAULT_REASON, DIAG_LAST_PUSH_FORCE, DIAG_LAST_PUSH_STAMP,
    DIAG_MISSED_CYCLES, DIAG_MODE, DIAG_X_REF, LOCKSTEP_MODE, status_node)


@dataclass(frozen=True)
class DiagnosticEvent:
    """One non-OK DiagnosticStatus: first time seen, how often, worst level."""

    name: str
    level: int
    message: str
    first_t_recv: float
    count: int


@dataclass(frozen=True)
class ControllerReport:
    """One status of the controller: its latched fault (NO_FAULT while armed), missed cycles."""

    t_recv: float
    fault: str
    reason: str
    missed_cycles: int | None


@dataclass(frozen=True)
class DiagnosticsContent:
    """The statuses of one robot, read out; the namespaces seen and the statuses left out."""

    x_ref_t: tuple[float, ...]
    x_ref_v: tuple[float, ...]
    events: tuple[DiagnosticEvent, ...]
    pushes: tuple[tuple[float, float], ...]
    lockstep: bool | None
    controller: tuple[ControllerReport, ...]
    namespaces: tuple[str, ...]
    skipped: int


def topic_namespace(topic: str) -> str:
    """Return the namespace of a resolved topic name: ``/robot1/joint_states`` -> ``/robot1``."""
    namespace = topic.rpartition('/')[0]
    return namespace or '/'


def _level(status: Any) -> int:
    level = status.level
    if isinstance(level, (bytes, bytearray)):
        return int.from_bytes(bytes(level), 'little')
    return int(level)


def _float(values: dict[str, str], key: str) -> float:
    try:
        return float(values.get(key, 'nan'))
    except ValueError:
        return math.nan


def _int(values: dict[str, str], key: str) -> int | None:
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return None


def _push_taken(values: dict[str, str]) -> tuple[float, float] | None:
    """Return the plant's last push: (stamp s of the state it acts after, force N), or None."""
    stamp_ns = _int(values, DIAG_LAST_PUSH_STAMP)
    force = _float(values, DIAG_LAST_PUSH_FORCE)
    if stamp_ns is None or not math.isfinite(force):
        return None
    return stamp_ns / NS_PER_S, force


def read_diagnostics(messages: Iterable[tuple[float, Any]],
                     namespace: str | None) -> DiagnosticsContent:
    """
    Read the set-point, pushes, loop mode, controller reports and non-OK statuses.

    ``messages``: (receive time s, DiagnosticArray); ``namespace``: the robot's (the namespace
    of its joint_states), None to use every status.
    """
    x_ref_t: list[float] = []
    x_ref_v: list[float] = []
    pushes: dict[float, float] = {}
    events: dict[tuple[str, int, str], DiagnosticEvent] = {}
    modes: set[str] = set()
    controller: list[ControllerReport] = []
    seen: set[str] = set()
    skipped = 0
    for t, msg in messages:
        for status in msg.status:
            own, _ = status_node(status.name)
            if own is not None:
                seen.add(own)
                if namespace is not None and own != namespace:
                    skipped += 1
                    continue
            values = {item.key: item.value for item in status.values}
            value = _float(values, DIAG_X_REF)
            if math.isfinite(value):
                x_ref_t.append(float(t))
                x_ref_v.append(value)
            push = _push_taken(values)
            if push is not None:
                pushes.setdefault(*push)
            if DIAG_MODE in values:
                modes.add(values[DIAG_MODE])
            if DIAG_FAULT in values:
                controller.append(ControllerReport(
                    float(t), values[DIAG_FAULT], values.get(DIAG_FAULT_REASON, ''),
                    _int(values, DIAG_MISSED_CYCLES)))
            level = _level(status)
            if level:
                key = (status.name, level, status.message)
                old = events.get(key)
                events[key] = DiagnosticEvent(status.name, level, status.message,
                                              old.first_t_recv if old else float(t),
                                              old.count + 1 if old else 1)
    return DiagnosticsContent(
        tuple(x_ref_t), tuple(x_ref_v), tuple(events.values()), tuple(sorted(pushes.items())),
        (LOCKSTEP_MODE in modes) if modes else None, tuple(controller), tuple(sorted(seen)),
        skipped)
