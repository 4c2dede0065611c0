"""
The contract's plain data as ROS objects.

QoS profiles, message classes from type names, the gain message and diagnostics key-value
pairs.
"""
from __future__ import annotations

import importlib
import math
from typing import Any, Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from ipc_lmi import contract
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout


def qos_profile(spec: contract.QosSpec) -> QoSProfile:
    """Return the rclpy QoSProfile of a contract QoS description (keep-last)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


# The contract's profiles, built once (see ipc_lmi.contract for what each is for).
LATCHED_QOS = qos_profile(contract.GAIN_QOS)
CONTROL_QOS = qos_profile(contract.CONTROL_QOS)
CONTROLLER_STATE_QOS = qos_profile(contract.CONTROLLER_STATE_QOS)
COMMAND_QOS = qos_profile(contract.COMMAND_QOS)
INFO_QOS = qos_profile(contract.COMMAND_INFO_QOS)
DIAGNOSTICS_QOS = qos_profile(contract.DIAGNOSTICS_QOS)
PLANT_STATE_QOS = qos_profile(contract.PLANT_STATE_QOS)
PLANT_CLOCK_QOS = qos_profile(contract.PLANT_CLOCK_QOS)
PLANT_INPUT_QOS = qos_profile(contract.PLANT_INPUT_QOS)
PLANT_COMMAND_QOS = qos_profile(contract.PLANT_COMMAND_QOS)
RECORD_STREAM_QOS = qos_profile(contract.RECORD_STREAM_QOS)
RECORD_BEST_EFFORT_QOS = qos_profile(contract.RECORD_BEST_EFFORT_QOS)
ROBOT_DESCRIPTION_QOS = qos_profile(contract.ROBOT_DESCRIPTION_QOS)
MARKERS_QOS = qos_profile(contract.MARKERS_QOS)
VIEWER_STREAM_QOS = qos_profile(contract.VIEWER_STREAM_QOS)


def message_class(type_name: str) -> Any:
    """
    Return the Python class of a message type named like the contract: 'pkg/msg/Type'.

    Raise ValueError, naming the type, when the name is malformed or no such class is
    installed.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'message type must be like sensor_msgs/msg/JointState, got '
                         f'{type_name!r}')
    package, kind, name = parts
    try:
        cls = getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f'no message type {type_name} is installed ({err})') from err
    if not isinstance(cls, type):
        raise ValueError(f'{type_name} is not a message class')
    return cls


def topic_message_class(topic: str) -> Any:
    """Return the message class of a contract topic (``contract.TOPIC_TYPES``)."""
    return message_class(contract.TOPIC_TYPES[topic])


def gain_message(gain: Iterable[float]) -> Float64MultiArray:
    """Return the message of a gain on ``gain``: its data with the contract's layout."""
    layout = MultiArrayLayout(
        dim=[MultiArrayDimension(label=label, size=size, stride=stride)
             for label, size, stride in contract.GAIN_LAYOUT],
        data_offset=contract.GAIN_DATA_OFFSET)
    return Float64MultiArray(layout=layout, data=[float(k) for k in gain])


def gain_layout_problem(msg: Float64MultiArray) -> str | None:
    """Return why a gain message's layout breaks the contract; None if it is fine."""
    return contract.gain_layout_problem(
        [(dim.label, dim.size, dim.stride) for dim in msg.layout.dim], msg.layout.data_offset)


def format_value(value: object) -> str:
    """Format a diagnostics value: floats to 6 significant digits, sequences element-wise."""
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(item) for item in value) + ']'
    return str(value)


def key_values(values: Mapping[str, object]) -> list[KeyValue]:
    """Return diagnostics KeyValue pairs for a mapping of names to values."""
    return [KeyValue(key=key, value=format_value(value)) for key, value in values.items()]


# DiagnosticStatus.level of each contract level (DIAG_OK, DIAG_WARN, DIAG_ERROR).
DIAGNOSTIC_LEVELS = {contract.DIAG_OK: DiagnosticStatus.OK,
                     contract.DIAG_WARN: DiagnosticStatus.WARN,
                     contract.DIAG_ERROR: DiagnosticStatus.ERROR}
