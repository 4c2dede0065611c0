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
