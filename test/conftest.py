"""Test-run wide set-up: a ROS domain of our own, LOCALHOST discovery, node process fixtures."""
from __future__ import annotations

import os
from pathlib import Path
import time
from typing import Callable, Iterator

from ipc_control.demo.processes import claim_domain, DomainClaim, NodeProcess
from ipc_lmi.dds import use_project_profile
import pytest

# Domains 1..100 for tests (the acceptance checks use 120..219, the demo 220..232).
TEST_DOMAINS = range(1, 101)
_claims: list[DomainClaim] = []


def pytest_configure(config: pytest.Config) -> None:
    """Set the domain before anything initialises rclpy, in this process and its children."""
    claim = claim_domain(TEST_DOMAINS, purpose='pytest')
    _claims.append(claim)
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # This process reads the nodes' topics too: the same transport as theirs (ipc_lmi/dds.py).
    use_project_profile()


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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the soak tests unless the run asks for them (``-m soak``): not in ``make test``."""
    soak_asked = 'soak' in (config.option.markexpr or '')
    skip = pytest.mark.skip(reason='soak test: run with -m soak')
    for item in items:
        if 'soak' in item.keywords and not soak_asked:
            item.add_marker(skip)
