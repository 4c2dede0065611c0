"""One table of exit codes: the runner maps outcomes to it, commands use it, the docs print it."""
from __future__ import annotations

import ast
from pathlib import Path
import re

from ipc_lmi.errors import (
    BagError, ConfigError, DesignInfeasibleError, GainRejectedError, SolverFailureError)
from ipc_lmi.exit_status import (
    EXIT_CODES, EXIT_DONE, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE, run_command)
import pytest

ROOT = Path(__file__).resolve().parent.parent
# Each command-line module with a main() (design_spec is a part of design's, with none).
COMMANDS = sorted(path for path in (ROOT / 'ipc_control' / 'cli').glob('[a-z]*.py')
                  if 'def main(' in path.read_text())
ARCHITECTURE = ROOT / 'docs' / 'architecture.md'


def _raise(err: BaseException) -> int:
    raise err


@pytest.mark.parametrize(('outcome', 'status', 'line'), [
    (lambda: EXIT_DONE, EXIT_DONE, None),
    (lambda: EXIT_FAILED, EXIT_FAILED, None),  # a check the command ran failed
    (lambda: _raise(ConfigError('r out of range')), EXIT_USAGE, 'prog: bad input: r out'),
    (lambda: _raise(BagError('no metadata.yaml')), EXIT_USAGE, 'prog: bad input: no meta'),
    (lambda: _raise(DesignInfeasibleError('no gain')), EXIT_FAILED, 'prog: failed: no gain'),
    (lambda: _raise(SolverFailureError('inaccurate')), EXIT_FAILED, 'prog: failed: inacc'),
    (lambda: _raise(GainRejectedError('unstable')), EXIT_FAILED, 'prog: failed: unstable'),
    (lambda: _raise(KeyboardInterrupt()), EXIT_INTERRUPTED, 'prog: interrupted'),
])
def test_each_outcome_has_its_status_and_one_line(outcome, status: int, line: str | None,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command('prog', outcome) == status
    err = capsys.readouterr().err
    if line is None:
        assert err == ''
    else:
        assert len(err.splitlines()) == 1 and err.startswith(line), err


def test_a_bug_keeps_its_traceback() -> None:
    with pytest.raises(ZeroDivisionError):
        run_command('prog', lambda: 1 // 0)


def test_verbatim_prints_the_error_alone(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command('ros2', lambda: _raise(ConfigError('Node not found')),
                       verbatim=True) == EXIT_USAGE
    assert capsys.readouterr().err == 'Node not found\n'


def _main_returns(path: Path) -> list[str]:
    """Return each ``return`` of ``main()`` that is neither ``run_command(...)`` nor a call."""
    tree = ast.parse(path.read_text())
    mains = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == 'main']
    assert len(mains) == 1, f'{path.name}: one main()'
    bad: list[str] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.Lambda)):
                continue  # the command's body(): its returns are statuses run_command passes on
            if isinstance(child, ast.Return):
                value = child.value
                if not (isinstance(value, ast.Call) and isinstance(value.func, ast.Name)
                        and value.func.id == 'run_command'):
                    bad.append(f'{path.name}:{child.lineno}')
            visit(child)
    visit(mains[0])
    return bad


def test_every_command_returns_through_the_runner() -> None:
    assert len(COMMANDS) >= 6, COMMANDS  # design, analyze, report, identify, param, ros2
    stray = [line for path in COMMANDS for line in _main_returns(path)]
    assert stray == [], f'main() returns without run_command: {stray}'


def _bare_statuses(source: str, name: str) -> list[str]:
    """Return each ``return`` of a bare status number (also as a branch of ``a if c else b``)."""
    bare = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Return) or node.value is None:
            continue
        values = ([node.value.body, node.value.orelse] if isinstance(node.value, ast.IfExp)
                  else [node.value])
        if any(isinstance(value, ast.Constant) and type(value.value) is int
               and value.value in EXIT_CODES for value in values):
            bare.append(f'{name}:{node.lineno}')
    return bare


def test_no_command_returns_a_bare_status_number() -> None:
    """A status is spelled with its name from the table, never as 0, 1, 2 or 130."""
    bare = [line for path in COMMANDS + [ROOT / 'ipc_control' / 'demo' / 'run.py']
            for line in _bare_statuses(path.read_text(), path.name)]
    assert bare == [], f'bare exit status: {bare}'


def test_the_scans_see_a_stray_return(tmp_path: Path) -> None:
    broken = tmp_path / 'broken.py'
    broken.write_text('def main():\n    if x:\n        return 2\n'
                      '    return run_command("p", body)\n')
    assert _main_returns(broken) == ['broken.py:3']
    assert _bare_statuses('def body():\n    return 0 if ok else 1\n', 'b.py') == ['b.py:2']
    assert _bare_statuses('def body():\n    return EXIT_DONE\n', 'b.py') == []


def test_the_documented_table_is_the_table() -> None:
    text = ARCHITECTURE.read_text()
    block = text.split('<!-- exit-codes -->')[1].split('<!-- /exit-codes -->')[0]
    rows = dict(re.findall(r'^\| (\d+) \| (.+) \|$', block, re.MULTILINE))
    assert {int(code): meaning for code, meaning in rows.items()} == EXIT_CODES
