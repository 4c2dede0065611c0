"""
The ``gain_service`` node: LMI design from ROS parameters, re-solved live on ``ros2 param set``.

At start-up it solves once and publishes ``K`` on ``gain`` (latched). The design itself lives
in :class:`~ipc_control.design.session.DesignSession` (no ROS); this node only maps parameters
to it: the on-set callback proposes the changed design parameters (checked and solved there,
so a set succeeds only if the new design is valid, feasible and its gain passes the
controller's check), the post-set callback commits and publishes. The check is the
controller's own: both nodes declare the gain policy's parameters (``min_decay_rate``,
``max_spectral_radius``) from the same entries (``gain_check.GAIN_POLICY_PARAMETERS``) and
take their values from the same file (``config/gain_policy.yaml``), so a gain this node
publishes is not refused by the controller for a margin. A refused set changes
nothing: parameters, the published gain and the controller stay as they were, and the reason
says what was wrong and what was kept.

The parameter services are rclpy's semantics (``ParameterServices``): ``set_parameters``
(``ros2 param set``, ``ros2 param load``) sets each parameter on its own, one result each;
``set_parameters_atomically`` proposes all of them as one design, all or nothing. See
``docs/controller.md``.
"""
from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_control.design.gain_check import gain_policy_from, GAIN_POLICY_PARAMETERS
from ipc_control.design.lmi_inputs import MAX_WEIGHT, MIN_R
from ipc_control.design.model import linearise, PAPER_Q, PAPER_R
from ipc_control.design.persist import load_design, node_file, save_design
from ipc_control.design.request import DESIGN_PARAMETERS, ROBUST_FIELDS, ROBUST_PREFIX
from ipc_control.design.session import (
    DesignSession, format_gain, GAIN_FILE_PARAMETER, poles_text, summary)
from ipc_control.loop.controller_parameters import MAX_RATE_HZ
from ipc_lmi.bounded_log import RateLimitedLog
from ipc_lmi.contract import (
    DIAG_GAIN_READERS, DIAGNOSTICS_TOPIC, GAIN_SERVICE_NODE, GAIN_TOPIC, STATUS_DESIGN,
    status_name)
from ipc_lmi.errors import ConfigError, IpcLmiError
from ipc_lmi.parameters import (
    DOUBLE, DOUBLE_ARRAY, EXECUTOR_SPEC, parameter_table, ParameterSpec, STRING)
from ipc_lmi.physical import default_config_dir, load_physical_params, PhysicalParams
from ipc_lmi.ros.parameter_services import declare_spec, ParameterServices
from ipc_lmi.ros.runner import run_node
from ipc_lmi.ros.wire import DIAGNOSTICS_QOS, gain_message, key_values, LATCHED_QOS
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, Header

NODE_NAME = GAIN_SERVICE_NODE
PHYSICAL_FILE_NAME = 'physical.yaml'
DEFAULT_X0 = [0.0, 0.0, 0.1, 0.0]  # the tilt the closed-loop checks start from (rad)
# Ranges shown by `ros2 param describe` (and enforced by rclpy before the node's own checks):
# r's is the designer's own plausible range (design/lmi_inputs.py), the rate the controller's.
MAX_DECAY_RATE = 1000.0     # 1/s; far beyond any decay rate the gain check lets through
MAX_V_MAX_BOUND = 1000.0    # V

# Every parameter of the node, declared from here (docs/controller.md's table and
# config/gain_service.yaml are checked against it by test/test_params_files.py).
PARAMETER_TABLE = parameter_table((
    ParameterSpec(
        'q', PAPER_Q.diagonal().tolist(), DOUBLE_ARRAY, '1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2',
        'diagonal of Q, weights of [x (1/m^2), xdot (s^2/m^2), theta (1/rad^2), '
        'thetadot (s^2/rad^2)]; 4 doubles >= 0, not all zero'),
    ParameterSpec(
        'q_full', [], DOUBLE_ARRAY, '',
        'full Q as 16 doubles (row-major, symmetric PSD); replaces q when not empty; '
        '[] = unused'),
    ParameterSpec(
        'r', float(PAPER_R[0, 0]), DOUBLE, '1/V^2',
        'R, weight of the voltage (1/V^2); > 0', bounds=(MIN_R, MAX_WEIGHT)),
    ParameterSpec(
        'x0', DEFAULT_X0, DOUBLE_ARRAY, 'm, m/s, rad, rad/s',
        'initial state [x (m), xdot (m/s), theta (rad), thetadot (rad/s)] of the bound '
        'gamma >= x0^T P x0 (and of the input bound); not all zero'),
    ParameterSpec(
        'decay_rate', 0.0, DOUBLE, '1/s',
        'every closed-loop pole has Re < -decay_rate (1/s); >= 0, 0 = no constraint',
        bounds=(0.0, MAX_DECAY_RATE)),
    ParameterSpec(
        'v_max_bound', 0.0, DOUBLE, 'V',
        'input bound (V): |V| <= v_max_bound for every start inside the ellipsoid '
        'through x0; 0 = no input bound', bounds=(0.0, MAX_V_MAX_BOUND)),
    *(ParameterSpec(
        ROBUST_PREFIX + name, [], DOUBLE_ARRAY, '',
        f'robust design: [low, high] factors on {name} of the physical parameters, '
        '0 < low <= 1 <= high (one LMI per corner of the box); [] = nominal only')
      for name in ROBUST_FIELDS),
    ParameterSpec(
        GAIN_FILE_PARAMETER, '', STRING, '',
        'publish the gain of this gain file (e.g. config/gain_spec.yaml written by `design '
        '--config config/design_spec.yaml`) instead of the LMI design, checked like a '
        "design; '' = the design of q, r, x0, ... (design parameters are refused while a "
        'gain file is in force)'),
    ParameterSpec(
        'physical_params_file', '', STRING, '',
        "physical parameters YAML of the model; empty = the package's config/physical.yaml",
        read_only=True),
    ParameterSpec(
        'rate_hz', 200.0, DOUBLE, 'Hz',
        "the controller's loop rate (Hz): designs are checked sampled at this rate",
        read_only=True, bounds=(1.0, MAX_RATE_HZ)),
    # The controller's gain policy, the very entries it declares (config/gain_policy.yaml):
    # every design and gain file is checked with it.
    *GAIN_POLICY_PARAMETERS,
    # Off by default: a file shared by every node would hand one robot's retune to another.
    ParameterSpec(
        'persist_file', '', STRING, '',
        'YAML file the accepted design is saved to and restored from at start-up (~ and '
        "$VARS expanded), so a retune survives a restart; the node's fully qualified name "
        'is put into the file name (design.yaml -> design.robot1.gain_service.yaml), so two '
        'nodes never share one; empty = off', read_only=True),
    ParameterSpec(
        'diagnostics_period', 1.0, DOUBLE, 's (wall)',
        'period (s, wall clock) of /diagnostics', read_only=True, bounds=(0.05, 60.0)),
    EXECUTOR_SPEC,   # shared with the controller and the plant (ipc_lmi/parameters.py)
))


class GainServiceNode(Node):
    """Own the LMI designer; turn parameter sets into checked, published gains."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        self._declare_parameters()
        self._parameter_services = ParameterServices(self)
        self._log_refusal = RateLimitedLog(self.get_logger().warning)
        self._rate_hz = self.get_parameter('rate_hz').value
        self._policy = gain_policy_from(lambda name: self.get_parameter(name).value)
        physical_path = self.get_parameter('physical_params_file').value or str(
            default_config_dir() / PHYSICAL_FILE_NAME)
        params = load_physical_params(physical_path)
        self._persist = self._persist_file()
        self._session = self._restore(params) or DesignSession(
            *linearise(params), params, self._rate_hz,
            {name: self.get_parameter(name).value for name in DESIGN_PARAMETERS}, self._policy)
        self.get_logger().info(
            f'initial design ({self._session.design.request.describe()}; model '
            f'{physical_path}; {self._policy.describe()} at {self._rate_hz:g} Hz): '
            f'{summary(self._session.design.result)}')
        self._start_on_gain_file()

        self._gain_pub = self.create_publisher(Float64MultiArray, GAIN_TOPIC, LATCHED_QOS)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._publish_gain()
        self.create_timer(self.get_parameter('diagnostics_period').value,
                          self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._propose)
        self.add_post_set_parameters_callback(self._commit)

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> None:
        for spec in PARAMETER_TABLE.values():
            declare_spec(self, spec)

    def _persist_file(self) -> Path | None:
        """Return this node's own persist file (None: off), and say which in the log."""
        setting = self.get_parameter('persist_file').value
        if not setting:
            self.get_logger().info('persistence off (persist_file is empty): retunes are not '
                                   'saved, and a restart publishes the design of the parameters')
            return None
        node = self.get_fully_qualified_name()
        path = node_file(setting, node)
        self.get_logger().info(
            f'persistence on: the accepted design of {node} is saved to {path} and restored '
            f'from it at start-up (persist_file {setting!r}, one file per node)')
        return path

    def _restore(self, params: PhysicalParams) -> DesignSession | None:
        """Start from the saved design and take its parameters; None (logged) if none."""
        if self._persist is None:
            return None
        try:
            loaded = load_design(self._persist, DESIGN_PARAMETERS,
                                 node=self.get_fully_qualified_name())
            if loaded is None:
                self.get_logger().info(f'no saved design at {self._persist} yet')
                return None
            saved_values, saved = loaded
            values = {name: self.get_parameter(name).value for name in DESIGN_PARAMETERS}
            session = DesignSession(*linearise(params), params, self._rate_hz,
                                    {**values, **saved_values}, self._policy)
        except IpcLmiError as err:
            self.get_logger().warning(f'saved design {self._persist} not used: {err}; '
                                      'starting from the parameters')
            return None
        # Before any on-set callback exists: the saved values were solved just now.
        self.set_parameters([
            Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])
            if isinstance(value, list) and not value else Parameter(name, value=value)
            for name, value in saved_values.items()])
        self.get_logger().warning(
            f'restored the design accepted at {saved} from {self._persist} (it replaces the '
            f'start-up parameters): K={format_gain(session.design.result.K)}')
        return session

    def _start_on_gain_file(self) -> None:
        """Start on the gain file of the start-up parameters, if any (a refusal is fatal)."""
        name = self.get_parameter(GAIN_FILE_PARAMETER).value
        if not name:
            return
        proposal = self._session.propose({GAIN_FILE_PARAMETER: name})
        if not proposal.accepted:
            raise ConfigError(proposal.message)
        self._session.commit()
        self.get_logger().info(f'start-up {proposal.message}')

    def _save(self) -> None:
        if self._persist is None or self._session.file_gain is not None:
            return  # a gain file is in force: the saved design stays the last designed one
        try:
            save_design(self._persist, self._session.values, self._session.design.result.K,
                        node=self.get_fully_qualified_name())
        except IpcLmiError as err:
            self.get_logger().warning(f'{err}; the design is applied but not saved')

    def _propose(self, parameters: list[Parameter]) -> SetParametersResult:
        proposal = self._session.propose({p.name: p.value for p in parameters})
        if not proposal.accepted:
            # The whole reason goes back to the caller; the log gets one bounded line.
            self._log_refusal(','.join(sorted(p.name for p in parameters)), proposal.message)
            return SetParametersResult(successful=False, reason=proposal.message)
        if proposal.solved:
            self.get_logger().info(proposal.message)
        return SetParametersResult(successful=True)

    def _commit(self, parameters: list[Parameter]) -> None:
        if self._session.commit() is not None:
            self._publish_gain()
            self._save()

    # ---------------------------------------------------------------- output
    def _publish_gain(self) -> None:
        self._gain_pub.publish(gain_message(self._session.published_gain))

    def _publish_diagnostics(self) -> None:
        design = self._session.design
        result = design.result
        values = {
            'K': [float(k) for k in self._session.published_gain],
            'source': self._session.source,
            'design_K': [float(k) for k in result.K],
            'gamma': result.gamma,
            'poles': poles_text(result),
            'sampled_spectral_radius': result.sampled_spectral_radius,
            'status': result.status,
            'solver': result.solver,
            'solve_time_ms': result.solve_time_s * 1e3,
            'request': design.request.describe(),
            'polytope_vertices': len(result.options.vertices),
            'rate_hz': self._rate_hz,
            'designs_accepted': self._session.accepted,
            'designs_rejected': self._session.rejected,
            'last_rejection': self._session.last_rejection,
            # The latched topic keeps only the newest gain: a reader matched late misses
            # the earlier ones, so a script waits for this count before its run starts.
            DIAG_GAIN_READERS: self._gain_pub.get_subscription_count(),
        }
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=status_name(
                                      self.get_fully_qualified_name(), STATUS_DESIGN),
                                  message=f'{result.status}, gamma {result.gamma:.4g}',
                                  hardware_id='ipc_lmi', values=key_values(values))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def main(args: list[str] | None = None) -> int:
    """Run the gain service until SIGINT/SIGTERM; exit 1 if the start-up design is refused."""
    return run_node(NODE_NAME, args, GainServiceNode, consequence='no gain published')
