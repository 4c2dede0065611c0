"""
The ``gain_service`` node: LMI design from ROS parameters, re-solved live on ``ros2 param set``.

At start-up it solves once and publishes ``K`` on ``gain`` (latched). A set of any design
parameter is validated and re-solved inside the on-set callback, so the set succeeds only if
the new design is valid, feasible and passes the controller's gain check; the post-set callback
then publishes the new gain. A rejected set changes nothing: parameters, the published gain and
the controller stay as they were, and the reason says what was wrong and what was kept.
Several parameters in one SetParameters call are applied all-or-nothing
(``AtomicParameterService``). The DPP problem is re-used while only ``q``, ``q_full``, ``r``,
``x0`` change and rebuilt when an option (``decay_rate``, ``v_max_bound``, ``robust_*``)
changes. See ``docs/controller.md``.
"""
from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ipc_control.design.gain_check import check_gain
from ipc_control.design.lmi import DesignResult, LmiDesigner
from ipc_control.design.model import linearise, PAPER_Q, PAPER_R
from ipc_control.design.request import (
    DESIGN_PARAMETERS, DesignRequest, ROBUST_FIELDS, ROBUST_PREFIX)
from ipc_lmi.contract import DIAGNOSTICS_TOPIC, GAIN_SERVICE_NODE, GAIN_TOPIC
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.physical import default_config_dir, load_physical_params, PhysicalParams
from ipc_lmi.ros_common import (
    AtomicParameterService, descriptor, DIAGNOSTICS_QOS, format_value, key_values, LATCHED_QOS,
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


@dataclass(frozen=True)
class Design:
    """An accepted design: its inputs, the DPP designer that solved it, and the result."""

    request: DesignRequest
    designer: LmiDesigner
    result: DesignResult


class GainServiceNode(Node):
    """Own the LMI designer; turn parameter sets into checked, published gains."""

    def __init__(self) -> None:
        # Several parameters in one SetParameters call form one design: all or nothing.
        super().__init__(NODE_NAME, start_parameter_services=False)
        self._parameter_service = AtomicParameterService(self)
        self._declare_parameters()
        self._rate_hz = self.get_parameter('rate_hz').value
        physical_path = self.get_parameter('physical_params_file').value or str(
            default_config_dir() / PHYSICAL_FILE_NAME)
        self._params: PhysicalParams = load_physical_params(physical_path)
        self._a, self._b = linearise(self._params)
        self._accepted = 0
        self._rejected = 0
        self._last_rejection = ''
        self._pending: Design | None = None
        request = DesignRequest.from_parameters(self._design_values({}))
        self._design = self._solve(request, None)
        self.get_logger().info(
            f'initial design ({request.describe()}; model {physical_path}): '
            f'{self._summary(self._design.result)}')

        self._gain_pub = self.create_publisher(Float64MultiArray, GAIN_TOPIC, LATCHED_QOS)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._publish_gain()
        self.create_timer(self.get_parameter('diagnostics_period').value,
                          self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._validate_and_solve)
        self.add_post_set_parameters_callback(self._commit)

    # ---------------------------------------------------------------- parameters
    def _declare_parameters(self) -> None:
        self.declare_parameter('q', PAPER_Q.diagonal().tolist(), descriptor(
            'diagonal of Q, weights of [x (1/m^2), xdot (s^2/m^2), theta (1/rad^2), '
            'thetadot (s^2/rad^2)]; 4 doubles >= 0, not all zero'))
        self.declare_parameter('q_full', [], descriptor(
            'full Q as 16 doubles (row-major, symmetric PSD); replaces q when not empty; '
            '[] = unused', dynamic_typing=True))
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
            self.declare_parameter(ROBUST_PREFIX + name, [], descriptor(
                f'robust design: [low, high] factors on {name} of the physical parameters, '
                '0 < low <= 1 <= high (one LMI per corner of the box); [] = nominal only',
                dynamic_typing=True))
        self.declare_parameter('physical_params_file', '', descriptor(
            "physical parameters YAML of the model; empty = the package's config/physical.yaml",
            read_only=True))
        self.declare_parameter('rate_hz', 200.0, descriptor(
            "the controller's loop rate (Hz): designs are checked sampled at this rate",
            read_only=True, float_range=(1.0, MAX_RATE_HZ)))
        self.declare_parameter('diagnostics_period', 1.0, descriptor(
            'period (s, wall clock) of /diagnostics', read_only=True, float_range=(0.05, 60.0)))

    def _design_values(self, overrides: dict[str, object]) -> dict[str, object]:
        values = {name: self.get_parameter(name).value for name in DESIGN_PARAMETERS}
        values.update(overrides)
        return values

    def _solve(self, request: DesignRequest, current: Design | None) -> Design:
        """Solve ``request``, re-using the current DPP problem when the options are equal."""
        if current is not None and current.request.options_key() == request.options_key():
            designer = current.designer
        else:
            designer = LmiDesigner(self._a, self._b, request.options(self._params),
                                   self._rate_hz)
        result = designer.solve(request.q_matrix, request.r, request.x0)
        # The controller applies a gain only if this check passes: never publish one it refuses.
        check_gain(result.K, self._a, self._b, self._rate_hz)
        return Design(request, designer, result)

    def _validate_and_solve(self, parameters: list[Parameter]) -> SetParametersResult:
        self._pending = None
        deleted = [p.name for p in parameters if p.type_ == Parameter.Type.NOT_SET]
        if deleted:
            # rclpy would undeclare a dynamically typed parameter set to NOT_SET, and every
            # later design reads all parameters: refuse it like any other bad value.
            kept = ', '.join(f'{name}={_plain(self.get_parameter(name).value)}'
                             for name in deleted)
            return self._refuse(f'refused deleting {", ".join(deleted)}: parameters of the gain '
                                f'service cannot be deleted; kept {kept}')
        changes = {p.name: p.value for p in parameters if p.name in DESIGN_PARAMETERS}
        if not changes:
            return SetParametersResult(successful=True)
        asked = ', '.join(f'{name}={_plain(value)}' for name, value in changes.items())
        kept = self._design.request
        try:
            request = DesignRequest.from_parameters(self._design_values(changes))
            design = self._solve(request, self._design)
        except IpcLmiError as err:
            kept_values = ', '.join(f'{name}={_plain(self.get_parameter(name).value)}'
                                    for name in changes)
            return self._refuse(f'refused {asked}: {err}; kept {kept_values} and the published '
                                f'gain K={_fmt(self._design.result.K)}')
        rebuilt = design.designer is not self._design.designer
        self._pending = design
        self.get_logger().info(
            f'accepted {asked} ({"new problem for changed options" if rebuilt else "re-solved"}'
            f'; was {kept.describe()}): {self._summary(design.result)}')
        return SetParametersResult(successful=True)

    def _refuse(self, reason: str) -> SetParametersResult:
        """Count, log and return a refusal; nothing else changes."""
        self._rejected += 1
        self._last_rejection = reason
        self.get_logger().warning(reason)
        return SetParametersResult(successful=False, reason=reason)

    def _commit(self, parameters: list[Parameter]) -> None:
        if self._pending is None:
            return
        self._design, self._pending = self._pending, None
        self._accepted += 1
        self._publish_gain()

    # ---------------------------------------------------------------- output
    def _publish_gain(self) -> None:
        layout = MultiArrayLayout(dim=[MultiArrayDimension(label='K', size=4, stride=4)])
        self._gain_pub.publish(Float64MultiArray(
            layout=layout, data=[float(k) for k in self._design.result.K]))

    @staticmethod
    def _summary(result: DesignResult) -> str:
        poles = ', '.join(_complex(p) for p in result.eigenvalues)
        return (f'K={_fmt(result.K)}, gamma={result.gamma:.6g}, poles [{poles}], '
                f'solve {result.solve_time_s * 1e3:.1f} ms')

    def _publish_diagnostics(self) -> None:
        result = self._design.result
        options = self._design.request
        values = {
            'K': [float(k) for k in result.K],
            'gamma': result.gamma,
            'poles': '[' + ', '.join(_complex(p) for p in result.eigenvalues) + ']',
            'sampled_spectral_radius': result.sampled_spectral_radius,
            'status': result.status,
            'solver': result.solver,
            'solve_time_ms': result.solve_time_s * 1e3,
            'request': options.describe(),
            'polytope_vertices': len(result.options.vertices),
            'rate_hz': self._rate_hz,
            'designs_accepted': self._accepted,
            'designs_rejected': self._rejected,
            'last_rejection': self._last_rejection,
        }
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=f'{self.get_name()}: design',
                                  message=f'{result.status}, gamma {result.gamma:.4g}',
                                  hardware_id='ipc_lmi', values=key_values(values))
        self._diag_pub.publish(DiagnosticArray(
            header=Header(stamp=self.get_clock().now().to_msg()), status=[status]))


def _fmt(gain: object) -> str:
    return '[' + ', '.join(f'{float(k):.4f}' for k in gain) + ']'


def _plain(value: object) -> str:
    """Format a parameter value the way a user typed it (arrays as lists)."""
    if hasattr(value, 'tolist'):
        value = value.tolist()
    return format_value(value)


def _complex(value: complex) -> str:
    if abs(value.imag) < 1e-12:
        return f'{value.real:.4g}'
    return f'{value.real:.4g}{value.imag:+.4g}j'


def main(args: list[str] | None = None) -> int:
    """Run the gain service until SIGINT/SIGTERM; exit 1 if the start-up design is refused."""
    return run_node(NODE_NAME, args, GainServiceNode, consequence='no gain published')
