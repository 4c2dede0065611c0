"""
Every test that starts processes carries ``@pytest.mark.ros`` (on itself or its module).

So ``-m "not ros"`` is the in-process suite and the parallel runner can tell them apart. A test
starts processes when it (or a helper or fixture of its module it uses, transitively) calls
``run_executable``, ``start_node``, ``NodeProcess`` or a ``subprocess`` function on
``sys.executable``.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

TEST_DIR = Path(__file__).resolve().parent
STARTERS = {'run_executable', 'start_node', 'NodeProcess'}
SUBPROCESS_CALLS = {'run', 'Popen', 'check_output', 'check_call', 'call'}


def _marks(decorators: list[ast.expr]) -> set[str]:
    names = set()
    for node in decorators:
        for sub in ast.walk(node):
            if (isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Attribute)
                    and sub.value.attr == 'mark'):
                names.add(sub.attr)
    return names


def _module_marks(tree: ast.Module) -> set[str]:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'pytestmark' for t in node.targets):
            return _marks([node.value])
    return set()


def _starts_directly(func: ast.FunctionDef) -> bool:
    for node in ast.walk(func):
        if not isinstance(node, ast.Call):
            continue
        callee = node.func
        if isinstance(callee, ast.Name) and callee.id in STARTERS:
            return True
        if (isinstance(callee, ast.Attribute) and callee.attr in SUBPROCESS_CALLS
                and getattr(callee.value, 'id', '') == 'subprocess' and node.args
                and isinstance(node.args[0], (ast.List, ast.Tuple)) and node.args[0].elts
                and ast.unparse(node.args[0].elts[0]) == 'sys.executable'):
            return True
    return False


def _called_names(func: ast.FunctionDef) -> set[str]:
    return {node.func.id for node in ast.walk(func)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)}


def unmarked_process_tests(source: str) -> list[str]:
    """Return the names of the test functions that start processes without the ros mark."""
    tree = ast.parse(source)
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    starting = {name for name, func in functions.items() if _starts_directly(func)}
    changed = True
    while changed:  # helpers and fixtures that use a starting helper or fixture
        changed = False
        for name, func in functions.items():
            uses = _called_names(func) | {arg.arg for arg in func.args.args}
            if name not in starting and uses & (starting | STARTERS):
                starting.add(name)
                changed = True
    module = _module_marks(tree)
    return [name for name, func in functions.items()
            if name.startswith('test_') and name in starting
            and 'ros' not in module | _marks(func.decorator_list)]


def test_every_process_test_is_marked_ros() -> None:
    unmarked = {path.name: found for path in sorted(TEST_DIR.glob('test_*.py'))
                if (found := unmarked_process_tests(path.read_text()))}
    assert not unmarked, f'start processes but lack @pytest.mark.ros: {unmarked}'


@pytest.mark.parametrize('source, expected', [
    ('def test_a(start_node):\n    start_node("plant")\n', ['test_a']),
    ('def helper():\n    return run_executable("design", [])\n'
     'def test_b():\n    helper()\n', ['test_b']),
    ('import pytest\n@pytest.fixture\ndef made(start_node):\n    return start_node("x")\n'
     'def test_c(made):\n    pass\n', ['test_c']),
    ('def test_d():\n    subprocess.run([sys.executable, "-m", "x"])\n', ['test_d']),
    ('import pytest\n@pytest.mark.ros\ndef test_e(start_node):\n    start_node("x")\n', []),
    ('import pytest\npytestmark = [pytest.mark.ros]\ndef test_f(start_node):\n    pass\n', []),
    ('def test_g():\n    subprocess.run(["git", "status"])\n', []),
    ('def test_h():\n    assert 1 + 1 == 2\n', []),
])
def test_the_check_finds_unmarked_process_tests(source: str, expected: list[str]) -> None:
    assert unmarked_process_tests(source) == expected


def test_make_test_runs_both_parts_and_the_serial_part_is_not_empty() -> None:
    """`make test` = parallel part + serial part; an empty part would exit 5 and fail CI."""
    makefile = (TEST_DIR.parent / 'Makefile').read_text()
    recipe = makefile.split('\ntest: ', 1)[1].split('\n\n', 1)[0]
    assert "-m 'not soak and not serial' -n $(TEST_JOBS)" in recipe
    assert "-m 'serial and not soak'" in recipe
    serial = [path.name for path in TEST_DIR.glob('test_*.py')
              if 'mark.serial' in path.read_text() and path.name != 'test_markers.py']
    assert serial, 'no test is marked serial: the second part of make test would collect none'
