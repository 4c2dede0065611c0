"""
The controller's parameters, declared once: name, type, unit, range, default, description.

Pure (no ROS): the node declares each entry (``ipc_lmi.parameters.ParameterSpec`` gives the
descriptor), docs/controller.md's table and the shipped config/controller.yaml are checked
against it (test/test_params_files.py). The gain policy's entries are the ones the gain service
declares too (``design.gain_check.GAIN_POLICY_PARAMETERS``).
"""
from __future__ import annotations

import math

from ipc_control.design.gain_check import GAIN_POLICY_PARAMETERS
from ipc_lmi.contract import COMMAND_INFO_FIELDS, GAIN_SERVICE_NODE, PLANT_NODE
from ipc_lmi.parameters import (
    BOOL, DOUBLE, EXECUTOR_SPEC, INTEGER, parameter_table, ParameterSpec, STRING)

MAX_RATE_HZ = 1000.0
MAX_V_MAX = 24.0
# Lower bounds of the safety limits: 0 is refused (a zero watchdog period busy-loops, a zero
# limit faults at once), so the descriptors and SafetyLimits (> 0) agree.
MIN_THETA_LIMIT = 1e-3      # rad
MAX_X_LIMIT = 100.0         # m
MIN_X_LIMIT = 1e-3          # m
MIN_STALE_TIMEOUT = 1e-3    # s
MAX_STALE_TIMEOUT = 10.0    # s
MIN_WATCHDOG_TIMEOUT = 0.01  # s (wall)
MAX_WATCHDOG_TIMEOUT = 60.0  # s (wall)
# Like ros2_control's controller_manager: a real-time loop thread if the system allows it.
DEFAULT_REALTIME_PRIORITY = 50
MAX_REALTIME_PRIORITY = 99

# Every parameter of the node, declared from here (docs/controller.md's table and
# config/controller.yaml are checked against it by test/test_params_files.py).
PARAMETER_TABLE = parameter_table((
    ParameterSpec(
        'gain_file', '', STRING, '',
        'path of the gain YAML (K: [k1, k2, k3, k4]) loaded at start-up; empty = the '
        "package's config/gain.yaml", read_only=True),
    ParameterSpec(
        'physical_params_file', '', STRING, '',
        'physical parameters YAML of the model every incoming gain is checked against; '
        "empty = the package's config/physical.yaml", read_only=True),
    ParameterSpec(
        'rate_hz', 200.0, DOUBLE, 'Hz',
        'control loop rate (Hz); also the rate of the sampled stability check of gains',
        read_only=True, bounds=(1.0, MAX_RATE_HZ)),
    ParameterSpec(
        'v_max', 10.0, DOUBLE, 'V',
        'saturation of the commanded voltage (V): |V| <= v_max', read_only=True,
        bounds=(0.0, MAX_V_MAX)),
    ParameterSpec(
        'lockstep', False, BOOL, '',
        "answer each joint_states with one motor_voltage (the plant's deterministic "
        'mode) instead of running a timer', read_only=True),
    ParameterSpec(
        'theta_limit', 0.5, DOUBLE, 'rad',
        'pendulum angle (rad) beyond which the loop commands 0 V and latches a fault',
        read_only=True, bounds=(MIN_THETA_LIMIT, math.pi)),
    ParameterSpec(
        'x_limit', 1.0, DOUBLE, 'm',
        'cart travel (m, |x|) beyond which the loop commands 0 V and latches a fault',
        read_only=True, bounds=(MIN_X_LIMIT, MAX_X_LIMIT)),
    # No range on x_ref: rclpy's range is inclusive, the limit is strict, and the reachable
    # range depends on the gain in force; the one check is ControllerCore.x_ref_refusal.
    ParameterSpec(
        'x_ref', 0.0, DOUBLE, 'm',
        'cart set-point (m), changeable at run time; |x_ref| < x_limit (strict), and the '
        'step to it must keep the predicted cart within 90 % of x_limit and the rod within '
        '90 % of theta_limit (docs/controller.md)'),
    # Safety: docs/controller.md and docs/reliability.md promise the first 0 V within 20 ms
    # of the last valid state with this default, and the shipped file keeps it.
    ParameterSpec(
        'stale_timeout', 0.010, DOUBLE, 's',
        'state age (s) beyond which 0 V is commanded (two periods at 200 Hz; checked every '
        'stale_timeout / 3 as well as each cycle, so the first 0 V comes within 20 ms of '
        'the last valid state)',
        read_only=True, bounds=(MIN_STALE_TIMEOUT, MAX_STALE_TIMEOUT)),
    ParameterSpec(
        'stale_latch_timeout', 0.1, DOUBLE, 's',
        'with use_sim_time: latched fault when the plant time advanced this much (s) without '
        'a valid state; taken as stale_timeout when smaller',
        read_only=True, bounds=(MIN_STALE_TIMEOUT, MAX_STALE_TIMEOUT)),
    # The gain policy: the very entries the gain service declares (config/gain_policy.yaml).
    *GAIN_POLICY_PARAMETERS,
    ParameterSpec(
        'gain_source_node', GAIN_SERVICE_NODE, STRING, '',
        'name of the node (in this namespace) whose gains are applied (by the writer GID '
        'each message carries); a gain from any other writer, or while any other node '
        'publishes on gain, is refused', read_only=True),
    ParameterSpec(
        'state_source_node', PLANT_NODE, STRING, '',
        'name of the node (in this namespace) whose joint_states are used (by the writer '
        "GID each message carries); any other publisher's states are dropped and it is "
        'named in diagnostics', read_only=True),
    ParameterSpec(
        'watchdog_timeout', 1.0, DOUBLE, 's (wall)',
        'wall-clock seconds without joint_states after which a fault is latched in every '
        'mode (catches a dead plant when sim time or lockstep stop with it)',
        read_only=True, bounds=(MIN_WATCHDOG_TIMEOUT, MAX_WATCHDOG_TIMEOUT)),
    ParameterSpec(
        'diagnostics_period', 1.0, DOUBLE, 's (wall)',
        'period (s, wall clock) of /diagnostics', read_only=True, bounds=(0.05, 60.0)),
    ParameterSpec(
        'stats_window', 2000, INTEGER, 'cycles',
        'number of cycles the loop timing statistics cover', read_only=True,
        bounds=(10, 1000000)),
    ParameterSpec(
        'realtime_priority', DEFAULT_REALTIME_PRIORITY, INTEGER, '',
        'SCHED_FIFO priority of the control loop thread only (loop_thread mode; executor '
        'and DDS threads keep normal scheduling), 0 = normal scheduling; needs root or '
        'CAP_SYS_NICE, otherwise the loop runs normally with a warning',
        read_only=True, bounds=(0, MAX_REALTIME_PRIORITY)),
    ParameterSpec(
        'publish_command_info', False, BOOL, '',
        'also publish ~/command_info (Float64MultiArray: ' + ', '.join(COMMAND_INFO_FIELDS)
        + ') with every command, for benchmarks and tests', read_only=True),
    # Shared with the plant and the gain service (ipc_lmi/parameters.py).
    EXECUTOR_SPEC,
))
