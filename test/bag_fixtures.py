"""
Bags written in tests with rosbags' own Writer: a simulated run of the paper's linear model.

The run is the paper's A, B sampled at 200 Hz with a zero-order hold and the controller law
``V = K (x - [x_ref, 0, 0, 0])`` applied to each state without delay (what the lockstep mode
does). Receive times are the stamps plus fixed transport delays on a wall-clock epoch.
A push (the plant's ``disturbance`` topic) adds a horizontal force at the rod's centre of
mass for ``push_duration_s``, through the input column ``push_input()`` of the same model.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ipc_control.bag.writer import qos_from_values
from ipc_control.design.gain_check import discretise_zoh
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_K
from ipc_lmi.contract import (
    DIAG_FAULT, DIAG_FAULT_REASON, DIAG_LAST_PUSH_FORCE, DIAG_LAST_PUSH_STAMP, NO_FAULT,
    STATUS_CONTROL_LOOP, status_name)
from ipc_lmi.physical import default_config_dir, load_physical_params
import numpy as np
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RATE_HZ = 200.0
EPOCH_NS = 1_700_000_000_000_000_000
STATE_DELAY_NS = 300_000
COMMAND_DELAY_NS = 800_000
# A push arrives between the state it follows and that state's command (the plant takes it
# with the command and applies it in the next period).
PUSH_DELAY_NS = (STATE_DELAY_NS + COMMAND_DELAY_NS) // 2 + 10_000
JOINTS = ('cart_joint', 'pendulum_joint')
STORAGE = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}

_T = TYPESTORE.types


# What a Jazzy publisher's endpoint reports and ros2 bag stores: depth and history unknown.
INFINITE_NS = 2**63 - 1
JAZZY_QOS = (qos_from_values(3, 0, 1, 2, INFINITE_NS, INFINITE_NS, 1, INFINITE_NS, False),)


def joint_state_cdr(stamp_ns: int, state: Sequence[float], effort: float = 0.0, *,
                    names: Sequence[str] = JOINTS, frame_id: str = '',
                    little_endian: bool = True) -> bytes:
    """Serialise a JointState of the cart and pendulum joints (state order x, xdot, th, thd)."""
    values = {'cart_joint': (state[0], state[1], effort),
              'pendulum_joint': (state[2], state[3], 0.0)}
    rows = [values.get(name, (0.0, 0.0, 0.0)) for name in names]
    msg = _T['sensor_msgs/msg/JointState'](
        header=_T['std_msgs/msg/Header'](
            stamp=_T['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                    nanosec=stamp_ns % 10**9),
            frame_id=frame_id),
        name=list(names), position=np.array([r[0] for r in rows]),
        velocity=np.array([r[1] for r in rows]), effort=np.array([r[2] for r in rows]))
    return bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState',
                                         little_endian=little_endian))


def float64_cdr(value: float) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(_T['std_msgs/msg/Float64'](data=float(value)),
                                         'std_msgs/msg/Float64'))


def gain_cdr(gain: Sequence[float]) -> bytes:
    """Serialise a Float64MultiArray (the gain topic's type)."""
    layout = _T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    msg = _T['std_msgs/msg/Float64MultiArray'](layout=layout, data=np.asarray(gain, float))
    return bytes(TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray'))


def _diagnostic_array_cdr(stamp_ns: int, status: object) -> bytes:
    msg = _T['diagnostic_msgs/msg/DiagnosticArray'](
        header=_T['std_msgs/msg/Header'](
            stamp=_T['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                    nanosec=stamp_ns % 10**9),
            frame_id=''),
        status=[status])
    return bytes(TYPESTORE.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))


def diagnostics_cdr(stamp_ns: int, x_ref: float, level: int = 0, message: str = 'ok', *,
                    name: str = 'controller', fault: str | None = None,
                    extra: dict[str, str] | None = None) -> bytes:
    """Serialise the controller's /diagnostics status with its set-point (and fault)."""
    value = _T['diagnostic_msgs/msg/KeyValue']
    values = [value(key='x_ref', value=repr(x_ref))]
    if fault is not None:
        values += [value(key=DIAG_FAULT, value=fault),
                   value(key=DIAG_FAULT_REASON, value='' if fault == NO_FAULT else
                         f'|theta| beyond theta_limit ({fault})')]
    values += [value(key=k, value=v) for k, v in (extra or {}).items()]
    return _diagnostic_array_cdr(stamp_ns, _T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level, name=name, message=message, hardware_id='sim', values=values))


def plant_push_cdr(stamp_ns: int, push_stamp_ns: int, force: float) -> bytes:
    """Serialise the plant's /diagnostics status reporting the last push it took."""
    value = _T['diagnostic_msgs/msg/KeyValue']
    return _diagnostic_array_cdr(stamp_ns, _T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name='plant: simulation', message='running (lockstep)', hardware_id='sim',
        values=[value(key=DIAG_LAST_PUSH_STAMP, value=str(push_stamp_ns)),
                value(key=DIAG_LAST_PUSH_FORCE, value=repr(force))]))


def push_input() -> np.ndarray:
    """
    Return the state derivative per newton of a horizontal force at the rod's centre of mass.

    Linearised about upright (as ``model.linearise``): the force F_d enters the cart equation
    as F_d and the rod equation as the torque l F_d, so with d = J (M + m) - (m l)^2:
    xddot = (J - m l^2) F_d / d and thetaddot = M l F_d / d.
    """
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    big_m, m, half = params.cart_mass, params.rod_mass, params.rod_half_length
    j = params.rod_inertia_about_pivot
    d = j * (big_m + m) - (m * half) ** 2
    return np.array([[0.0], [(j - m * half ** 2) / d], [0.0], [big_m * half / d]])


def wrench_cdr(force_x: float) -> bytes:
    """Serialise a geometry_msgs/Wrench with only force.x set (the disturbance topic)."""
    zero = _T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    msg = _T['geometry_msgs/msg/Wrench'](
        force=_T['geometry_msgs/msg/Vector3'](x=float(force_x), y=0.0, z=0.0), torque=zero)
    return bytes(TYPESTORE.serialize_cdr(msg, 'geometry_msgs/msg/Wrench'))


@dataclass
class SimulatedRun:
    """A simulated closed-loop run: states, commands and the events that happened."""

    theta0: float = 0.1
    duration_s: float = 6.0
    hold_s: float = 0.5
    gain: Sequence[float] = tuple(PAPER_K)
    # (time after control start in s, new K) and (time, new x_ref)
    gain_changes: list[tuple[float, Sequence[float]]] = field(default_factory=list)
    x_ref_changes: list[tuple[float, float]] = field(default_factory=list)
    # (time after control start in s, force.x in N): a push on the disturbance topic; the
    # topic is in the bag only when there are pushes.
    pushes: list[tuple[float, float]] = field(default_factory=list)
    push_duration_s: float = 0.1
    diagnostics_period_s: float = 0.5
    # (time after control start in s, hold length in s): a reset there puts the robot back to
    # its initial state and holds it (commands ignored) for that long, then control resumes.
    reset: tuple[float, float] | None = None
    # (time after control start in s, re-arm time or None): the controller latches a fault
    # there, commands 0 V ``latch_zero_commands`` times (None: every state, as in lockstep),
    # then nothing until the re-arm; its /diagnostics then carry the fault key.
    latch: tuple[float, float | None] | None = None
    latch_zero_commands: int | None = 5

    def latched(self, t: float) -> bool:
        """Tell whether the controller is latched at ``t`` (s after control start)."""
        if self.latch is None:
            return False
        start, rearm = self.latch
        return start - 0.5 / RATE_HZ < t and (rearm is None or t < rearm - 0.5 / RATE_HZ)

    def silent(self, t: float) -> bool:
        """Tell whether the latched controller sends nothing at ``t``."""
        if not self.latched(t) or self.latch_zero_commands is None or self.latch is None:
            return False
        return round((t - self.latch[0]) * RATE_HZ) >= self.latch_zero_commands

    def push_index(self, t_push: float) -> int:
        """Index of the state a push at ``t_push`` follows (it acts from the next period)."""
        return int(round(self.hold_s * RATE_HZ)) + int(round(t_push * RATE_HZ))

    def simulate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return stamps (ns), states (n x 4), commands (V, nan while holding) and x_ref."""
        ad, bd = discretise_zoh(PAPER_A, PAPER_B, RATE_HZ)
        _, ed = discretise_zoh(PAPER_A, push_input(), RATE_HZ)
        n_hold = int(round(self.hold_s * RATE_HZ))
        n = n_hold + int(round(self.duration_s * RATE_HZ))
        push = np.zeros(n)
        n_push = int(round(self.push_duration_s * RATE_HZ))
        for t_push, force in self.pushes:
            k = self.push_index(t_push)
            push[k:k + n_push] = force
        stamps = (np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)
        states = np.zeros((n, 4))
        voltage = np.full(n, np.nan)
        x_ref = np.zeros(n)
        x = np.array([0.0, 0.0, self.theta0, 0.0])
        gain, ref = np.asarray(self.gain, float), 0.0
        for k in range(n):
            t = (k - n_hold) / RATE_HZ
            for t_change, new_gain in self.gain_changes:
                if abs(t - t_change) < 0.5 / RATE_HZ:
                    gain = np.asarray(new_gain, float)
            for t_change, new_ref in self.x_ref_changes:
                if abs(t - t_change) < 0.5 / RATE_HZ:
                    ref = new_ref
            held = self.reset is not None and (
                self.reset[0] - 0.5 / RATE_HZ < t < self.reset[0] + self.reset[1] - 0.5 / RATE_HZ)
            if held:
                x = np.array([0.0, 0.0, self.theta0, 0.0])
            states[k], x_ref[k] = x, ref
            if k >= n_hold:
                voltage[k] = 0.0 if self.latched(t) else float(
                    gain @ (x - np.array([ref, 0.0, 0.0, 0.0])))
                if not held:
                    x = ad @ x + bd[:, 0] * voltage[k] + ed[:, 0] * push[k]
        return stamps, states, voltage, x_ref

    def write(self, path: Path, storage: str = 'mcap', qos: Sequence[Qos] = (),
              drop_first_commands: int = 0, command_info: bool = False,
              custom_data: dict[str, str] | None = None,
              state_lag_ns: np.ndarray | None = None,
              cut_states: tuple[float, float] | None = None,
              cut_commands: tuple[float, float] | None = None,
              ignored_hold_commands: bool = False, push_receive_delay_ns: int = PUSH_DELAY_NS,
              push_report: bool = False,
              gain_receive_delay_ns: int = COMMAND_DELAY_NS // 2, namespace: str = '',
              other_robot_x_ref: float | None = None) -> Path:
        """
        Write the run as a bag, like the recorder would see it.

        ``drop_first_commands``: commands missing at the start (a late match);
        ``state_lag_ns``: extra receive delay of each joint_states (a recorder falling behind);
        ``cut_states``: (from, to) s after control start: joint_states not in the bag;
        ``cut_commands``: the same for motor_voltage;
        ``ignored_hold_commands``: the controller already commanded during the hold and the
        plant ignored it (a plant holding until enough subscribers listen);
        ``push_receive_delay_ns``: when the recorder gets a push after the state it acts after;
        ``push_report``: the plant's /diagnostics report each push it took (its exact state);
        ``gain_receive_delay_ns``: when the recorder gets a gain message after the state whose
        command first uses it (command_info's gain version counts the changes applied);
        ``namespace``: the robot's (e.g. ``/robot1``): its topics and status names under it;
        ``other_robot_x_ref``: a second robot (``/other``) publishes its controller's status
        with this set-point on the same /diagnostics.
        """
        stamps, states, voltage, x_ref = self.simulate()
        n_hold = int(round(self.hold_s * RATE_HZ))
        with Writer(path, version=9, storage_plugin=STORAGE[storage]) as writer:
            for key, value in (custom_data or {}).items():
                writer.set_custom_data(key, value)

            def add(topic: str, msgtype: str) -> object:
                return writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                             offered_qos_profiles=qos)

            c_js = add(f'{namespace}/joint_states', 'sensor_msgs/msg/JointState')
            c_v = add(f'{namespace}/motor_voltage', 'std_msgs/msg/Float64')
            c_k = add(f'{namespace}/gain', 'std_msgs/msg/Float64MultiArray')
            c_d = add('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
            c_i = add(f'{namespace}/controller/command_info', 'std_msgs/msg/Float64MultiArray')
            status = (status_name(f'{namespace}/controller', STATUS_CONTROL_LOOP) if namespace
                      else 'controller')
            messages = [(EPOCH_NS - 10**9, c_k, gain_cdr(self.gain))]
            if self.pushes:
                c_p = add('/disturbance', 'geometry_msgs/msg/Wrench')
                for t_push, force in self.pushes:
                    stamp = int(stamps[self.push_index(t_push)])
                    messages.append((EPOCH_NS + stamp + push_receive_delay_ns, c_p,
                                     wrench_cdr(force)))
                    if push_report:  # the plant's next status reports it
                        messages.append((EPOCH_NS + stamp + STATE_DELAY_NS + 2 * 10**6, c_d,
                                         plant_push_cdr(stamp, stamp, force)))
            start_ns = int(stamps[n_hold])
            for t, k in self.gain_changes:
                messages.append((EPOCH_NS + start_ns + int(t * 1e9) + gain_receive_delay_ns,
                                 c_k, gain_cdr(k)))
            period = int(self.diagnostics_period_s * RATE_HZ)
            for i, (stamp, state, v) in enumerate(zip(stamps, states, voltage)):
                effort = 0.0 if np.isnan(v) else 1.8862 * v
                recv = EPOCH_NS + int(stamp)
                lag = 0 if state_lag_ns is None else int(state_lag_ns[i])
                t_control = (i - n_hold) / RATE_HZ
                if cut_states is None or not cut_states[0] <= t_control < cut_states[1]:
                    messages.append((recv + STATE_DELAY_NS + lag, c_js,
                                     joint_state_cdr(int(stamp), state, effort)))
                if ignored_hold_commands and np.isnan(v):
                    messages.append((recv + COMMAND_DELAY_NS, c_v,
                                     float64_cdr(float(np.dot(self.gain, state)))))
                cut = cut_commands is not None and cut_commands[0] <= t_control < cut_commands[1]
                cut = cut or self.silent(t_control)
                if not np.isnan(v) and i - n_hold >= drop_first_commands and not cut:
                    messages.append((recv + COMMAND_DELAY_NS, c_v, float64_cdr(v)))
                    if command_info:  # gain_version, voltage, x_ref, state, state stamp
                        version = sum(t_change < t_control + 0.5 / RATE_HZ
                                      for t_change, _ in self.gain_changes)
                        messages.append((recv + COMMAND_DELAY_NS + 1, c_i, gain_cdr(
                            [float(version), v, x_ref[i], *state, stamp / 1e9])))
                if i % period == 0 or (i and x_ref[i] != x_ref[i - 1]):
                    fault = None if self.latch is None else (
                        'limit' if self.latched(t_control) else NO_FAULT)
                    at = recv + (STATE_DELAY_NS + COMMAND_DELAY_NS) // 2
                    messages.append((at, c_d, diagnostics_cdr(
                        int(stamp), float(x_ref[i]), name=status, fault=fault)))
                    if other_robot_x_ref is not None:
                        messages.append((at + 1, c_d, diagnostics_cdr(
                            int(stamp), other_robot_x_ref,
                            name=status_name('/other/controller', STATUS_CONTROL_LOOP))))
            for recv, conn, raw in sorted(messages, key=lambda m: m[0]):
                writer.write(conn, recv, raw)
        return path


def simulated_theta_settling(run: SimulatedRun) -> tuple[np.ndarray, np.ndarray]:
    """Time since control start and theta of the simulated run (for expected answers)."""
    stamps, states, _, _ = run.simulate()
    n_hold = int(round(run.hold_s * RATE_HZ))
    return (stamps[n_hold:] - stamps[n_hold]) / 1e9, states[n_hold:, 2]
