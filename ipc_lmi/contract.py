"""
The wire contract of ipc_lmi: every name and layout that crosses a process boundary.

Topic and service names, joint names, the state layout, the ``command_info`` fields, the
diagnostics keys and the QoS of each stream live here and only here. It imports no ROS, so
the bag reader and the analysis use it as well as the nodes (``ipc_lmi.ros.wire`` turns the
QoS descriptions into rclpy profiles). ``test/test_contract.py`` fails when one of these names
is written as a literal anywhere else in the package.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

# -- state layout: x = [x, xdot, theta, thetadot] (m, m/s, rad, rad/s) everywhere -------------
STATE_NAMES = ('x', 'xdot', 'theta', 'thetadot')
N_STATES = len(STATE_NAMES)
X_INDEX, XDOT_INDEX, THETA_INDEX, THETADOT_INDEX = range(N_STATES)
# A gain K has one entry per state (u = K x).
GAIN_SIZE = N_STATES

# -- joints of sensor_msgs/JointState on joint_states ------------------------------------------
CART_JOINT = 'cart_joint'            # position m, velocity m/s, effort = cart force N
PENDULUM_JOINT = 'pendulum_joint'    # position rad (0 upright), velocity rad/s, effort 0
JOINT_NAMES = (CART_JOINT, PENDULUM_JOINT)

# -- node names (the defaults; a user may remap them) ------------------------------------------
PLANT_NODE = 'plant'
CONTROLLER_NODE = 'controller'
GAIN_SERVICE_NODE = 'gain_service'
RECORD_NODE = 'record'
FOXGLOVE_NODE = 'foxglove'

# -- topics: relative names so namespaces and remapping work; two are global by convention -----
JOINT_STATES_TOPIC = 'joint_states'
MOTOR_VOLTAGE_TOPIC = 'motor_voltage'
GAIN_TOPIC = 'gain'
DISTURBANCE_TOPIC = 'disturbance'
COMMAND_INFO_TOPIC = '~/command_info'    # private to the controller
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
# What a viewer needs (the plant publishes both; the recorder keeps both by default): the URDF
# (std_msgs/String, latched) and the robot drawn as markers in MARKER_FRAME (the URDF's root
# link) MARKER_RATE_HZ times per plant second, stamped with plant time.
ROBOT_DESCRIPTION_TOPIC = 'robot_description'
MARKERS_TOPIC = 'robot_markers'
MARKER_FRAME = 'rail'
MARKER_RATE_HZ = 30.0

# -- services (std_srvs/srv/Trigger) -----------------------------------------------------------
# Private to their node (/controller/rearm, /plant/reset), so two robots never share one.
REARM_SERVICE = '~/rearm'   # on the controller: clear a latched safety fault
RESET_SERVICE = '~/reset'   # on the plant: back to initial_state
TRIGGER_TYPE = 'std_srvs/srv/Trigger'
SERVICE_TYPES = {REARM_SERVICE: TRIGGER_TYPE, RESET_SERVICE: TRIGGER_TYPE}

# -- message types of the topics ('package/msg/Type', as rosbag2 stores them) -------------------
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
FLOAT64_TYPE = 'std_msgs/msg/Float64'
FLOAT64_ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
WRENCH_TYPE = 'geometry_msgs/msg/Wrench'
STRING_TYPE = 'std_msgs/msg/String'
MARKER_ARRAY_TYPE = 'visualization_msgs/msg/MarkerArray'
# Topic -> its message type: the one pairing of the two. Every create_publisher and
# create_subscription of the nodes, tools and benchmarks uses the class of its topic's entry
# (test/test_contract.py reads each call), the recorder subscribes by it and the bag reader
# requires it; ipc_lmi.ros.wire.message_class turns a name into the class.
TOPIC_TYPES = {
    JOINT_STATES_TOPIC: JOINT_STATE_TYPE,
    MOTOR_VOLTAGE_TOPIC: FLOAT64_TYPE,
    GAIN_TOPIC: FLOAT64_ARRAY_TYPE,
    DISTURBANCE_TOPIC: WRENCH_TYPE,
    COMMAND_INFO_TOPIC: FLOAT64_ARRAY_TYPE,
    DIAGNOSTICS_TOPIC: DIAGNOSTICS_TYPE,
    CLOCK_TOPIC: CLOCK_TYPE,
    ROBOT_DESCRIPTION_TOPIC: STRING_TYPE,
    MARKERS_TOPIC: MARKER_ARRAY_TYPE,
}

# -- how a node's callbacks are run (the start-up parameter ``executor`` of the controller, the
# plant and the gain service; docs/controller.md, "Executors") ---------------------------------
EXECUTOR_EVENTS = 'events'                    # rclpy.experimental.EventsExecutor
EXECUTOR_SINGLE_THREADED = 'single_threaded'  # rclpy.executors.SingleThreadedExecutor
EXECUTORS = (EXECUTOR_EVENTS, EXECUTOR_SINGLE_THREADED)
DEFAULT_EXECUTOR = EXECUTOR_EVENTS

# -- the gain message on gain (Float64MultiArray): K as a 1 x GAIN_SIZE row --------------------
# Its layout, as (label, size, stride) per dimension of MultiArrayLayout.dim (data_offset 0):
# one dimension 'K' of GAIN_SIZE entries. The gain service writes it; the controller accepts
# it or an empty layout (data alone, e.g. from `ros2 topic pub`) and refuses anything else.
GAIN_LABEL = 'K'
GAIN_LAYOUT: tuple[tuple[str, int, int], ...] = ((GAIN_LABEL, GAIN_SIZE, GAIN_SIZE),)
GAIN_DATA_OFFSET = 0


def gain_layout_problem(dims: Sequence[tuple[str, int, int]], data_offset: int) -> str | None:
    """
    Return why a gain message's layout breaks the contract; None if it is GAIN_LAYOUT or empty.

    ``dims`` are the message's (label, size, stride) per dimension.
    """
    layout = [tuple(dim) for dim in dims]
    if layout in ([], list(GAIN_LAYOUT)) and data_offset == GAIN_DATA_OFFSET:
        return None
    return (f'layout must be empty or one dimension {GAIN_LABEL} of size {GAIN_SIZE}, got '
            f'{layout} (data_offset {data_offset})')


# -- the controller's ~/command_info (Float64MultiArray, one per command) -----------------------
COMMAND_INFO_FIELDS = ('gain_version', 'voltage', 'x_ref', *STATE_NAMES, 'state_stamp')
COMMAND_INFO_INDEX = {name: index for index, name in enumerate(COMMAND_INFO_FIELDS)}
COMMAND_INFO_X_REF = COMMAND_INFO_INDEX['x_ref']
COMMAND_INFO_GAIN_VERSION = COMMAND_INFO_INDEX['gain_version']
COMMAND_INFO_VOLTAGE = COMMAND_INFO_INDEX['voltage']
COMMAND_INFO_STAMP = COMMAND_INFO_INDEX['state_stamp']   # plant stamp (s) of the state answered

# -- diagnostics keys that other processes read --------------------------------------------------
# diagnostic_msgs/DiagnosticStatus levels, as the pure reports give them (the nodes convert).
DIAG_OK = 0
DIAG_WARN = 1
DIAG_ERROR = 2
DIAG_X_REF = 'x_ref'    # the controller's cart set-point (m), read by the bag reader
DIAG_MODE = 'mode'      # plant and controller: the loop mode, e.g. LOCKSTEP_MODE
LOCKSTEP_MODE = 'lockstep'
LOOP_THREAD_MODE = 'loop_thread'   # the controller's timed loops: its own thread, or ...
ROS_TIMER_MODE = 'ros_timer'       # ... a ROS timer on /clock (use_sim_time)
DIAG_GAIN_VERSION = 'gain_version'  # the controller: version of the gain in use (0 = file)
DIAG_PAUSED = 'paused'              # the plant: 'True' while stopped at pause_at
DIAG_SIM_TIME = 'sim_time_s'        # the plant: plant time of its current state (s)
DIAG_DISTURBANCES = 'disturbances'  # the plant: pushes taken since start
# The plant: the last push taken, exactly: the stamp (ns) of the state it acts after, and its
# force (N). The analysis places pushes by it (a recorder can receive the push message late).
DIAG_LAST_PUSH_STAMP = 'last_push_after_stamp_ns'
DIAG_LAST_PUSH_FORCE = 'last_push_force_n'
# Matched readers of a node's recorded streams (the publisher's own count): a script waits for
# them before plant time starts, so nothing of the start is lost.
DIAG_STATE_READERS = 'joint_states_readers'      # the plant
DIAG_COMMAND_READERS = 'motor_voltage_readers'   # the controller
DIAG_INFO_READERS = 'command_info_readers'       # the controller (0 without command_info)
DIAG_GAIN_READERS = 'gain_readers'               # the gain service
# The controller: the latched safety fault ('none' while armed), its reason, and the cycles its
# timer missed since start; the analysis tells a latched loop's silence from a recording gap.
DIAG_FAULT = 'fault'
DIAG_FAULT_REASON = 'fault_reason'
NO_FAULT = 'none'
DIAG_MISSED_CYCLES = 'missed_cycles'
# The controller: joint_states messages it dropped, one counter per cause (docs/controller.md,
# Safety), each under DIAG_STATES_DROPPED[cause]; and gains it refused, by cause.
STATE_DROP_CAUSES = (
    'malformed', 'duplicate_joint', 'non_finite', 'implausible', 'out_of_order', 'off_grid',
    'far_ahead', 'unconfirmed', 'other_publisher', 'foreign_publisher', 'unidentified_publisher')
DIAG_STATES_DROPPED = {cause: f'states_dropped_{cause}' for cause in STATE_DROP_CAUSES}
GAIN_REFUSAL_CAUSES = ('layout', 'foreign_publisher', 'unidentified_publisher', 'policy')
DIAG_GAINS_REFUSED = {cause: f'gains_refused_{cause}' for cause in GAIN_REFUSAL_CAUSES}

# -- diagnostics status names: '<node's fully qualified name>: <role>' --------------------------
# Every robot publishes on the one /diagnostics: the namespace in the name tells whose status
# it is (bags of older runs have names without it, e.g. 'controller: control loop').
STATUS_SEPARATOR = ': '
STATUS_CONTROL_LOOP = 'control loop'    # the controller
STATUS_SIMULATION = 'simulation'        # the plant
STATUS_DESIGN = 'design'                # the gain service
STATUS_LINK = 'link'                    # the relay


def status_name(node_fqn: str, role: str) -> str:
    """Return a DiagnosticStatus name, e.g. '/robot1/controller: control loop'."""
    return f'{node_fqn}{STATUS_SEPARATOR}{role}'


def status_node(name: str) -> tuple[str | None, str]:
    """
    Return (namespace, node name) of a status name; namespace None when the name has none.

    ``'/robot1/controller: control loop'`` -> ``('/robot1', 'controller')``,
    ``'/plant: simulation'`` -> ``('/', 'plant')``, an old bag's ``'controller: control
    loop'`` -> ``(None, 'controller')``.
    """
    node = name.split(STATUS_SEPARATOR, 1)[0]
    if not node.startswith('/'):
        return None, node
    namespace, _, base = node.rpartition('/')
    return namespace or '/', base


def resolved_name(name: str, node: str = '') -> str:
    """
    Return ``name`` as ROS resolves it for node ``node`` in the root namespace, unremapped.

    ``'joint_states'`` -> ``'/joint_states'``, ``'~/command_info'`` of ``controller`` ->
    ``'/controller/command_info'``; a global name stays as it is.
    """
    if name.startswith('~/'):
        return f'/{node}/{name[2:]}'
    return name if name.startswith('/') else f'/{name}'


def basename(topic: str) -> str:
    """Return the last component of a topic name (``'/controller/command_info'`` -> ...)."""
    return topic.rstrip('/').rsplit('/', 1)[-1]


COMMAND_INFO_RESOLVED = resolved_name(COMMAND_INFO_TOPIC, CONTROLLER_NODE)


# -- QoS as plain data; ipc_lmi.ros.wire builds the rclpy QoSProfile of each once --------------
@dataclass(frozen=True)
class QosSpec:
    """A keep-last QoS profile without ROS: reliability, durability and history depth."""

    depth: int
    reliability: Literal['reliable', 'best_effort'] = 'reliable'
    durability: Literal['volatile', 'transient_local'] = 'volatile'


# The gain topic: the last gain stays available to a subscriber that joins later (latched).
GAIN_QOS = QosSpec(depth=1, durability='transient_local')
# Every stream the recorder keeps is published with a history of RECORDED_DEPTH samples and
# recorded with a reader queue as deep: a recorder process that stops (scheduling, a SIGSTOP, a
# slow disk) for up to RECORDED_DEPTH / rate seconds loses nothing, since a reliable writer
# resends what its history still holds: 50 s at 200 Hz in real time, about 5 s at the fastest
# lockstep pace seen here (up to ~1900 states a second while the recorder is stopped and frees
# the CPU; 2000 was too few for a 1.5 s stall then). docs/recording.md, "How much a stall may
# last".
RECORDED_DEPTH = 10000
# The controller reads the newest state only (depth 1); its commands are recorded.
CONTROL_QOS = QosSpec(depth=1)
# joint_states at a timed controller: best effort (a lost state is not worth a late resend),
# deep enough that a flood from another writer cannot push the plant's last state out before
# it is taken while the controller is descheduled: 64 samples are 19 ms of the 3.4 kHz NaN
# flood of test_faults.py (at depth 5, 1.5 ms: on a loaded 2-core machine the plant's states
# were lost and the robot fell, once in a full suite run). Nothing queues in normal running.
# It matches the plant's reliable publisher. (Lockstep keeps CONTROL_QOS: every state is
# answered.)
CONTROLLER_STATE_QOS = QosSpec(depth=64, reliability='best_effort')
COMMAND_QOS = QosSpec(depth=RECORDED_DEPTH)
# Per-command records (~/command_info): a reader that wants every record must not lose any.
COMMAND_INFO_QOS = QosSpec(depth=RECORDED_DEPTH)
# The URDF: published once, latched, so a viewer or recorder that joins later still gets it.
ROBOT_DESCRIPTION_QOS = QosSpec(depth=1, durability='transient_local')
# The markers: recorded like the other streams (a stalled recorder loses none).
MARKERS_QOS = QosSpec(depth=RECORDED_DEPTH)
# A live viewer's streams: the newest matters, a late resend does not (best effort).
VIEWER_STREAM_QOS = QosSpec(depth=10, reliability='best_effort')
DIAGNOSTICS_QOS = QosSpec(depth=10)
# The plant's side. Reliable so that default (reliable) subscribers match; keep-last, so a slow
# reader never stalls the plant.
PLANT_STATE_QOS = QosSpec(depth=RECORDED_DEPTH)
PLANT_CLOCK_QOS = QosSpec(depth=1)
PLANT_INPUT_QOS = QosSpec(depth=10)
# motor_voltage at a plant in real time: best effort, as joint_states at a timed controller. A
# command lost on the socket is not worth a resend (the next comes one period later), and a
# reliable reader delivers in order, so the newest command would wait behind a lost one until
# the writer's next heartbeat repaired it (50 ms, ten periods); it also spares the controller
# the heartbeats and acknowledgements of a reliable reader (docs/controller.md, "Executors").
# A lockstep plant keeps PLANT_INPUT_QOS: every answer counts.
PLANT_COMMAND_QOS = QosSpec(depth=10, reliability='best_effort')
# The recorder: best effort accepts reliable and best-effort publishers alike (/clock is often
# best effort).
RECORD_DEPTH = RECORDED_DEPTH
RECORD_STREAM_QOS = QosSpec(depth=RECORD_DEPTH)
RECORD_BEST_EFFORT_QOS = QosSpec(depth=RECORD_DEPTH, reliability='best_effort')
