"""The project's Fast DDS profile: named unless the user names one, and what it holds."""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from ipc_control.demo.processes import ros_env
from ipc_lmi.dds import PROFILE_VARIABLE, project_profile, use_project_profile
import pytest

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_the_profile_is_named_when_none_is() -> None:
    for environ in ({}, {PROFILE_VARIABLE: ''}):
        assert use_project_profile(environ) == str(project_profile())
        assert environ[PROFILE_VARIABLE] == str(project_profile())


def test_a_profile_the_user_names_stays_in_force() -> None:
    environ = {PROFILE_VARIABLE: '/etc/my_fastdds.xml'}
    assert use_project_profile(environ) == '/etc/my_fastdds.xml'
    assert environ == {PROFILE_VARIABLE: '/etc/my_fastdds.xml'}


def test_user_data_arrives_on_loopback_udp_only() -> None:
    root = ElementTree.parse(project_profile()).getroot()
    participants = root.findall('p:participant', NS)
    assert [p.get('is_default_profile') for p in participants] == ['true']
    locators = participants[0].findall('p:rtps/p:defaultUnicastLocatorList/p:locator', NS)
    assert [[child.tag.split('}')[1] for child in loc] for loc in locators] == [['udpv4']]
    assert locators[0].findtext('p:udpv4/p:address', namespaces=NS) == '127.0.0.1'


def test_reliable_writers_beat_often_enough_to_repair_a_stall_quickly() -> None:
    root = ElementTree.parse(project_profile()).getroot()
    writer = root.find("p:data_writer[@is_default_profile='true']", NS)
    period = writer.find('p:times/p:heartbeatPeriod', NS)
    seconds = int(period.findtext('p:sec', namespaces=NS)) + int(
        period.findtext('p:nanosec', namespaces=NS)) * 1e-9
    assert 0.0 < seconds <= 0.1


PROBE = """
import os
from ipc_lmi.ros.runner import init_ros
import rclpy
init_ros()
node = rclpy.create_node('dds_profile_probe')
with open(f'/proc/{os.getpid()}/maps') as maps:
    ports = sorted({line.split()[-1] for line in maps if 'fastrtps_port' in line})
print('shared-memory input ports:', ports)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.ros
def test_a_project_process_opens_no_shared_memory_input_port() -> None:
    # Fast DDS maps /dev/shm/fastrtps_port<N> for each port it receives on over shared memory.
    env = ros_env()
    env.pop(PROFILE_VARIABLE, None)  # the process names the profile itself (init_ros)
    done = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'shared-memory input ports: []' in done.stdout, done.stdout + done.stderr
