"""
``source env.sh; ros2 ...``: the stand-in for the ros2 CLI does what the README tells a user.

Each command runs through bash as a user types it, against nodes started by the test, and the
first lines are those Jazzy's ros2cli prints (ros2param, ros2service, ros2topic, ros2run).
``env.sh`` also puts the ROS wheels' ament index on ``AMENT_PREFIX_PATH``, so a real ros2 CLI
would find ``sensor_msgs`` (``ros2 interface show``) and every package (``ros2 pkg list``).
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

from node_process import ros_env, wait_until
import pytest

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
START_TIMEOUT = 60.0     # wall s for a node to come up on a loaded machine
COMMAND_TIMEOUT = 120.0  # wall s for one ros2 command (rclpy start-up and discovery)


def ros2(command: str) -> subprocess.CompletedProcess[str]:
    """Run ``ros2 COMMAND`` in bash after ``source env.sh``, as a user would."""
    script = f'source ./env.sh >/dev/null && ros2 {command}'
    env = ros_env()
    env.pop('AMENT_PREFIX_PATH', None)  # what a fresh shell has: env.sh sets it
    return subprocess.run(['bash', '-c', script], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=COMMAND_TIMEOUT)


def test_env_sh_puts_the_wheels_ament_index_on_the_path() -> None:
    script = ('source ./env.sh >/dev/null && python -c "from ament_index_python.packages '
              'import get_package_share_directory as s, get_packages_with_prefixes as p; '
              "print(s('sensor_msgs')); print(sorted(p()))\"")
    env = ros_env()
    env.pop('AMENT_PREFIX_PATH', None)
    done = subprocess.run(['bash', '-c', script], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=COMMAND_TIMEOUT)
    assert done.returncode == 0, done.stderr
    share, packages = done.stdout.splitlines()[:2]
    # What `ros2 interface show sensor_msgs/msg/JointState` reads.
    assert (Path(share) / 'msg' / 'JointState.msg').is_file()
    for name in ('ipc_lmi', 'sensor_msgs', 'std_srvs', 'geometry_msgs', 'rclpy'):
        assert f"'{name}'" in packages, name


def test_run_lists_the_executables_and_anything_else_says_what_is_available() -> None:
    missing = ros2('run ipc_lmi nosuch')
    assert missing.returncode == 1 and missing.stderr.startswith('No executable found')
    for name in ('plant', 'controller', 'gain_service', 'record', 'analyze'):
        assert name in missing.stderr
    assert "Package 'other_pkg' not found" in ros2('run other_pkg x').stderr
    launch = ros2('launch ipc_lmi bringup.launch.py')
    assert launch.returncode == 1 and 'no `ros2 launch` here' in launch.stderr
    assert 'Running it by hand' in launch.stderr and len(launch.stderr.splitlines()) == 1
    for command in ('bag record /joint_states', 'service list', 'node info /plant'):
        done = ros2(command)
        assert done.returncode == 1 and len(done.stderr.splitlines()) == 1, command
        assert 'available are `ros2 run ipc_lmi EXE`' in done.stderr
    helped = ros2('run ipc_lmi analyze --help')
    assert helped.returncode == 0 and 'usage: analyze' in helped.stdout


def test_param_service_and_topic_commands_against_running_nodes(start_node) -> None:
    service = start_node('gain_service')
    plant = start_node('plant', '--ros-args', '-p', 'lockstep:=true')
    assert service.wait_for_output('initial design', START_TIMEOUT), service.output()
    assert plant.wait_for_output('plant ready', START_TIMEOUT), plant.output()

    done = ros2('param set /gain_service q "[400.0, 1.0, 2000.0, 1.0]"')
    assert done.returncode == 0 and done.stdout.startswith('Set parameter successful')
    done = ros2('param get /gain_service q')
    assert done.stdout.startswith('Double values are: [400.0, 1.0, 2000.0, 1.0]')
    assert ros2('param get /gain_service r').stdout.startswith('Double value is: 1.0')
    assert ros2('param get /plant lockstep').stdout.startswith('Boolean value is: True')
    refused = ros2('param set /gain_service r 0.0')
    assert refused.returncode == 0   # as ros2cli: the reason is printed, the exit is 0
    assert refused.stderr.startswith('Setting parameter failed: Parameter r out of range')
    assert 'Traceback' not in refused.stderr
    assert ros2('param get /gain_service nosuch').stderr.startswith('Parameter not set')
    listed = ros2('param list /gain_service').stdout.splitlines()
    assert '  q' in listed and '  robust_rod_mass' in listed
    described = ros2('param describe /gain_service rate_hz').stdout.splitlines()
    assert described[:2] == ['Parameter name: rate_hz', '  Type: double']
    assert '    Read only: true' in described
    dumped = ros2('param dump /gain_service')
    assert dumped.stdout.startswith('/gain_service:\n  ros__parameters:\n')
    missing = ros2('param --timeout 2 get /no_such_node q')
    assert missing.returncode == 1 and missing.stderr.startswith('Node not found')

    reset = ros2('service call /plant/reset std_srvs/srv/Trigger')
    assert reset.returncode == 0, reset.stderr
    assert 'requester: making request: std_srvs.srv.Trigger_Request()' in reset.stdout
    assert "response:\nstd_srvs.srv.Trigger_Response(success=True, message='reset queued" in (
        reset.stdout)
    pushed = ros2('topic pub --once /disturbance geometry_msgs/msg/Wrench "{force: {x: 1.0}}"')
    assert pushed.returncode == 0, pushed.stderr
    assert ('publisher: beginning loop\npublishing #1: geometry_msgs.msg.Wrench(force='
            'geometry_msgs.msg.Vector3(x=1.0, y=0.0, z=0.0)') in pushed.stdout
    echoed = ros2('topic echo --once /joint_states')
    assert echoed.returncode == 0, echoed.stderr
    assert echoed.stdout.startswith('header:\n  stamp:\n    sec: ')
    assert '\nname:\n- cart_joint\n- pendulum_joint\n' in echoed.stdout
    assert echoed.stdout.endswith('---\n')
    bad = ros2('service call /plant/reset std_srvs/srv/Empty')
    assert bad.returncode == 1 and 'std_srvs/srv/Trigger services only' in bad.stderr


LATCHED_PUBLISHER = """
import sys, time, rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('latched_publisher')
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_publisher(String, sys.argv[1], qos).publish(String(data='latched once'))
time.sleep(60)   # the sample stays offered to late readers until the test ends this process
"""


def test_echo_of_a_latched_topic_waits_for_its_publisher_when_a_reader_came_first(
        ros_node) -> None:
    """
    A reader names the topic's type first; the QoS is still chosen from the publisher.

    As CI saw with /gain (the controller's reader discovered before the gain service's
    writer): a reader chosen volatile before the writer is known never gets the latched
    message. Here the writer's process starts only after the stand-in saw the reader, and
    publishes at once, before anyone has matched it.
    """
    from std_msgs.msg import String
    topic = f'/standin_latched_{os.getpid()}'
    ros_node.create_subscription(String, topic, lambda msg: None, 10)
    script = (f'source ./env.sh >/dev/null && ros2 topic echo --once --spin-time 30 '
              f'--timeout 30 {topic}')
    echo = subprocess.Popen(['bash', '-c', script], cwd=ROOT, env=ros_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    publisher = None
    try:
        assert wait_until(lambda: any(name.startswith('_ros2cli_')
                                      for name in ros_node.get_node_names()), START_TIMEOUT)
        wait_until(lambda: False, 1.0)   # the stand-in sees the reader (and the type) now
        publisher = subprocess.Popen([sys.executable, '-c', LATCHED_PUBLISHER, topic],
                                     env=ros_env())
        out, err = echo.communicate(timeout=COMMAND_TIMEOUT)
    finally:
        if echo.poll() is None:
            os.killpg(echo.pid, signal.SIGKILL)   # bash and the stand-in under it
            echo.communicate()
        if publisher is not None:
            publisher.kill()
            publisher.wait()
    assert echo.returncode == 0, err
    assert out == 'data: latched once\n---\n'
