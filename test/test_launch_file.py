"""
``launch/bringup.launch.py`` names only what exists, read statically (launch is not on PyPI).

Its AST is read: every executable it starts is an entry point of setup.py and installed where
``ros2 launch`` (``ros2 run``) looks; every config file it passes is shipped; every parameter
it overrides is declared by that node's parameter table; every launch argument it reads is
declared, and every declared one is read. The file itself is installed in share/ipc_lmi/launch.
(It was run with the real ``ros2 launch`` of Jazzy, with and without a namespace: see
docs/architecture.md, "Launch".)
"""
from __future__ import annotations

import ast
import os
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / 'launch' / 'bringup.launch.py'
TREE = ast.parse(LAUNCH.read_text())


def _tables() -> dict[str, Any]:
    from ipc_control.loop.controller_parameters import PARAMETER_TABLE as controller
    from ipc_control.nodes.gain_service import PARAMETER_TABLE as gain_service
    from ipc_sim.plant.parameters import PARAMETER_TABLE as plant
    return {'plant': plant, 'controller': controller, 'gain_service': gain_service}


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _node_calls() -> list[ast.Call]:
    return [n for n in ast.walk(TREE) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == 'Node']


def _assignments() -> dict[str, ast.expr]:
    found: dict[str, ast.expr] = {}
    for node in ast.walk(TREE):
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name) and node.value is not None:
                    found[target.id] = node.value
    return found


def _parameter_keys(expr: ast.expr, assigned: dict[str, ast.expr]) -> set[str]:
    """Return the string keys of the dicts in ``expr``, following names to their assignments."""
    keys: set[str] = set()
    for node in ast.walk(expr):
        if isinstance(node, ast.Dict):
            keys |= {k.value for k in node.keys if isinstance(k, ast.Constant)}
        elif isinstance(node, ast.Name) and node.id in assigned:
            keys |= _parameter_keys(assigned[node.id], assigned)
    return keys


def _config_files(expr: ast.expr, assigned: dict[str, ast.expr]) -> set[str]:
    """``config / 'NAME'`` in ``expr`` (names followed)."""
    names: set[str] = set()
    for node in ast.walk(expr):
        if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div)
                and isinstance(node.left, ast.Name) and node.left.id == 'config'
                and isinstance(node.right, ast.Constant)):
            names.add(node.right.value)
        elif isinstance(node, ast.Name) and node.id in assigned and node.id != 'config':
            names |= _config_files(assigned[node.id], assigned)
    return names


def _executables() -> list[str]:
    names = []
    for call in _node_calls():
        value = _keyword(call, 'executable')
        assert isinstance(value, ast.Constant), ast.dump(call)
        names.append(value.value)
    return names


def test_it_starts_plant_gain_service_controller_and_the_recorder() -> None:
    assert _executables() == ['plant', 'gain_service', 'controller', 'record']


@pytest.mark.parametrize('name', _executables())
def test_each_executable_is_an_entry_point_and_installed(name: str) -> None:
    setup = ROOT.joinpath('setup.py').read_text()
    assert f"'{name} = " in setup
    path = Path(get_package_prefix('ipc_lmi')) / 'lib' / 'ipc_lmi' / name
    assert path.is_file() and os.access(path, os.X_OK), path


def test_each_config_file_is_shipped_and_each_override_declared() -> None:
    assigned = _assignments()
    share = Path(get_package_share_directory('ipc_lmi')) / 'config'
    tables = _tables()
    for call in _node_calls():
        name = _keyword(call, 'executable').value   # type: ignore[union-attr]
        parameters = _keyword(call, 'parameters')
        if parameters is None:
            continue
        files = _config_files(parameters, assigned)
        assert files, name
        for file in files:
            assert (ROOT / 'config' / file).is_file() and (share / file).is_file(), file
        keys = _parameter_keys(parameters, assigned)
        assert keys and keys <= set(tables[name]), (name, keys - set(tables[name]))


def test_every_launch_argument_read_is_declared_and_every_declared_one_read() -> None:
    declared_expr = _assignments()['ARGUMENTS']
    declared = {entry[0] for entry in ast.literal_eval(declared_expr)}
    read = {n.args[0].value for n in ast.walk(TREE) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == 'LaunchConfiguration'
            and isinstance(n.args[0], ast.Constant)}
    read |= {n.args[1].value for n in ast.walk(TREE) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Name) and n.func.id == '_flag'
             and isinstance(n.args[1], ast.Constant)}
    assert declared == read
    assert {'namespace', 'lockstep', 'initial_tilt', 'gain_file', 'record', 'bag'} <= declared


def test_the_launch_file_is_installed_and_defines_generate_launch_description() -> None:
    share = Path(get_package_share_directory('ipc_lmi'))
    assert (share / 'launch' / LAUNCH.name).resolve() == LAUNCH.resolve() or (
        share / 'launch' / LAUNCH.name).read_text() == LAUNCH.read_text()
    functions = {n.name for n in TREE.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
