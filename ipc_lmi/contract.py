"""
The wire contract of ipc_lmi: every name and layout that crosses a process boundary.

Topic and service names, joint names, the state layout, the ``command_info`` fields, the
diagnostics keys and the QoS of each stream live here and only here. It imports no ROS, so
the bag reader and the analysis use it as well as the nodes (``ipc_lmi.ros_common`` turns the
QoS descriptions into rclpy profiles).
"""
from __future__ import annotations

STATE_NAMES = ('x', 'xdot', 'theta', 'thetadot')
