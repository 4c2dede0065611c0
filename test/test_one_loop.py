"""
One control loop: the nodes in lockstep and the offline simulator command the same voltages.

The offline simulator (``ipc_sim.closed_loop``) judges the designs of the reproduction report,
the spec check and the study's figures; it must be the loop the ``controller`` node runs. Both
run the one law and latch of ``ipc_lmi.loop_law`` (``ipc_sim`` may not import
``ipc_control``), and the simulator models the plant's side as the lockstep plant does it: the
answer to the state at t_k is held over [t_k, t_k+1] (``delay_samples = 0``).

The ROS check starts ``plant`` and ``controller`` as processes in lockstep from a tilt, with
the shipped gain file and loop parameters, records every command with the state it answered
(``controller/command_info``) and what went on ``motor_voltage``, and runs the offline
simulator in this process from the same state with the same gain and settings. Both sides step
the same pybullet model at the same physics rate from the same state with the same forces, and
every float crosses DDS unchanged, so states and commands agree bit for bit (measured: 0.0);
``TOLERANCE`` is therefore 0: a copy of the loop that drifts by one ulp (a sum in another
order) fails, and any modelled difference (a delay, the first command, the saturation, the
latch) moves the voltages by volts at once.

Three runs, each through one part of the loop: a recovery from 0.3 rad whose first commands
saturate at ``v_max``; the same start with ``x_limit`` lowered to 0.1 m, which the cart crosses
mid-run (the latch commands 0 V from then on and the rod falls); and a cart that starts beyond
that limit moving back inside, where only the latch's memory keeps the 0 V.
"""
from __future__ import annotations

from typing import Callable

from ipc_control.design.gain_file import read_gain_file
from ipc_control.loop.control_law import compute_command, GainHolder
from ipc_control.loop.safety import SafetyLimits, SafetyMonitor
from ipc_lmi import loop_law
from ipc_lmi.contract import DIAG_COMMAND_READERS, DIAG_INFO_READERS, DIAG_STATE_READERS
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.ros.wire import RECORD_STREAM_QOS
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings, Trajectory
from ipc_sim.plant.core import PlantCore, PlantSettings
from ipc_sim.robot import Robot
from node_process import ReaderCounts, set_pause_at, spin_until
import numpy as np
import pytest
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray

CONFIG = default_config_dir()
GAIN_FILE = CONFIG / 'gain.yaml'
PARAMS = load_physical_params(CONFIG / 'physical.yaml')
TILT = [0.0, 0.0, 0.3, 0.0]  # the first commands of the shipped gain saturate (13 of them)
RETURNING = [-0.12, 1.0, 0.0, 0.0]  # beyond x_limit 0.1 m, back inside after 5 periods
SECONDS = 2.0       # plant time compared
TOLERANCE = 0.0     # V and state units: the same code on the same machine agrees to the bit
START_TIMEOUT = 60.0
SIM_TIMEOUT = 60.0
LOW_X_LIMIT = 0.1   # m
# Scenario -> (initial state, the offline loop, the controller's extra parameters).
# LoopSettings() are the shipped plant and controller parameters (test_closed_loop_sim.py).
SCENARIOS = {
    'saturating_recovery': (TILT, LoopSettings(), ()),
    'x_limit_latch': (TILT, LoopSettings(x_limit=LOW_X_LIMIT), ('-p', f'x_limit:={LOW_X_LIMIT}')),
    'latch_holds': (RETURNING, LoopSettings(x_limit=LOW_X_LIMIT),
                    ('-p', f'x_limit:={LOW_X_LIMIT}')),
}
# Matched readers before the run: joint_states (the controller), motor_voltage (the plant and
# this test), command_info (this test); each node reports its writers' count on /diagnostics.
MATCH_KEYS = {DIAG_STATE_READERS: 1, DIAG_COMMAND_READERS: 2, DIAG_INFO_READERS: 1}
# command_info fields
VERSION, VOLTAGE, X_REF, X, XDOT, THETA, THETADOT, STAMP = range(8)


def _offline(initial: list[float], settings: LoopSettings, samples: int) -> Trajectory:
    """Run the offline loop for ``samples`` control periods (less if the rod falls)."""
    with ClosedLoopSimulator(PARAMS, settings) as sim:
        return sim.run(read_gain_file(GAIN_FILE).K, initial,
                       (samples - 1) / settings.control_rate_hz)


def _lockstep_in_process(initial: list[float], settings: LoopSettings,
                         samples: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Step the plant's core under the controller's own pieces, as the nodes do in lockstep.

    Per period: the state out, the controller's cycle (SafetyMonitor.check at age 0, then
    compute_command), the answer in, one period of physics. Returns (states, voltages).
    """
    robot = Robot(PARAMS, settings.physics_rate_hz)
    try:
        core = PlantCore(robot, PlantSettings(publish_rate_hz=settings.control_rate_hz,
                                              supply_voltage=settings.supply_voltage,
                                              initial_state=tuple(initial)))
        holder = GainHolder(read_gain_file(GAIN_FILE).K, 'gain file')
        monitor = SafetyMonitor(SafetyLimits(settings.theta_limit, settings.x_limit, 0.01),
                                latch_stale=False)
        states, volts = [], []
        for _ in range(samples):
            state = tuple(core.state.tolist())
            voltage = 0.0
            if monitor.check(state, 0.0, core.sim_time):
                voltage = compute_command(holder.snapshot(), state, 0.0, settings.v_max).voltage
            states.append(state)
            volts.append(voltage)
            core.command(voltage)
            core.advance()
    finally:
        robot.close()
    return np.array(states), np.array(volts)


def _assert_same_loop(states: np.ndarray, volts: np.ndarray, offline: Trajectory) -> None:
    """Assert the commands (and the states they answered) agree sample by sample."""
    n = len(offline.voltage)
    assert len(volts) >= n, f'{len(volts)} commands, the offline loop has {n}'
    volt_error = np.abs(volts[:n] - offline.voltage)
    state_error = np.abs(states[:n] - offline.states)
    first = int(np.argmax(volt_error > TOLERANCE))
    assert np.max(volt_error) <= TOLERANCE, (
        f'commands differ by up to {np.max(volt_error):.3g} V; first at sample {first} '
        f'(t = {offline.t[first]:.3f} s): nodes {volts[first]!r}, offline '
        f'{offline.voltage[first]!r}')
    assert np.max(state_error) <= TOLERANCE, f'states differ by {np.max(state_error):.3g}'


@pytest.mark.parametrize('scenario', sorted(SCENARIOS))
def test_plant_core_under_the_controller_pieces_is_the_offline_loop(scenario: str) -> None:
    """In process, no ROS: the same check on the pure pieces both processes run."""
    initial, settings, _ = SCENARIOS[scenario]
    samples = int(round(SECONDS * settings.control_rate_hz))
    offline = _offline(initial, settings, samples)
    states, volts = _lockstep_in_process(initial, settings, samples)
    _assert_same_loop(states, volts, offline)
    _assert_the_scenario_runs_its_paths(scenario, offline, settings)


def _assert_the_scenario_runs_its_paths(scenario: str, offline: Trajectory,
                                        settings: LoopSettings) -> None:
    """Each scenario exercises what it is for: saturation, the latch mid-run, its memory."""
    volts, cart = offline.voltage, np.abs(offline.states[:, 0])
    if scenario == 'saturating_recovery':
        assert np.sum(np.abs(volts) == settings.v_max) >= 5
        assert not offline.faulted and not offline.fell
        return
    latched_at = int(np.argmax(cart > settings.x_limit))
    assert offline.faulted and np.all(volts[latched_at:] == 0.0)
    if scenario == 'x_limit_latch':
        assert 10 <= latched_at < len(volts) - 10 and np.any(volts[:latched_at] != 0.0)
    else:  # latched at once; the cart comes back inside and the latch alone keeps 0 V
        assert latched_at == 0 and np.any(cart[1:len(volts) // 2] <= settings.x_limit)


def test_the_loop_law_cycle_is_the_controllers_cycle() -> None:
    """loop_law.cycle (offline) == SafetyMonitor.check + compute_command (controller), bit-wise."""
    rng = np.random.default_rng(7)
    gain = read_gain_file(GAIN_FILE).K
    holder = GainHolder(gain, 'gain file')
    limits = SafetyLimits(0.5, 1.0, 0.01)
    for _ in range(50):
        monitor, latched = SafetyMonitor(limits, latch_stale=False), False
        for state in rng.normal(0.0, [0.4, 1.0, 0.2, 2.0], size=(40, 4)).tolist():
            decision = loop_law.cycle(holder.snapshot().gain, state, 0.05, 10.0,
                                      limits.theta_limit, limits.x_limit, latched)
            voltage = 0.0
            if monitor.check(tuple(state), 0.0, 0.0):
                voltage = compute_command(holder.snapshot(), state, 0.05, 10.0).voltage
            assert decision.voltage == voltage
            assert decision.latched == (monitor.fault is not None)
            latched = decision.latched


@pytest.mark.ros
@pytest.mark.parametrize('scenario', sorted(SCENARIOS))
def test_nodes_in_lockstep_command_what_the_offline_simulator_commands(
        scenario: str, start_node: Callable, ros_node: Node) -> None:
    initial, settings, controller_args = SCENARIOS[scenario]
    offline = _offline(initial, settings, int(round(SECONDS * settings.control_rate_hz)))
    samples = len(offline.voltage)  # up to the fall, where the offline run ends
    info: list[list[float]] = []
    volts: list[float] = []
    ros_node.create_subscription(Float64MultiArray, 'controller/command_info',
                                 lambda m: info.append(list(m.data)), RECORD_STREAM_QOS)
    ros_node.create_subscription(Float64, 'motor_voltage', lambda m: volts.append(m.data),
                                 RECORD_STREAM_QOS)
    readers = ReaderCounts(ros_node, MATCH_KEYS)
    # The plant starts paused before its first state (pause_at 0): the run starts only once
    # every writer has matched its readers, so no state and no answer is lost to discovery.
    plant = start_node('plant', '--ros-args', '-p', 'lockstep:=true',
                       '-p', 'lockstep_timeout:=5.0', '-p', 'pause_at:=0.0',
                       '-p', f'initial_state:={initial}')
    controller = start_node('controller', '--ros-args', '-p', 'lockstep:=true',
                            '-p', 'publish_command_info:=true', '-p', f'gain_file:={GAIN_FILE}',
                            '-p', 'diagnostics_period:=0.2', *controller_args)

    assert spin_until(ros_node, readers.matched, START_TIMEOUT), (
        f'readers {readers.counts}: ' + controller.output()[-2000:] + plant.output()[-2000:])
    # Run, and stop again before the state of SECONDS + 1 (a bounded run).
    set_pause_at(ros_node, SECONDS + 1.0, START_TIMEOUT)
    assert spin_until(ros_node, lambda: info, START_TIMEOUT), (
        'no command: ' + controller.output()[-2000:] + plant.output()[-2000:])
    assert info[0][X:THETADOT + 1] == initial, 'the first state answered is not the initial'

    def start() -> int:
        """Return the row of the first applied command: the last state still the initial one."""
        rows = np.array(info)[:, X:THETADOT + 1]
        return int(np.nonzero(np.all(rows == initial, axis=1))[0][-1])

    def enough() -> bool:
        return min(len(info), len(volts)) >= start() + samples

    assert spin_until(ros_node, enough, SIM_TIMEOUT), (
        f'{len(info)} records, {len(volts)} voltages: ' + plant.output()[-2000:])
    rows = np.array(info)
    first = start()
    # The plant held its initial state until the first answer (a held state would go out again
    # after lockstep_timeout): every record before it is that state.
    assert np.all(rows[:first + 1, X:THETADOT + 1] == initial)
    run = rows[first:first + samples]
    periods = np.round((run[:, STAMP] - run[0, STAMP]) * settings.control_rate_hz)
    assert np.array_equal(periods, np.arange(samples)), 'a period lost or answered twice'
    assert np.all(run[:, VERSION] == 0.0), 'the gain file is the only gain'
    # The records are what went on the wire, one per command, in order.
    common = min(len(volts), len(rows))
    assert np.array_equal(np.array(volts[:common]), rows[:common, VOLTAGE])
    _assert_same_loop(run[:, X:THETADOT + 1], run[:, VOLTAGE], offline)
    _assert_the_scenario_runs_its_paths(scenario, offline, settings)
