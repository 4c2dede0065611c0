"""
The wire contract has one home: ``ipc_lmi/contract.py``.

A scan of every module of the packages (and the benchmarks) fails when a topic, service or
joint name or a diagnostics key of the contract is written there as a string literal. Names
that are also ordinary words of the code (``gain`` is a field of a result, ``disturbance`` a
segment kind, ``reset`` an inbox item, ``x_ref`` the controller's parameter) are flagged only
where they name a wire entity: the name argument of ``create_publisher`` /
``create_subscription`` / ``create_service`` / ``create_client``, a diagnostics ``KeyValue``
key, or a comparison with a ``.key``.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

from ipc_lmi import contract
import pytest

ROOT = Path(__file__).resolve().parent.parent
SCANNED = ('ipc_lmi', 'ipc_sim', 'ipc_control', 'bench')
CONTRACT_FILE = ROOT / 'ipc_lmi' / 'contract.py'
WIRE_CALLS = {'create_publisher': 1, 'create_subscription': 1, 'create_service': 1,
              'create_client': 1}
WIRE_KEYWORDS = ('topic', 'srv_name')

_TOPICS = (contract.JOINT_STATES_TOPIC, contract.MOTOR_VOLTAGE_TOPIC, contract.GAIN_TOPIC,
           contract.DISTURBANCE_TOPIC, contract.COMMAND_INFO_TOPIC, contract.DIAGNOSTICS_TOPIC,
           contract.CLOCK_TOPIC)
_SERVICES = (contract.REARM_SERVICE, contract.RESET_SERVICE)


def contract_names() -> set[str]:
    """Every spelling of a contract name: as written, resolved, and its last component."""
    names = set(contract.JOINT_NAMES) | {contract.DIAG_X_REF, contract.COMMAND_INFO_RESOLVED}
    for name in (*_TOPICS, *_SERVICES):
        names |= {name, contract.resolved_name(name, contract.CONTROLLER_NODE),
                  contract.basename(name)}
    names.add(contract.COMMAND_INFO_RESOLVED.lstrip('/'))
    return names


# Names that are also ordinary identifiers of the code: only a wire position counts for them.
COMMON_WORDS = {contract.GAIN_TOPIC, contract.DISTURBANCE_TOPIC, contract.REARM_SERVICE,
                contract.RESET_SERVICE, contract.basename(contract.REARM_SERVICE),
                contract.basename(contract.RESET_SERVICE), contract.DIAG_X_REF, contract.basename(
                    contract.DIAGNOSTICS_TOPIC), contract.basename(contract.CLOCK_TOPIC)}


def _wire_literals(tree: ast.AST) -> set[int]:
    """Return the ids of the Constant nodes that stand where a wire name goes."""
    found: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in WIRE_CALLS and len(node.args) > WIRE_CALLS[name]:
                found.add(id(node.args[WIRE_CALLS[name]]))
            if name in WIRE_CALLS:
                found |= {id(k.value) for k in node.keywords if k.arg in WIRE_KEYWORDS}
            # A diagnostics KeyValue, also rosbags' T['diagnostic_msgs/msg/KeyValue'](key=...).
            if name == 'KeyValue' or isinstance(func, ast.Subscript):
                found |= {id(k.value) for k in node.keywords if k.arg == 'key'}
        elif isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(isinstance(s, ast.Attribute) and s.attr == 'key' for s in sides):
                found |= {id(s) for s in sides}
    return found


def violations(source: str, names: set[str] | None = None) -> list[tuple[int, str]]:
    """Return (line, literal) for each contract name written as a literal in ``source``."""
    names = contract_names() if names is None else names
    tree = ast.parse(source)
    # Docstrings are prose: they may name topics.
    docstrings = {id(body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                       ast.AsyncFunctionDef))
                  and (body := node.body) and isinstance(body[0], ast.Expr)
                  and isinstance(body[0].value, ast.Constant)}
    wire = _wire_literals(tree)
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and node.value in names and id(node) not in docstrings
                and (node.value not in COMMON_WORDS or id(node) in wire)):
            found.append((node.lineno, node.value))
    return sorted(found)


def package_modules() -> list[Path]:
    """Every Python module of the scanned packages, sub-packages included."""
    modules = [path for folder in SCANNED for path in sorted((ROOT / folder).rglob('*.py'))]
    return [path for path in modules if path != CONTRACT_FILE]


def test_the_scan_sees_the_sub_packages() -> None:
    relative = {str(path.relative_to(ROOT)) for path in package_modules()}
    assert {'ipc_sim/plant/node.py', 'ipc_control/nodes/controller.py',
            'ipc_control/bag/reader.py', 'ipc_control/demo/run.py'} <= relative


@pytest.mark.parametrize('path', package_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_contract_name_is_written_outside_the_contract(path: Path) -> None:
    found = violations(path.read_text())
    assert not found, (f'{path.relative_to(ROOT)} writes contract names as literals (use '
                       f'ipc_lmi.contract): {found}')


@pytest.mark.parametrize('source, expected', [
    ("pub = node.create_publisher(Float64, 'motor_voltage', 10)\n", [(1, 'motor_voltage')]),
    ("node.create_subscription(M, topic='gain', callback=f, qos_profile=1)\n", [(1, 'gain')]),
    ("node.create_service(Trigger, '~/rearm', cb)\n", [(1, '~/rearm')]),
    ("node.create_service(Trigger, 'rearm', cb)\n", [(1, 'rearm')]),
    ("names = ['cart_joint', 'pendulum_joint']\n", [(1, 'cart_joint'), (1, 'pendulum_joint')]),
    ("TOPICS = ('/joint_states', '/controller/command_info')\n",
     [(1, '/controller/command_info'), (1, '/joint_states')]),
    ("if item.key == 'x_ref':\n    pass\n", [(1, 'x_ref')]),
    ("kv = KeyValue(key='x_ref', value='1')\n", [(1, 'x_ref')]),
    ("CLOCK = '/clock'\n", [(1, '/clock')]),
])
def test_the_scan_finds_literals(source: str, expected: list[tuple[int, str]]) -> None:
    assert violations(source) == expected


@pytest.mark.parametrize('source', [
    "'''Publishes joint_states and /diagnostics.'''\n",
    "summary = {'gain': [1.0], 'kind': 'disturbance'}\n",
    "node.declare_parameter('x_ref', 0.0)\n",
    'node.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, 10)\n',
])
def test_the_scan_leaves_prose_and_other_meanings(source: str) -> None:
    assert violations(source) == []


def test_command_info_layout_is_named() -> None:
    fields = contract.COMMAND_INFO_FIELDS
    assert fields[contract.COMMAND_INFO_X_REF] == 'x_ref'
    assert fields[3:3 + contract.N_STATES] == contract.STATE_NAMES
    assert len(set(fields)) == len(fields)


def test_resolved_names() -> None:
    assert contract.resolved_name(contract.JOINT_STATES_TOPIC) == '/joint_states'
    assert contract.COMMAND_INFO_RESOLVED == '/controller/command_info'
    assert contract.resolved_name(contract.DIAGNOSTICS_TOPIC) == '/diagnostics'


# -- every publisher and subscription uses its topic's message type (contract.TOPIC_TYPES) ----
PUBSUB_CALLS = {'create_publisher', 'create_subscription'}
SERVICE_CALLS = {'create_service', 'create_client'}
# Calls whose topic and type are chosen at run time, by module and the class argument as
# written: each says where its type comes from. An entry no call uses any more fails the test.
DYNAMIC_CALLS = {
    ('ipc_control/nodes/record.py', 'cls'):
        "any topic asked for: its type is the contract's (TOPIC_TYPES) or the graph's",
    ('ipc_control/nodes/relay.py', 'msg_class'): 'any topic: the msg_type parameter',
    ('ipc_control/nodes/foxglove.py', 'message_class(served.type_name)'):
        "the served topics (ipc_control.viewer.foxglove_topics): the contract's TOPIC_TYPES",
    ('ipc_control/cli/ros2_topic.py', 'message_class(type_name)'):
        "`ros2 topic echo` / `hz`: the type given or the graph's",
    ('ipc_control/cli/ros2_topic.py', 'msg_type'): '`ros2 topic pub`: the type given',
}


def _contract_type(name: str, types: dict[str, str]) -> str | None:
    """Return the contract's message type of a topic as written or resolved; None if none."""
    for topic, msgtype in types.items():
        if name in (topic, contract.resolved_name(topic, contract.CONTROLLER_NODE)):
            return msgtype
    return None


def wire_type_problems(source: str, where: str = '<source>'
                       ) -> tuple[list[str], set[tuple[str, str]], set[str]]:
    """
    Check each create_publisher / create_subscription call of ``source`` against the contract.

    The message class must be imported from an interface package (``from pkg.msg import T``)
    and the topic be a name of ``ipc_lmi.contract``; then the class must be the topic's entry
    of ``TOPIC_TYPES``. A call with another class or topic expression must be one of
    ``DYNAMIC_CALLS``. A service of the contract (create_service / create_client with a
    ``SERVICE_TYPES`` name) must have its type. Returns the problems (one line each), the
    dynamic calls seen and the contract topics of the checked calls.
    """
    tree = ast.parse(source)
    classes: dict[str, str] = {}    # imported name -> 'pkg/msg/Type' (or 'pkg/srv/Type')
    constants: dict[str, str] = {}  # imported name -> the contract's value
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            package, _, kind = node.module.partition('.')
            for alias in node.names:
                local = alias.asname or alias.name
                if kind in ('msg', 'srv'):
                    classes[local] = f'{package}/{kind}/{alias.name}'
                elif node.module == 'ipc_lmi.contract':
                    value = getattr(contract, alias.name, None)
                    if isinstance(value, str):
                        constants[local] = value

    def constant(arg: ast.expr | None) -> str | None:
        if isinstance(arg, ast.Name):
            return constants.get(arg.id)
        if (isinstance(arg, ast.Attribute) and isinstance(arg.value, ast.Name)
                and arg.value.id == 'contract' and isinstance(
                    getattr(contract, arg.attr, None), str)):
            return getattr(contract, arg.attr)
        return None

    problems: list[str] = []
    dynamic: set[tuple[str, str]] = set()
    topics: set[str] = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
        if name not in PUBSUB_CALLS | SERVICE_CALLS:
            continue
        keywords = {k.arg: k.value for k in node.keywords}
        kind_arg = node.args[0] if node.args else keywords.get(
            'msg_type', keywords.get('srv_type'))
        name_arg = node.args[1] if len(node.args) > 1 else keywords.get(
            'topic', keywords.get('srv_name'))
        if kind_arg is None or name_arg is None:
            problems.append(f'{where}:{node.lineno}: {name} without a type and a name')
            continue
        written = f'{name}({ast.unparse(kind_arg)}, {ast.unparse(name_arg)})'
        used = classes.get(kind_arg.id) if isinstance(kind_arg, ast.Name) else None
        wire = constant(name_arg)
        if name in SERVICE_CALLS:
            expected = contract.SERVICE_TYPES.get(wire) if wire is not None else None
            if expected is not None and used != expected:
                problems.append(f'{where}:{node.lineno}: {written}: {wire} is {expected} in '
                                f'contract.SERVICE_TYPES, the call uses {used or "another type"}')
            continue
        if used is None or wire is None:
            key = (where, ast.unparse(kind_arg))
            if key in DYNAMIC_CALLS:
                dynamic.add(key)
            else:
                problems.append(
                    f'{where}:{node.lineno}: {written}: use a message class imported from its '
                    'package and a topic name of ipc_lmi.contract, or list the call in '
                    'DYNAMIC_CALLS with where its type comes from')
            continue
        expected = _contract_type(wire, contract.TOPIC_TYPES)
        if expected is None:
            problems.append(f'{where}:{node.lineno}: {written}: {wire!r} has no message type '
                            'in contract.TOPIC_TYPES')
        elif used != expected:
            problems.append(f'{where}:{node.lineno}: {written}: {wire} is {expected} in '
                            f'contract.TOPIC_TYPES, the call uses {used}')
        else:
            topics.add(wire)
    return problems, dynamic, topics


def test_every_publisher_and_subscription_matches_the_contract() -> None:
    problems: list[str] = []
    dynamic: set[tuple[str, str]] = set()
    checked_topics: set[str] = set()
    for path in package_modules():
        found, seen, checked = wire_type_problems(path.read_text(),
                                                  str(path.relative_to(ROOT)))
        problems += found
        dynamic |= seen
        checked_topics |= checked
    assert not problems, 'message types off the contract:\n' + '\n'.join(problems)
    stale = set(DYNAMIC_CALLS) - dynamic
    assert not stale, f'DYNAMIC_CALLS entries no call matches any more: {sorted(stale)}'
    # Every topic of the contract is checked on at least one call (the scan sees them all).
    covered = {topic for topic in contract.TOPIC_TYPES if topic in checked_topics or
               contract.resolved_name(topic, contract.CONTROLLER_NODE) in checked_topics}
    assert covered == set(contract.TOPIC_TYPES), checked_topics


CONTRACT_IMPORTS = ('from ipc_lmi.contract import GAIN_TOPIC, MOTOR_VOLTAGE_TOPIC, '
                    'REARM_SERVICE\nfrom std_msgs.msg import Float64, Float64MultiArray\n'
                    'from std_srvs.srv import Empty, Trigger\n')


@pytest.mark.parametrize('call, expected', [
    ('node.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, 10)', None),
    ('node.create_subscription(Float64MultiArray, GAIN_TOPIC, f, 1)', None),
    ('node.create_subscription(msg_type=Float64MultiArray, topic=GAIN_TOPIC, callback=f, '
     'qos_profile=1)', None),
    ('node.create_service(Trigger, REARM_SERVICE, f)', None),
    ('node.create_publisher(Float64MultiArray, MOTOR_VOLTAGE_TOPIC, 10)',
     'motor_voltage is std_msgs/msg/Float64 in contract.TOPIC_TYPES, the call uses '
     'std_msgs/msg/Float64MultiArray'),
    ('node.create_subscription(Float64, topic=GAIN_TOPIC, callback=f, qos_profile=1)',
     'gain is std_msgs/msg/Float64MultiArray in contract.TOPIC_TYPES'),
    ("node.create_publisher(Float64, 'voltage', 10)", 'or list the call in DYNAMIC_CALLS'),
    ('node.create_publisher(cls, MOTOR_VOLTAGE_TOPIC, 10)', 'or list the call in DYNAMIC_CALLS'),
    ('node.create_service(Empty, REARM_SERVICE, f)',
     '~/rearm is std_srvs/srv/Trigger in contract.SERVICE_TYPES, the call uses '
     'std_srvs/srv/Empty'),
])
def test_the_type_scan_finds_each_mismatch(call: str, expected: str | None) -> None:
    problems, _, _ = wire_type_problems(CONTRACT_IMPORTS + call + '\n')
    if expected is None:
        assert problems == []
    else:
        assert len(problems) == 1 and expected in problems[0], problems


def test_the_type_scan_fails_on_a_broken_copy_of_the_controller() -> None:
    """A deliberately broken copy of the real node: the voltage published as an array."""
    source = (ROOT / 'ipc_control' / 'nodes' / 'controller.py').read_text()
    good = 'self.create_publisher(Float64, MOTOR_VOLTAGE_TOPIC, COMMAND_QOS)'
    assert good in source
    assert wire_type_problems(source)[0] == []
    problems, _, _ = wire_type_problems(
        source.replace(good, good.replace('Float64,', 'Float64MultiArray,')),
        'controller (broken copy)')
    assert len(problems) == 1 and (
        'motor_voltage is std_msgs/msg/Float64 in contract.TOPIC_TYPES, the call uses '
        'std_msgs/msg/Float64MultiArray') in problems[0], problems


@pytest.mark.parametrize('msgtype', sorted(set(contract.TOPIC_TYPES.values())))
def test_each_contract_message_type_is_a_message_class(msgtype: str) -> None:
    from ipc_lmi.ros.wire import message_class
    cls = message_class(msgtype)
    package, _, name = msgtype.split('/')
    assert cls.__name__ == name and cls.__module__.split('.')[0] == package
    assert hasattr(cls, 'get_fields_and_field_types'), f'{msgtype} is not a message class'


@pytest.mark.parametrize('srvtype', sorted(set(contract.SERVICE_TYPES.values())))
def test_each_contract_service_type_is_a_service_class(srvtype: str) -> None:
    package, kind, name = srvtype.split('/')
    cls = getattr(importlib.import_module(f'{package}.{kind}'), name)
    assert hasattr(cls, 'Request') and hasattr(cls, 'Response')


@pytest.mark.parametrize('name', ['sensor_msgs/JointState', 'no_such_msgs/msg/X',
                                  'std_msgs/msg/NoSuchType', 'std_srvs/srv/Trigger'])
def test_a_type_name_that_is_no_message_is_refused(name: str) -> None:
    from ipc_lmi.ros.wire import message_class
    with pytest.raises(ValueError, match='message type'):
        message_class(name)


def test_the_gain_layout_is_the_contracts() -> None:
    from ipc_lmi.ros.wire import gain_layout_problem, gain_message
    msg = gain_message([1.0, 2.0, 3.0, 4.0])
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == list(contract.GAIN_LAYOUT)
    assert gain_layout_problem(msg) is None and list(msg.data) == [1.0, 2.0, 3.0, 4.0]
    assert contract.GAIN_LAYOUT == ((contract.GAIN_LABEL, contract.GAIN_SIZE,
                                     contract.GAIN_SIZE),)
    assert contract.gain_layout_problem([], 0) is None   # data alone (ros2 topic pub)
    for dims, offset in (([('Q', 7, 1)], 0), ([('K', 4, 4)], 1), ([('K', 4, 4)] * 2, 0),
                         ([('K', 3, 3)], 0)):
        problem = contract.gain_layout_problem(dims, offset)
        assert problem is not None and 'one dimension K of size 4' in problem, dims
