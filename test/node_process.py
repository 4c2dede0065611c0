"""
The process helpers of the tests: the package's own (ipc_control.demo.processes).

Also one way to spin a test's own node until something holds.
"""
from __future__ import annotations

import time
from typing import Callable

from ipc_control.demo.processes import (  # noqa: F401
    executable, NodeProcess, ros_env, run_executable, wait_until)
import rclpy
from rclpy.node import Node

SPIN_STEP = 0.01   # s: the longest one wait for callbacks blocks before the predicate is read


def spin_until(node: Node, predicate: Callable[[], bool], timeout: float) -> bool:
    """Spin ``node`` until ``predicate()`` holds or ``timeout`` wall seconds pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=SPIN_STEP)
        if predicate():
            return True
    return predicate()
