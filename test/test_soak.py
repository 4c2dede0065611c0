"""
Soak: random SIGSTOP/SIGCONT and kills of every node for at least 10 minutes (issue 14).

Plant, controller and gain service run on the wall clock. Every few seconds one of them is
stopped for a random time and continued, or killed and started again. After each fault the
test recovers the robot the documented way (reset the plant, then re-arm the controller) and
checks that nothing wedged: the plant publishes states, the controller answers ``rearm`` and
publishes diagnostics, the gain service answers a parameter request, and the robot balances.
Excluded from ``make test`` (marker ``soak``; run with ``python -m pytest -m soak
test/test_soak.py``); ``IPC_LMI_SOAK_S`` sets the duration.
"""
from __future__ import annotations

import os
import random
import signal
import time
from typing import Callable

from ipc_lmi.contract import basename, GAIN_SERVICE_NODE, REARM_SERVICE, RESET_SERVICE
from node_process import NodeProcess
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger
from test_faults import MAX_TILT, Probe, START_TIMEOUT

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.soak]

SOAK_S = float(os.environ.get('IPC_LMI_SOAK_S', '600'))
PAUSE_S = (3.0, 8.0)         # between faults
STOP_S = (0.02, 2.0)         # how long a SIGSTOP lasts
ALIVE_TIMEOUT = 30.0         # a node that does not answer within this has wedged
SETTLE_S = 4.0


def answers_parameters(node: Node, name: str) -> bool:
    """
    Return True once ``name`` answers a GetParameters request (asked again every 2 s).

    A request sent while only a killed node's stale endpoints are known is never answered
    (service requests are not kept for servers that join later), so it is sent again.
    """
    end = time.monotonic() + ALIVE_TIMEOUT
    while time.monotonic() < end:
        client = AsyncParameterClient(node, name)
        if client.wait_for_services(timeout_sec=2.0):
            future = client.get_parameters(['rate_hz'])
            rclpy.spin_until_future_complete(node, future, timeout_sec=2.0)
            if future.done() and future.result() is not None:
                return True
    return False


def answered(probe: Probe, service: str) -> Trigger.Response | None:
    """Call a Trigger service of the robot; None if it did not answer."""
    try:
        return probe.trigger(basename(service))
    except AssertionError:
        return None


def wedged(node: NodeProcess, service: str, faults: list[str]) -> str:
    """Say which node stopped answering after which faults, with its threads' stacks."""
    os.kill(node.pid, signal.SIGUSR1)  # faulthandler: every thread's stack to its log
    time.sleep(1.0)
    return (f'{service} did not answer after {faults[-5:]} ({len(faults)} faults); its log '
            f'ends:\n{node.output()[-6000:]}')


@pytest.mark.timeout(SOAK_S + 600.0)  # beyond pytest.ini's 300 s: start-up and recoveries
def test_random_stops_and_kills_of_every_node(
        start_node: Callable[..., NodeProcess], ros_node: Node) -> None:
    probe = Probe(ros_node)
    starts = {
        'plant': lambda: start_node('plant', '--ros-args', '-p',
                                    'initial_state:=[0.0, 0.0, 0.05, 0.0]'),
        'controller': lambda: start_node('controller', '--ros-args',
                                         '-p', 'diagnostics_period:=0.5'),
        GAIN_SERVICE_NODE: lambda: start_node(GAIN_SERVICE_NODE),
    }
    nodes = {name: start() for name, start in starts.items()}
    assert probe.spin_until(lambda: len(probe.states) > 100 and probe.diagnostics,
                            START_TIMEOUT)
    generator = random.Random(int(os.environ.get('IPC_LMI_SOAK_SEED', '14')))
    end = time.monotonic() + SOAK_S
    faults = []
    while time.monotonic() < end:
        probe.spin_for(generator.uniform(*PAUSE_S))
        name = generator.choice(sorted(nodes))
        if generator.random() < 0.7:
            pause = generator.uniform(*STOP_S)
            os.kill(nodes[name].pid, signal.SIGSTOP)
            try:
                probe.spin_for(pause)
            finally:
                os.kill(nodes[name].pid, signal.SIGCONT)
            faults.append(f'stop {name} {pause:.2f} s')
        else:
            nodes[name].kill()
            if name == 'controller':
                probe.diagnostics.clear()  # the new one counts its states from zero
            nodes[name] = starts[name]()
            faults.append(f'kill {name}')
        # Nothing wedged: fresh states, the controller's and gain service's services answer.
        count = len(probe.states)
        assert probe.spin_until(lambda: len(probe.states) > count + 20, ALIVE_TIMEOUT), (
            f'plant published no states after {faults[-1]}')
        assert answers_parameters(ros_node, GAIN_SERVICE_NODE), f'gain service after {faults}'
        # The controller itself gets states again (a restarted node is discovered later by
        # some than by others): its count of valid states grows.
        received = probe.received()
        assert probe.spin_until(lambda: probe.received() > received + 20, ALIVE_TIMEOUT), (
            f'controller gets no states after {faults[-1]}')
        if probe.fault() != 'none' or probe.tilt_since(time.time() - 0.5) > MAX_TILT:
            reset = answered(probe, RESET_SERVICE)
            assert reset is not None, wedged(nodes['plant'], RESET_SERVICE, faults)
            assert reset.success
            probe.spin_for(0.5)
            rearm = answered(probe, REARM_SERVICE)
            assert rearm is not None, wedged(nodes['controller'], REARM_SERVICE, faults)
            assert rearm.success, f'rearm after {faults[-1]}: {rearm.message}'
        probe.spin_for(SETTLE_S)
        assert probe.fault() == 'none', (faults[-5:], probe.diagnostics[-1]['fault_reason'])
        recent = [abs(theta) for stamp, theta in probe.states if stamp >= time.time() - 1.0]
        assert recent, (f'no state in the last second after {faults[-5:]}; plant: '
                        + nodes['plant'].output()[-2000:])
        assert max(recent) < MAX_TILT, faults[-5:]
    assert all(node.alive() for node in nodes.values()), faults
    print(f'soak: {len(faults)} faults over {SOAK_S:g} s, all recovered; service responses '
          f'lost and asked again: {probe.lost_responses}')
