"""Every number a command line takes is checked by argparse: a bad one is a usage error (2)."""
from __future__ import annotations

import argparse
import ast
import os
from pathlib import Path
import subprocess
import sys

from ipc_control.cli import analyze, identify, param
from ipc_lmi.arguments import finite_float, non_negative_float, positive_float, positive_int
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize('convert, text, expected', [
    (finite_float, '-1.5', -1.5), (finite_float, '0', 0.0), (positive_float, '1e-3', 1e-3),
    (non_negative_float, '0', 0.0), (positive_int, '3', 3)])
def test_good_numbers_convert(convert, text: str, expected: float) -> None:
    assert convert(text) == expected


@pytest.mark.parametrize('convert, text', [
    (finite_float, 'nan'), (finite_float, 'inf'), (finite_float, '-inf'), (finite_float, 'x'),
    (positive_float, '0'), (positive_float, '-1'), (positive_float, 'nan'),
    (non_negative_float, '-1e-9'), (positive_int, '0'), (positive_int, '-2'),
    (positive_int, '1.5'), (positive_int, 'nan')])
def test_bad_numbers_are_refused(convert, text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text).replace('.', r'\.')):
        convert(text)


@pytest.mark.parametrize('parse, argv', [
    (lambda argv: analyze._parser().parse_args(argv), ['bag', '--x-ref', 'nan']),
    (lambda argv: analyze._parser().parse_args(argv), ['bag', '--x-ref', 'inf']),
    (param.parse_args, ['--timeout', '-1', 'list', 'controller']),
    (param.parse_args, ['--timeout', 'nan', 'list', 'controller']),
    (identify.main, ['--tolerance', '0']),
    (identify.main, ['--physics-rate', '-100']),
])
def test_package_clis_refuse_bad_numbers(parse, argv: list[str],
                                         capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        parse(argv)
    assert exit_info.value.code == 2
    assert 'must be' in capsys.readouterr().err


def test_package_clis_accept_good_numbers() -> None:
    assert analyze._parser().parse_args(['bag', '--x-ref', '-0.2']).x_ref == -0.2
    assert param.parse_args(['--timeout', '2.5', 'list', 'controller']).timeout == 2.5


BENCH_ARGUMENTS = [('bench_robustness', '--samples', '0'), ('bench_controller', '--seconds', '-1'),
                   ('bench_gain_latency', '--changes', '0'), ('bench_bag', '--minutes', '-5'),
                   ('bench_lmi', '--solves', 'nan'), ('bench_plant', '--seconds', 'inf')]


@pytest.mark.ros
def test_benchmarks_refuse_bad_numbers() -> None:
    """Each benchmark's command line stops with a usage error before it measures anything."""
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    runs = {(name, flag): subprocess.Popen(
        [sys.executable, '-m', f'bench.{name}', flag, value], cwd=ROOT, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, flag, value in BENCH_ARGUMENTS}
    for (name, flag), proc in runs.items():
        try:
            _, err = proc.communicate(timeout=120)
        finally:
            proc.kill()
        assert proc.returncode == 2, (name, err)
        assert f'error: argument {flag}: ' in err, (name, err)


def test_no_command_line_number_goes_unchecked() -> None:
    """A bare ``type=float`` takes nan and -1; ``type=int`` is fine only with ``choices``."""
    unchecked = []
    for folder in ('ipc_lmi', 'ipc_sim', 'ipc_control', 'bench'):
        for path in (ROOT / folder).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text())):
                if not (isinstance(node, ast.Call) and getattr(node.func, 'attr', '')
                        == 'add_argument'):
                    continue
                kwargs = {k.arg: k.value for k in node.keywords}
                kind = getattr(kwargs.get('type'), 'id', None)
                if kind == 'float' or (kind == 'int' and 'choices' not in kwargs):
                    unchecked.append(f'{path.relative_to(ROOT)}:{node.lineno}')
    assert not unchecked, f'use ipc_lmi.arguments converters: {unchecked}'
