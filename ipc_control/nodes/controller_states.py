"""
The controller's ``joint_states`` input: each message's bytes and writer GID, to the core.

How a state comes in depends on the loop mode (docs/controller.md, "Executors"): the loop
thread takes what came since its last cycle itself, at each deadline (``poll``), so no thread
wakes per state, and each state's age counts from its receive stamp (``loop/arrival.py``);
``ros_timer`` takes each state in the executor as it comes; lockstep answers each state in its
callback. The checks are the core's (``loop/controller_core.py``), the writer's verdict
``ControllerSources``'.
"""
from __future__ import annotations

import time
from typing import Any, Callable

from ipc_control.loop.arrival import PollWindow
from ipc_control.loop.controller_core import ControllerCore
from ipc_control.nodes.controller_sources import ControllerSources
from ipc_lmi.contract import JOINT_STATES_TOPIC, LOCKSTEP_MODE, LOOP_THREAD_MODE
from ipc_lmi.ros.gid_subscription import (
    GidSubscription, PUBLISHER_GID, RECEIVED_TIMESTAMP, SEQUENCE_NUMBER)
from ipc_lmi.ros.wire import CONTROL_QOS, CONTROLLER_STATE_QOS
from rclpy.node import Node
from sensor_msgs.msg import JointState

# The most states one poll of the loop thread takes (its queue holds CONTROLLER_STATE_QOS's
# depth): a flood faster than that per cycle waits for the next poll, the cycle does not.
POLL_LIMIT = 4 * CONTROLLER_STATE_QOS.depth


class StateInput:
    """Subscribe to ``joint_states`` for the loop mode; hand each state to the core."""

    def __init__(self, node: Node, core: ControllerCore, sources: ControllerSources,
                 mode: str, answer: Callable[[float], None]) -> None:
        self._core = core
        self._sources = sources
        self._answer = answer   # lockstep: run the cycle for a state taken at this wall time
        self._polls = PollWindow()
        polled, lockstep = mode == LOOP_THREAD_MODE, mode == LOCKSTEP_MODE
        callback = (self._take_answered if lockstep else
                    self._take_polled if polled else self._take)
        # Best effort and deep for the timed loops (contract.CONTROLLER_STATE_QOS says why).
        # Lockstep answers every state, so it stays reliable.
        self._subscription = GidSubscription(
            node, JointState, JOINT_STATES_TOPIC, callback,
            CONTROL_QOS if lockstep else CONTROLLER_STATE_QOS, raw=True, polled=polled)

    def poll(self, now: float) -> None:
        """Take the states that came since the last call: the loop thread, at monotonic ``now``."""
        self._polls.begin(now)
        self._subscription.poll(POLL_LIMIT)

    def destroy(self) -> None:
        """Free the subscription (idempotent)."""
        self._subscription.destroy()

    def _take_at(self, data: bytes, info: dict[str, Any], wall: float) -> bool:
        writer = self._sources.state_writer(info[PUBLISHER_GID], wall)
        return self._core.take_serialized_state(data, info[SEQUENCE_NUMBER], wall, writer)

    def _take(self, data: bytes, info: dict[str, Any]) -> bool:
        return self._take_at(data, info, time.monotonic())   # taken as it comes

    def _take_polled(self, data: bytes, info: dict[str, Any]) -> bool:
        # Taken at a deadline: the state's age counts from when it came.
        return self._take_at(data, info, self._polls.arrival(info[RECEIVED_TIMESTAMP]))

    def _take_answered(self, data: bytes, info: dict[str, Any]) -> None:
        # A dropped message is not answered: the plant then holds its last command and counts
        # a lockstep miss, which is what it does for any missing answer.
        wall = time.monotonic()
        if self._take_at(data, info, wall):
            self._answer(wall)
