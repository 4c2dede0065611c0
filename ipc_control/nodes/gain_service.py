"""
The ``gain_service`` node: LMI design from ROS parameters, re-solved live on ``ros2 param set``.

At start-up it solves once and publishes ``K`` on ``gain`` (latched). The design itself lives
in :class:`~ipc_control.design.session.DesignSession` (no ROS); this node only maps parameters
to it: the on-set callback proposes the changed design parameters (checked and solved there,
so a set succeeds only if the new design is valid, feasible and its gain passes the
controller's check), the post-set callback commits and publishes. A refused set changes
nothing: parameters, the published gain and the controller stay as they were, and the reason
says what was wrong and what was kept.

The parameter services are rclpy's semantics (``ParameterServices``): ``set_parameters``
(``ros2 param set``, ``ros2 param load``) sets each parameter on its own, one result each;
``set_parameters_atomically`` proposes all of them as one design, all or nothing. See
``docs/controller.md``.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_control.design.model import linearise, PAPER_Q, PAPER_R
from ipc_control.design.persist import expand, load_design, save_design
from ipc_control.design.request import DESIGN_PARAMETERS, ROBUST_FIELDS, ROBUST_PREFIX
from ipc_control.design.session import (
    DesignSession, format_gain, GAIN_FILE_PARAMETER, poles_text, summary)
from ipc_lmi.contract import DIAG_GAIN_READERS, DIAGNOSTICS_TOPIC, GAIN_SERVICE_NODE, GAIN_TOPIC
from ipc_lmi.errors import ConfigError, IpcLmiError
from ipc_lmi.physical import default_config_dir, load_physical_params, PhysicalParams
from ipc_lmi.ros_common import (
    declare_typed, descriptor, DIAGNOSTICS_QOS, key_values, LATCHED_QOS, ParameterServices,
    run_node)
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout

NODE_NAME = GAIN_SERVICE_NODE
PHYSICAL_FILE_NAME = 'physical.yaml'
DEFAULT_X0 = [0.0, 0.0, 0.1, 0.0]  # the tilt the closed-loop checks start from (rad)
MAX_RATE_HZ = 1000.0
# Ranges shown by `ros2 param describe` (and enforced by rclpy before the node's own checks).
MIN_R = 1e-9                # R > 0
MAX_R = 1e9
MAX_DECAY_RATE = 1000.0     # 1/s; far beyond any decay rate the gain check lets through
MAX_V_MAX_BOUND = 1000.0    # V


class GainServiceNode(Node):
    """Own the LMI designer; turn parameter sets into checked, published gains."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False)
        self._declare_parameters()
        self._parameter_services = ParameterServices(self)
        self._rate_hz = self.get_parameter('rate_hz').value
        physical_path = self.get_parameter('physical_params_file').value or str(
            default_config_dir() / PHYSICAL_FILE_NAME)
        params = load_physical_params(physical_path)
        persist = self.get_parameter('persist_file').value
        self._persist = expand(persist) if persist else None
        self._session = self._restore(params) or DesignSession(
            *linearise(params), params, self._rate_hz,
            {name: self.get_parameter(name).value for name in DESIGN_PARAMETERS})
        if self._persist is None:
            self.get_logger().info('persist_file is empty: retunes are not saved, and '
                                   'a restart publishes the design of the parameters')
        self.get_logger().info(
            f'initial design ({self._session.design.request.describe()}; model '
            f'{physical_path}): {summary(self._session.design.result)}')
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
        self.declare_parameter('q', PAPER_Q.diagonal().tolist(), descriptor(
            'diagonal of Q, weights of [x (1/m^2), xdot (s^2/m^2), theta (1/rad^2), '
            'thetadot (s^2/rad^2)]; 4 doubles >= 0, not all zero'))
        declare_typed(self, 'q_full', Parameter.Type.DOUBLE_ARRAY, [], descriptor(
            'full Q as 16 doubles (row-major, symmetric PSD); replaces q when not empty; '
            '[] = unused'))
        self.declare_parameter('r', float(PAPER_R[0, 0]), descriptor(
            'R, weight of the voltage (1/V^2); > 0', float_range=(MIN_R, MAX_R)))
        self.declare_parameter('x0', DEFAULT_X0, descriptor(
            'initial state [x (m), xdot (m/s), theta (rad), thetadot (rad/s)] of the bound '
            'gamma >= x0^T P x0 (and of the input bound); not all zero'))
        self.declare_parameter('decay_rate', 0.0, descriptor(
            'every closed-loop pole has Re < -decay_rate (1/s); >= 0, 0 = no constraint',
            float_range=(0.0, MAX_DECAY_RATE)))
        self.declare_parameter('v_max_bound', 0.0, descriptor(
            'input bound (V): |V| <= v_max_bound for every start inside the ellipsoid '
            'through x0; 0 = no input bound', float_range=(0.0, MAX_V_MAX_BOUND)))
        for name in ROBUST_FIELDS:
            declare_typed(self, ROBUST_PREFIX + name, Parameter.Type.DOUBLE_ARRAY, [], descriptor(
                f'robust design: [low, high] factors on {name} of the physical parameters, '
                '0 < low <= 1 <= high (one LMI per corner of the box); [] = nominal only'))
        self.declare_parameter(GAIN_FILE_PARAMETER, '', descriptor(
            'publish the gain of this gain file (e.g. config/gain_spec.yaml written by `design '
            '--config config/design_spec.yaml`) instead of the LMI design, checked like a '
            "design; '' = the design of q, r, x0, ... (design parameters are refused while a "
            'gain file is in force)'))
        self.declare_parameter('physical_params_file', '', descriptor(
            "physical parameters YAML of the model; empty = the package's config/physical.yaml",
            read_only=True))
        self.declare_parameter('rate_hz', 200.0, descriptor(
            "the controller's loop rate (Hz): designs are checked sampled at this rate",
            read_only=True, float_range=(1.0, MAX_RATE_HZ)))
        self.declare_parameter('persist_file', '', descriptor(
            'YAML file the accepted design is saved to and restored from at start-up (~ and '
            '$VARS expanded), so a retune survives a restart; empty = off', read_only=True))
        self.declare_parameter('diagnostics_period', 1.0, descriptor(
            'period (s, wall clock) of /diagnostics', read_only=True, float_range=(0.05, 60.0)))

    def _restore(self, params: PhysicalParams) -> DesignSession | None:
        """Start from the saved design and take its parameters; None (logged) if none."""
        if self._persist is None:
            return None
        try:
            loaded = load_design(self._persist, DESIGN_PARAMETERS)
            if loaded is None:
                self.get_logger().info(f'no saved design at {self._persist} yet')
                return None
            saved_values, saved = loaded
            values = {name: self.get_parameter(name).value for name in DESIGN_PARAMETERS}
            session = DesignSession(*linearise(params), params, self._rate_hz,
                                    {**values, **saved_values})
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
            save_design(self._persist, self._session.values, self._session.design.result.K)
        except IpcLmiError as err:
            self.get_logger().warning(f'{err}; the design is applied but not saved')

    def _propose(self, parameters: list[Parameter]) -> SetParametersResult:
        proposal = self._session.propose({p.name: p.value for p in parameters})
        if not proposal.accepted:
            self.get_logger().warning(proposal.message)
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
        layout = MultiArrayLayout(dim=[MultiArrayDimension(label='K', size=4, stride=4)])
        self._gain_pub.publish(Float64MultiArray(
            layout=layout, data=[float(k) for k in self._session.published_gain]))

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
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=f'{self.get_name()}: design',
                                  message=f'{result.status}, gamma {result.gamma:.4g}',
                                  hardware_id='ipc_lmi', values=key_values(values))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def main(args: list[str] | None = None) -> int:
    """Run the gain service until SIGINT/SIGTERM; exit 1 if the start-up design is refused."""
    return run_node(NODE_NAME, args, GainServiceNode, consequence='no gain published')
