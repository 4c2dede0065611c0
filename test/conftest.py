"""Test-run wide set-up: a ROS domain of our own, LOCALHOST discovery, node process fixtures."""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import time
from typing import Callable, Iterator

from node_process import NodeProcess
import pytest

# Domains 1..100 for tests (the acceptance checks use 120..219). A lock file per domain keeps
# two test runs on the same machine apart.
_DOMAIN_RANGE = range(1, 101)
_domain_lock = None


def _claim_domain() -> int:
    global _domain_lock
    start = os.getpid() % len(_DOMAIN_RANGE)
    for offset in range(len(_DOMAIN_RANGE)):
        domain = _DOMAIN_RANGE[(start + offset) % len(_DOMAIN_RANGE)]
        handle = open(f'/tmp/ipc_lmi_test_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _domain_lock = handle
        return domain
    raise RuntimeError('no free ROS domain for the tests')


def pytest_configure(config: pytest.Config) -> None:
    """Set the domain before anything initialises rclpy, in this process and its children."""
    if 'ROS_DOMAIN_ID' not in os.environ or 'IPC_LMI_KEEP_DOMAIN' not in os.environ:
        os.environ['ROS_DOMAIN_ID'] = str(_claim_domain())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


StartNode = Callable[..., NodeProcess]


@pytest.fixture
def start_node(tmp_path: Path) -> Iterator[StartNode]:
    """Start package executables as processes; all of them are ended when the test ends."""
    started: list[NodeProcess] = []

    def start(name: str, *args: str, env: dict[str, str] | None = None) -> NodeProcess:
        proc = NodeProcess(name, args, tmp_path, env)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()


@pytest.fixture
def ros_node() -> Iterator[object]:
    """Yield an rclpy node in this test process, on the run's domain."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f'test_probe_{os.getpid()}_{time.monotonic_ns()}')
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown()
