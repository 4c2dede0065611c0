"""
The base layer's ROS helpers.

The only part of ``ipc_lmi`` that imports rclpy or a ROS interface package
(``test/test_architecture.py`` enforces it).
"""
