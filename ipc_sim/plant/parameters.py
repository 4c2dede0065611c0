"""
The plant's parameters, declared once: name, type, unit, range, default, description.

Pure (no ROS): the node declares each entry (``ipc_lmi.ros.parameter_services.declare_spec``),
docs/plant.md's table and the shipped config/plant.yaml are checked against it
(test/test_params_files.py).
"""
from __future__ import annotations

from ipc_lmi.parameters import (
    BOOL, DOUBLE, DOUBLE_ARRAY, EXECUTOR_SPEC, INTEGER, parameter_table, ParameterSpec, STRING)
from ipc_sim.robot import MAX_PHYSICS_RATE_HZ, MIN_PHYSICS_RATE_HZ
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT

MAX_REAL_TIME_FACTOR = 1000.0
MAX_HOLD_SUBSCRIBERS = 100
PAUSE_REPORT_PERIOD = 0.05  # wall s between /diagnostics reports while paused (pause_at)
# Parameters handed to PlantCore (PlantSettings fields); the rest belong to the loop and node.
CORE_PARAMETERS = ('publish_rate_hz', 'supply_voltage', 'command_timeout',
                   'disturbance_duration', 'initial_state', 'wait_for_command')

# Every parameter of the node, declared from here (docs/plant.md's table and config/plant.yaml
# are checked against it by test/test_params_files.py).
PARAMETER_TABLE = parameter_table((
    ParameterSpec(
        'initial_state', [0.0, 0.0, 0.0, 0.0], DOUBLE_ARRAY, 'm, m/s, rad, rad/s',
        '[x, xdot, theta, thetadot] (m, m/s, rad, rad/s) at start and after reset; '
        'theta > 0 tilts the top toward +x. Live: used at the next reset (at once while '
        'holding).'),
    ParameterSpec(
        'real_time_factor', 1.0, DOUBLE, '',
        'sim seconds per wall second: 1.0 = wall clock, larger = faster, '
        f'0 or negative = as fast as possible; from -{MAX_REAL_TIME_FACTOR:g} to '
        f'{MAX_REAL_TIME_FACTOR:g}. Ignored in lockstep. Start-up only: a controller on '
        'the wall clock cannot follow a plant sped up under it (a live 1000 toppled it).',
        read_only=True, bounds=(-MAX_REAL_TIME_FACTOR, MAX_REAL_TIME_FACTOR)),
    ParameterSpec(
        'wait_for_command', True, BOOL, '',
        'hold the robot at initial_state (still publishing, sim time running) until '
        'the first motor_voltage, and again after reset. Live: false ends a hold.'),
    ParameterSpec(
        'hold_until_subscribers', 0, INTEGER, '',
        'with wait_for_command: keep holding, ignoring '
        'commands, until joint_states has at least this many subscribers (e.g. controller + '
        'recorder), so a recording misses nothing of the run. 0 = no such wait.',
        read_only=True, bounds=(0, MAX_HOLD_SUBSCRIBERS)),
    ParameterSpec(
        'lockstep', False, BOOL, '',
        'deterministic mode: after each published state wait for a motor_voltage '
        'received after it before advancing one publish period. Live.'),
    ParameterSpec(
        'pause_at', -1.0, DOUBLE, 'plant s',
        'lockstep only: plant time (s) at which the plant stops, before publishing the '
        'state of that time, until pause_at is set later than it (or negative); meanwhile it '
        'takes parameters, pushes and resets and reports the pause on /diagnostics every '
        f'{PAUSE_REPORT_PERIOD:g} s. Lets a script act at an exact plant time (the demo). '
        'Negative = never. Live.', bounds=(-1.0, 1.0e9)),
    ParameterSpec(
        'lockstep_timeout', 1.0, DOUBLE, 'wall s',
        'wall seconds lockstep waits for a command; then it keeps the last '
        'command, counts a miss and advances. Live.', bounds=(0.001, 60.0)),
    ParameterSpec(
        'publish_rate_hz', 200.0, DOUBLE, 'Hz',
        'joint_states and /clock per sim second (Hz); must divide physics_rate_hz '
        'into a whole number of steps. Start-up only: the controller judges states on this '
        'grid, and a live 1 Hz latched its watchdog.', read_only=True, bounds=(1.0, 10000.0)),
    ParameterSpec(
        'physics_rate_hz', 1000.0, DOUBLE, 'Hz',
        'physics steps per sim second (Hz).', read_only=True,
        bounds=(MIN_PHYSICS_RATE_HZ, MAX_PHYSICS_RATE_HZ)),
    ParameterSpec(
        'supply_voltage', 12.0, DOUBLE, 'V',
        'supply limit (V): commands beyond +-supply_voltage are clipped and '
        'counted. Start-up only: a safety limit no other node may raise.', read_only=True,
        bounds=(0.1, 100.0)),
    # Safety: the plant's own 0 V after a silent controller (docs/plant.md, reliability.md).
    ParameterSpec(
        'command_timeout', 0.05, DOUBLE, 'sim s',
        'sim seconds without a good motor_voltage after which 0 V is applied '
        '(counted) until commands return. Start-up only: a safety limit no other node may '
        'weaken.', read_only=True, bounds=(0.001, 10.0)),
    ParameterSpec(
        'disturbance_duration', 0.1, DOUBLE, 'sim s',
        'sim seconds a disturbance force (topic disturbance, force.x N at the '
        "rod's centre of mass) acts. Live.", bounds=(0.001, 10.0)),
    ParameterSpec(
        'travel_limit', DEFAULT_TRAVEL_LIMIT, DOUBLE, 'm',
        'cart stops at +-travel_limit (m); reaching one is reported on '
        '/diagnostics.', read_only=True, bounds=(0.1, 100.0)),
    ParameterSpec(
        'physical_params_file', '', STRING, '',
        'YAML file of the physical parameters (masses, rod '
        'half-length, motor alpha/beta, gravity); empty = share/ipc_lmi/config/'
        'physical.yaml. The URDF is built from it.', read_only=True),
    ParameterSpec(
        'publish_clock', True, BOOL, '',
        'publish the sim time on /clock (for nodes with use_sim_time:=true). One '
        'plant per ROS domain should: set false on the others (e.g. a second robot in its own '
        'namespace), so /clock has one publisher.', read_only=True),
    ParameterSpec(
        'gui', False, BOOL, '', 'open the pybullet GUI (needs a display).', read_only=True),
    EXECUTOR_SPEC,
))
