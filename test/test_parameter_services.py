"""
Parameter services of every node over ROS, as rclpy defines them, and no request ends a node.

``set_parameters`` answers one result per parameter (a read-only or bad entry refused with its
own reason, the others applied), ``set_parameters_atomically`` is all or nothing, malformed
entries (an unknown ParameterValue type, an empty or undeclared name) are refused with a reason
and the node lives on; ``param dump`` then ``param load`` (what ``ros2 param dump`` writes and
``ros2 param load`` sends) changes nothing and refuses only the read-only entries; a node
started with its own dump as ``--params-file`` has the same parameters.
"""
from __future__ import annotations

from pathlib import Path

from ipc_lmi.ros.parameter_services import ParameterServices
from node_process import NodeProcess, run_executable, spin_until
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
import yaml

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0   # wall s for a process to come up on a loaded machine
CALL_TIMEOUT = 30.0
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Each node, the arguments that keep it light without peers, a live parameter with a valid new
# value and a read-only one. Lockstep: without a peer the plant waits instead of stepping.
NODES = {
    'gain_service': ((), ('r', 2.0), 'rate_hz'),
    'controller': (('-p', 'lockstep:=true'), ('x_ref', 0.1), 'v_max'),
    'plant': (('-p', 'lockstep:=true'), ('disturbance_duration', 0.2), 'physics_rate_hz'),
}
READY = {'gain_service': 'initial design', 'controller': 'control loop mode',
         'plant': 'plant ready'}
# How long the param tool looks for a node in the graph (ros2param's --timeout, default 1 s):
# a node started just now on a loaded machine may take seconds to be discovered by a new process.
FIND = ('--timeout', '20')
# Read-only in every rclpy 7.1 node (Jazzy), besides each node's own.
RCLPY_READ_ONLY = {'start_type_description_service'}


def call(node: Node, future) -> object:
    assert spin_until(node, future.done, CALL_TIMEOUT), 'service call timed out'
    return future.result()


def start(start_node, name: str, *args: str) -> NodeProcess:
    extra, _, _ = NODES[name]
    proc = start_node(name, '--ros-args', *extra, *args)
    assert proc.wait_for_output(READY[name], START_TIMEOUT), proc.output()[-3000:]
    return proc


def raw_set(node: Node, target: str, parameters: list[ParameterMsg], atomic: bool = False):
    srv, name = ((SetParametersAtomically, 'set_parameters_atomically') if atomic
                 else (SetParameters, 'set_parameters'))
    client = node.create_client(srv, f'/{target}/{name}')
    assert client.wait_for_service(timeout_sec=START_TIMEOUT)
    return call(node, client.call_async(srv.Request(parameters=parameters)))


def dump(name: str) -> dict[str, object]:
    result = run_executable('param', ['dump', f'/{name}', *FIND], timeout=START_TIMEOUT)
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout)


def param_values(dumped: dict[str, object], name: str) -> dict[str, object]:
    return dumped[f'/{name}']['ros__parameters']


@pytest.mark.parametrize('name, args, ready', [
    ('record', ('--output', 'BAG'), 'record: recording'),
    ('relay', ('--ros-args', '-p', 'loss:=0.1'), ''),
])
def test_record_and_relay_refuse_malformed_entries(name, args, ready, start_node, ros_node,
                                                   tmp_path: Path) -> None:
    args = tuple(str(tmp_path / 'bag') if a == 'BAG' else a for a in args)
    proc = start_node(name, *args)
    if ready:
        assert proc.wait_for_output(ready, START_TIMEOUT), proc.output()[-3000:]
    bad_type = ParameterMsg(name='use_sim_time', value=ParameterValue(type=99))
    empty = ParameterMsg(name='', value=ParameterValue(type=ParameterType.PARAMETER_BOOL))
    results = raw_set(ros_node, name, [bad_type, empty]).results
    assert [r.successful for r in results] == [False, False]
    assert 'unknown ParameterValue type 99' in results[0].reason
    assert not raw_set(ros_node, name, [bad_type], atomic=True).result.successful
    assert None not in param_values(dump(name), name).values()
    assert proc.alive() and 'Traceback' not in proc.output()


@pytest.mark.parametrize('name', sorted(NODES))
def test_malformed_entries_are_refused_and_the_node_lives(name, start_node, ros_node) -> None:
    proc = start(start_node, name)
    _, (live, value), read_only = NODES[name]
    good = Parameter(live, value=value).to_parameter_msg()
    bad_type = ParameterMsg(name=live, value=ParameterValue(type=99))
    empty = ParameterMsg(name='', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                       double_value=1.0))
    undeclared = ParameterMsg(name='no_such_parameter', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=1.0))
    ro = Parameter(read_only, value=1.0).to_parameter_msg()
    response = raw_set(ros_node, name, [bad_type, empty, undeclared, ro, good])
    results = response.results
    assert len(results) == 5
    assert not results[0].successful and 'unknown ParameterValue type 99' in results[0].reason
    assert not results[1].successful and 'name must not be empty' in results[1].reason
    assert not results[2].successful
    assert "undeclared parameter(s): ['no_such_parameter']" in results[2].reason
    assert not results[3].successful
    assert results[3].reason == f'Trying to set a read-only parameter: {read_only}.'
    assert results[4].successful, results[4].reason  # the others do not hold it back
    values = param_values(dump(name), name)
    assert values[live] == value and '' not in values
    # Atomic: one bad entry refuses the whole request, with the reason.
    other = Parameter(live, value=values[live] * 0.5).to_parameter_msg()
    for bad in (bad_type, empty, undeclared, ro):
        result = raw_set(ros_node, name, [other, bad], atomic=True).result
        assert not result.successful and result.reason, bad
    assert param_values(dump(name), name)[live] == value
    # rclpy's live use_sim_time would move a running loop to another clock: refused.
    sim_time = Parameter('use_sim_time', value=True).to_parameter_msg()
    refused = raw_set(ros_node, name, [sim_time]).results[0]
    assert not refused.successful and 'start-up only' in refused.reason
    assert proc.alive() and 'Traceback' not in proc.output()


def test_gain_service_entries_apply_one_by_one_and_equal_values_do_not_solve(
        start_node, ros_node) -> None:
    proc = start(start_node, 'gain_service')
    gains: list[list[float]] = []
    ros_node.create_subscription(Float64MultiArray, 'gain', lambda m: gains.append(
        list(m.data)), LATCHED)
    assert spin_until(ros_node, lambda: gains, START_TIMEOUT)
    client = AsyncParameterClient(ros_node, 'gain_service')
    assert client.wait_for_services(timeout_sec=START_TIMEOUT)
    # A valid q and a bad x0 in one SetParameters call: q applies, x0 is refused on its own.
    results = call(ros_node, client.set_parameters([
        Parameter('q', value=[400.0, 1.0, 2000.0, 1.0]),
        Parameter('x0', value=[0.0, 0.1])])).results
    assert results[0].successful and not results[1].successful
    assert '4 entries' in results[1].reason and 'q=' not in results[1].reason.split(':')[0]
    assert spin_until(ros_node, lambda: len(gains) == 2, CALL_TIMEOUT)
    # Equal values: accepted, no new solve, no new gain.
    results = call(ros_node, client.set_parameters([
        Parameter('q', value=[400.0, 1.0, 2000.0, 1.0]), Parameter('r', value=1.0)])).results
    assert all(r.successful for r in results)
    spin_until(ros_node, lambda: False, 0.5)
    assert len(gains) == 2
    assert proc.output().count('accepted q=') == 1
    # Atomic: a valid q with a refused r changes nothing.
    result = call(ros_node, client.set_parameters_atomically([
        Parameter('q', value=[200.0, 1.0, 2000.0, 1.0]), Parameter('r', value=0.0)])).result
    assert not result.successful and 'r out of range' in result.reason
    # `ros2 param set robust_rod_mass "[]"` sends an empty bool array: typed as doubles.
    set_empty = run_executable('param', ['set', '/gain_service', 'robust_rod_mass', '[]', *FIND])
    assert set_empty.returncode == 0 and 'Set parameter successful' in set_empty.stdout
    got = run_executable('param', ['get', '/gain_service', 'robust_rod_mass', *FIND])
    assert got.stdout.startswith('Double values are: []'), got.stdout
    # A string for a double array, and deleting (NOT_SET), are refused by type.
    refused = run_executable('param', ['set', '/gain_service', 'q_full', "''", *FIND])
    assert refused.returncode == 1
    assert "expected 'Type.DOUBLE_ARRAY' got 'Type.STRING'" in refused.stderr
    for name in ('q_full', 'robust_rod_mass', 'r'):
        result = call(ros_node, client.delete_parameters([name])).results[0]
        assert not result.successful and 'cannot be undeclared' in result.reason
    values = param_values(dump('gain_service'), 'gain_service')
    assert values['q'] == [400.0, 1.0, 2000.0, 1.0] and values['r'] == 1.0
    assert values['q_full'] == [] and values['robust_rod_mass'] == []
    assert len(gains) == 2


@pytest.mark.parametrize('name', sorted(NODES))
def test_dump_load_round_trip_and_dump_as_params_file(name, start_node, ros_node,
                                                      tmp_path: Path) -> None:
    proc = start(start_node, name)
    gains: list[list[float]] = []
    if name == 'gain_service':
        ros_node.create_subscription(Float64MultiArray, 'gain', lambda m: gains.append(
            list(m.data)), LATCHED)
        assert spin_until(ros_node, lambda: gains, START_TIMEOUT)
    dumped = dump(name)
    values = param_values(dumped, name)
    assert None not in values.values(), values   # every parameter has a type and a value
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.dump(dumped, default_flow_style=False))
    loaded = run_executable('param', ['load', f'/{name}', str(path), *FIND],
                            timeout=START_TIMEOUT)
    refused = {line.split()[2] for line in loaded.stderr.splitlines()
               if line.startswith('Set parameter ') and ' failed: ' in line}
    accepted = {line.split()[2] for line in loaded.stdout.splitlines()
                if line.startswith('Set parameter ') and line.endswith(' successful')}
    descriptors = run_executable('param', ['describe', f'/{name}', *sorted(values), *FIND])
    read_only, current = set(), None
    for line in descriptors.stdout.splitlines():
        if line.startswith('Parameter name: '):
            current = line.split(': ', 1)[1]
        elif line.strip() == 'Read only: true':
            read_only.add(current)
    assert RCLPY_READ_ONLY <= read_only
    assert refused == read_only, loaded.stderr
    assert accepted == set(values) - read_only, loaded.stdout
    for line in loaded.stderr.splitlines():
        parameter = line.split()[2]
        assert line.endswith(f'Trying to set a read-only parameter: {parameter}.'), line
    assert param_values(dump(name), name) == values, 'loading its own dump changed something'
    if name == 'gain_service':
        assert 'accepted ' not in proc.output(), 'an unchanged design was solved again'
    proc.stop()
    # The dump as --params-file: the node starts and has the same parameters.
    again = start(start_node, name, '--params-file', str(path))
    assert param_values(dump(name), name) == values, again.output()[-2000:]
    if name == 'gain_service':
        # The same design: the restarted service publishes the same gain (same solver, same
        # inputs; 1e-9 relative covers a different thread interleaving of the BLAS sums).
        assert spin_until(ros_node, lambda: len(gains) >= 2, START_TIMEOUT)
        assert gains[-1] == pytest.approx(gains[0], rel=1e-9)
    assert again.alive() and 'Traceback' not in again.output()


def test_an_unexpected_exception_in_a_callback_is_a_refusal_not_a_crash(ros_node) -> None:
    # Issue 21: OSError (File name too long) escaped the gain service's on-set callback and
    # ended the node. The service boundary answers any exception as a refusal.
    node = rclpy.create_node(f'callback_raises_{id(ros_node)}', start_parameter_services=False)
    try:
        node.declare_parameter('name', 'a')
        services = ParameterServices(node)

        def explode(parameters: list[Parameter]) -> object:
            raise OSError(36, 'File name too long')

        node.add_on_set_parameters_callback(explode)
        msg = Parameter('name', value='b' * 10_000).to_parameter_msg()
        one = services._set(SetParameters.Request(parameters=[msg]), SetParameters.Response())
        assert not one.results[0].successful
        assert 'OSError' in one.results[0].reason and len(one.results[0].reason) < 300
        atomic = services._set_atomically(SetParametersAtomically.Request(parameters=[msg]),
                                          SetParametersAtomically.Response())
        assert not atomic.result.successful and 'nothing was set' in atomic.result.reason
        assert node.get_parameter('name').value == 'a'
    finally:
        node.destroy_node()
