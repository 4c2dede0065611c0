"""
The layer rules of docs/architecture.md, enforced by scanning every import with ``ast``.

Also the one control loop: the controller's loop layer and the offline simulator import the law
and latch of ``ipc_lmi.loop_law`` (test_one_loop.py checks that they command the same).

Each rule is also run on a small synthetic tree that breaks it, so a scanner that finds
nothing fails here instead of passing silently.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ('ipc_lmi', 'ipc_sim', 'ipc_control')
# The only modules that may talk to ROS (rclpy, message and service packages).
ROS_ALLOWED = ('ipc_control.nodes', 'ipc_control.cli', 'ipc_control.demo', 'ipc_sim.plant.node',
               'ipc_lmi.ros')
ROS_TOP_LEVEL = ('rclpy', 'rcl_interfaces', 'rosgraph_msgs', 'builtin_interfaces',
                 'rosidl_runtime_py')
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces')
# ipc_control's pure layers: no simulator, no ROS front ends, no study (which may use the sim).
CORE_LAYERS = ('ipc_control.design', 'ipc_control.loop', 'ipc_control.bag',
               'ipc_control.analysis')
CORE_FORBIDDEN = ('ipc_sim', 'ipc_control.nodes', 'ipc_control.cli', 'ipc_control.demo',
                  'ipc_control.study')
# One control loop: the law and the latch live in the base, and both the controller's loop
# layer and the offline simulator import them (neither keeps a copy).
LOOP_LAW = 'ipc_lmi.loop_law'
LOOP_LAW_USERS = ('ipc_control.loop.control_law', 'ipc_control.loop.safety',
                  'ipc_sim.closed_loop')


@dataclass(frozen=True)
class Import:
    """One import statement: the importing module, the imported module and the line."""

    module: str
    target: str
    line: int


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + '.') for p in prefixes)


def module_name(root: Path, path: Path) -> str:
    """Return the dotted name of the module at ``path`` (a package's ``__init__``: the package)."""
    parts = list(path.relative_to(root).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def scan(root: Path, packages: tuple[str, ...]) -> tuple[set[str], list[Import]]:
    """Return the modules under ``root``'s packages and every import they make (any depth)."""
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob('*.py')):
            modules[module_name(root, path)] = path
    imports = []
    for name, path in modules.items():
        is_package = path.name == '__init__.py'
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                imports += [Import(name, alias.name, node.lineno) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ''
                if node.level:  # relative: resolve against this module's package
                    anchor = name.split('.')
                    anchor = anchor[:len(anchor) - node.level + (1 if is_package else 0)]
                    base = '.'.join(anchor + ([base] if base else []))
                for alias in node.names:
                    sub = f'{base}.{alias.name}'
                    imports.append(Import(name, sub if sub in modules else base, node.lineno))
    return set(modules), imports


# The base layer's ROS helpers: importing them imports rclpy, so they count as ROS.
ROS_HELPERS = 'ipc_lmi.ros'


def is_ros(target: str) -> bool:
    """Tell whether an imported module is ROS (rclpy, an interface package, ipc_lmi.ros)."""
    top = target.split('.')[0]
    return (top in ROS_TOP_LEVEL or top.endswith(ROS_SUFFIXES)
            or _within(target, (ROS_HELPERS,)))


def layer_violations(imports: list[Import]) -> list[str]:
    """Return one line per import that breaks a layer rule."""
    bad = []
    for imp in imports:
        where = f'{imp.module}:{imp.line} imports {imp.target}'
        if is_ros(imp.target) and not _within(imp.module, ROS_ALLOWED):
            bad.append(f'{where}: ROS outside nodes/cli/demo/plant node/ipc_lmi.ros')
        if _within(imp.module, ('ipc_sim',)) and _within(imp.target, ('ipc_control',)):
            bad.append(f'{where}: ipc_sim must not depend on ipc_control')
        if _within(imp.module, ('ipc_lmi',)) and _within(imp.target, ('ipc_sim', 'ipc_control')):
            bad.append(f'{where}: the ipc_lmi base depends on nothing of the project')
        if _within(imp.module, CORE_LAYERS) and _within(imp.target, CORE_FORBIDDEN):
            bad.append(f'{where}: design/loop/bag/analysis stay free of the sim and front ends')
    return bad


def loop_law_violations(imports: list[Import]) -> list[str]:
    """Return one line per module that must run the one loop law and does not import it."""
    users = {imp.module for imp in imports if _within(imp.target, (LOOP_LAW,))}
    return [f'{module} does not import {LOOP_LAW}: the loop would be a copy'
            for module in LOOP_LAW_USERS if module not in users]


def cycles(modules: set[str], imports: list[Import]) -> list[list[str]]:
    """Return the strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for imp in imports:
        # Importing a.b.c runs a/__init__ and a/b/__init__ first: those are edges too.
        parts = imp.target.split('.')
        for end in range(1, len(parts) + 1):
            target = '.'.join(parts[:end])
            if target in modules and target != imp.module:
                graph[imp.module].add(target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


@pytest.fixture(scope='module')
def project() -> tuple[set[str], list[Import]]:
    """Scan the real packages once."""
    return scan(ROOT, PACKAGES)


def test_the_scan_sees_every_layer(project: tuple[set[str], list[Import]]) -> None:
    modules, imports = project
    assert {'ipc_lmi.contract', 'ipc_sim.plant.node', 'ipc_control.nodes.controller',
            'ipc_control.design.lmi', 'ipc_control.bag.reader'} <= modules
    assert any(is_ros(imp.target) for imp in imports), 'no ROS import found: the scan is wrong'


def test_layer_rules_hold(project: tuple[set[str], list[Import]]) -> None:
    _, imports = project
    bad = layer_violations(imports)
    assert not bad, 'layer rules of docs/architecture.md broken:\n' + '\n'.join(bad)


def test_no_import_cycle(project: tuple[set[str], list[Import]]) -> None:
    modules, imports = project
    assert not cycles(modules, imports)


def test_controller_and_simulator_import_the_one_loop_law(
        project: tuple[set[str], list[Import]]) -> None:
    modules, imports = project
    assert LOOP_LAW in modules
    bad = loop_law_violations(imports)
    assert not bad, 'one control loop (docs/architecture.md) broken:\n' + '\n'.join(bad)


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


BAD_TREE = {
    'ipc_lmi/__init__.py': '',
    'ipc_lmi/base.py': 'from ipc_control.loop import law\n',
    'ipc_lmi/contract.py': 'from std_msgs.msg import Float64\n',
    'ipc_lmi/ros/__init__.py': '',
    'ipc_lmi/ros/wire.py': 'import rclpy\n',
    'ipc_control/analysis/__init__.py': '',
    'ipc_control/analysis/metrics.py': 'from ipc_lmi.ros.wire import qos_profile\n',
    'ipc_sim/__init__.py': '',
    'ipc_sim/robot.py': 'import ipc_control.design.model\n',
    'ipc_control/__init__.py': '',
    'ipc_control/loop/__init__.py': '',
    'ipc_control/loop/law.py': 'def f():\n    import rclpy\n    from . import helper\n',
    'ipc_control/loop/helper.py': 'from .law import f\n',
    'ipc_control/design/__init__.py': '',
    'ipc_control/design/model.py': 'from sensor_msgs.msg import JointState\n'
                                   'from ipc_sim import robot\n',
    'ipc_control/nodes/__init__.py': '',
    'ipc_control/nodes/ok.py': 'import rclpy\nfrom std_srvs.srv import Trigger\n',
}


def test_the_scanner_finds_each_broken_rule(tmp_path: Path) -> None:
    _write(tmp_path, BAD_TREE)
    modules, imports = scan(tmp_path, PACKAGES)
    bad = layer_violations(imports)
    expected = [
        'ipc_lmi.base:1 imports ipc_control.loop.law: the ipc_lmi base',
        'ipc_sim.robot:1 imports ipc_control.design.model: ipc_sim must not',
        'ipc_control.loop.law:2 imports rclpy: ROS outside',
        'ipc_control.design.model:1 imports sensor_msgs.msg: ROS outside',
        'ipc_control.design.model:2 imports ipc_sim.robot: design/loop/bag/analysis',
        'ipc_lmi.contract:1 imports std_msgs.msg: ROS outside',
        'ipc_control.analysis.metrics:1 imports ipc_lmi.ros.wire: ROS outside',
    ]
    for start in expected:
        assert any(line.startswith(start) for line in bad), (start, bad)
    assert len(bad) == len(expected), bad  # nodes/ok.py and ipc_lmi/ros/ may import ROS
    assert sorted(cycles(modules, imports)) == [
        ['ipc_control.design.model', 'ipc_sim.robot'],
        ['ipc_control.loop.helper', 'ipc_control.loop.law']]


def test_the_scanner_finds_a_loop_that_does_not_import_the_law(tmp_path: Path) -> None:
    _write(tmp_path, {**BAD_TREE, 'ipc_lmi/loop_law.py': '',
                      'ipc_control/loop/control_law.py': 'from ipc_lmi.loop_law import cycle\n',
                      'ipc_control/loop/safety.py': 'from ipc_lmi import loop_law\n',
                      'ipc_sim/closed_loop.py': 'import numpy as np\n'})
    _, imports = scan(tmp_path, PACKAGES)
    assert loop_law_violations(imports) == [
        'ipc_sim.closed_loop does not import ipc_lmi.loop_law: the loop would be a copy']


def test_relative_imports_resolve(tmp_path: Path) -> None:
    _write(tmp_path, {'ipc_sim/__init__.py': 'from . import robot\n',
                      'ipc_sim/robot.py': '', 'ipc_sim/plant/__init__.py': '',
                      'ipc_sim/plant/core.py': 'from ..robot import Robot\nfrom . import x\n'})
    _, imports = scan(tmp_path, ('ipc_sim',))
    assert {(i.module, i.target) for i in imports} == {
        ('ipc_sim', 'ipc_sim.robot'), ('ipc_sim.plant.core', 'ipc_sim.robot'),
        ('ipc_sim.plant.core', 'ipc_sim.plant')}


# Issue 20: nodes stay thin; what grows goes into the pure modules beside them.
MAX_NODE_LINES = 300
NODE_MODULES = (*sorted((ROOT / 'ipc_control' / 'nodes').glob('[a-z]*.py')),
                ROOT / 'ipc_sim' / 'plant' / 'node.py')


def test_every_node_module_is_thin() -> None:
    long = {path.name: lines for path in NODE_MODULES
            if (lines := len(path.read_text().splitlines())) > MAX_NODE_LINES}
    assert len(NODE_MODULES) >= 5, NODE_MODULES
    assert long == {}, f'node modules over {MAX_NODE_LINES} lines: {long}'
