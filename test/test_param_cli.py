"""The `param` tool: values parsed as `ros2 param set` parses them; refusals reported."""
from __future__ import annotations

from ipc_control.cli.param import parse_value
from node_process import run_executable
import pytest

START_TIMEOUT = 60.0


@pytest.mark.parametrize('text, value', [
    ('1.0', 1.0), ('1', 1), ('true', True), ('abc', 'abc'),
    ('[400.0, 1.0, 2000.0, 1.0]', [400.0, 1.0, 2000.0, 1.0])])
def test_values_parse_as_yaml_like_ros2(text: str, value: object) -> None:
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize('text', ['[1.0, 2', '[1, 2.0]', '{a: 1}', ''])
def test_unusable_values_are_refused(text: str) -> None:
    with pytest.raises(ValueError):
        parse_value(text)


@pytest.mark.ros
def test_set_get_against_a_running_gain_service(start_node) -> None:
    service = start_node('gain_service')
    assert service.wait_for_output('initial design', START_TIMEOUT), service.output()
    ok = run_executable('param', ['set', '/gain_service', 'q', '[400.0, 1.0, 2000.0, 1.0]'])
    assert ok.returncode == 0 and 'Set parameter successful' in ok.stdout, ok.stderr
    got = run_executable('param', ['get', '/gain_service', 'q'])
    assert got.returncode == 0 and '[400.0, 1.0, 2000.0, 1.0]' in got.stdout
    refused = run_executable('param', ['set', '/gain_service', 'r', '0.0'])
    assert refused.returncode == 1
    assert 'Setting parameter failed' in refused.stderr and 'r out of range' in refused.stderr
    assert 'Traceback' not in refused.stderr
    missing = run_executable('param', ['--timeout', '2', 'get', '/no_such_node', 'q'])
    assert missing.returncode == 1 and 'Node not found' in missing.stderr
