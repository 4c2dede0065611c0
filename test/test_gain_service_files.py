"""
The gain service under hostile ``gain_file`` values (issue 21, item 1 and 2).

Each value is refused with a reason that names the problem, answered at once (no blocking on
a FIFO, no reading of an endless device), never repeats the file's contents (in the answer,
the log or ``/diagnostics``), and leaves the node running with its gain.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from ipc_lmi.contract import DIAGNOSTICS_TOPIC, GAIN_SERVICE_NODE, GAIN_TOPIC
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, LATCHED_QOS
from ipc_lmi.untrusted_file import MAX_FILE_BYTES
from node_process import NodeProcess, spin_until
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0
# Generous for a loaded machine: a refusal is a stat and a read of at most 1 MB.
SET_TIMEOUT = 30.0
SECRET = 'SECRET-51c0de'


def hostile_files(folder: Path) -> dict[str, str]:
    """Return each hostile gain_file value and a word its refusal must contain."""
    fifo = folder / 'fifo.yaml'
    os.mkfifo(fifo)
    passwd = folder / 'passwd'
    passwd.write_text(f'root:x:0:0:{SECRET}:/root:/bin/bash\n')
    key = folder / 'id_ed25519'
    key.write_text(f'-----BEGIN OPENSSH PRIVATE KEY-----\n{SECRET}\n: [\n')
    big = folder / 'big.yaml'
    big.write_text(f'# {SECRET}\n' + 'K: [1.0, 2.0, 3.0, 4.0]\n' * (MAX_FILE_BYTES // 20))
    binary = folder / 'binary.yaml'
    binary.write_bytes(b'\xff\xfe\x00' + SECRET.encode())
    (folder / ('d' * 200)).mkdir()
    return {
        'g' * 300: 'too long',                   # a relative name: the OS refuses it
        str(folder / ('d' * 200) / ('e' * 300)): 'too long',
        str(folder / ('sub/' * 1100)): 'too long',
        '/dev/zero': 'character device',
        str(fifo): 'FIFO',
        str(folder): 'directory',
        str(passwd): 'expected a mapping',
        str(key): 'not valid YAML',
        str(big): 'larger than',
        str(binary): 'not UTF-8',
    }


def test_hostile_gain_files_are_refused_and_the_node_lives_on(
        start_node: Callable[..., NodeProcess], ros_node: Node, tmp_path: Path) -> None:
    gains: list[np.ndarray] = []
    rejections: list[str] = []
    ros_node.create_subscription(Float64MultiArray, GAIN_TOPIC,
                                 lambda msg: gains.append(np.array(msg.data)), LATCHED_QOS)

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            rejections.extend(kv.value for kv in status.values if kv.key == 'last_rejection')

    ros_node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                                 DIAGNOSTICS_QOS)
    service = start_node(GAIN_SERVICE_NODE, '--ros-args', '-p', 'diagnostics_period:=0.2')
    assert spin_until(ros_node, lambda: gains, START_TIMEOUT), service.output()
    before = gains[-1].copy()
    client = AsyncParameterClient(ros_node, GAIN_SERVICE_NODE)
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    for value, expected in hostile_files(tmp_path).items():
        future = client.set_parameters([Parameter('gain_file', value=value)])
        rclpy.spin_until_future_complete(ros_node, future, timeout_sec=SET_TIMEOUT)
        assert future.done(), f'gain_file={value[:80]!r}: no answer in {SET_TIMEOUT} s'
        result = future.result().results[0]
        assert not result.successful, value[:80]
        assert expected in result.reason, result.reason
        assert SECRET not in result.reason
        assert service.alive(), service.output()[-2000:]
    rejections.clear()
    assert spin_until(ros_node, lambda: rejections, START_TIMEOUT)
    assert not any(SECRET in text for text in rejections)
    # Still serving: a good retune is applied, and no refused file changed the gain before it.
    assert np.array_equal(gains[-1], before)
    future = client.set_parameters([Parameter('q', value=[400.0, 1.0, 2000.0, 1.0])])
    rclpy.spin_until_future_complete(ros_node, future, timeout_sec=SET_TIMEOUT)
    assert future.done() and future.result().results[0].successful
    assert spin_until(ros_node, lambda: not np.array_equal(gains[-1], before), SET_TIMEOUT)
    service.stop()
    assert SECRET not in service.output()
