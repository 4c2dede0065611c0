"""
One source of truth per node: its PARAMETER_TABLE, the shipped params file and the docs agree.

For the controller, the gain service and the plant: every key of ``config/<node>.yaml`` is a
declared parameter of the declared type whose value is the declared default, unless its line
is marked ``# override: <reason>``; every declared parameter is in the node's files; and the
parameter table of the node's docs page names every declared parameter with its default, type,
unit and read-only flag. A parameter shared by several nodes (the gain policy of the controller
and the gain service) is declared from one entry and set in one shared file
(``config/gain_policy.yaml``) only: each node's own file must not list it, so each figure
appears once in the shipped config. The checkers (``ipc_lmi/parameters.py`` and
``node_files_problems`` here) are also run on small files that break each rule, so a checker
that finds nothing fails here instead of passing silently.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

from ipc_control.design.gain_check import GAIN_POLICY_PARAMETERS
from ipc_control.nodes import controller, gain_service
from ipc_lmi.errors import ConfigError
from ipc_lmi.parameters import (
    ANY_NODE_KEY, docs_table_problems, DOUBLE, parameter_table, ParameterSpec,
    params_file_problems, PARAMS_KEY, STRING)
from ipc_lmi.ros.parameter_services import ROS_TYPES, spec_descriptor
from ipc_sim.plant import parameters as plant
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
# Shared params files -> the parameters they set, for every node that loads them.
GAIN_POLICY_FILE = 'config/gain_policy.yaml'
SHARED_FILES: dict[str, Mapping[str, ParameterSpec]] = {
    GAIN_POLICY_FILE: parameter_table(GAIN_POLICY_PARAMETERS),
}
# node -> (its table, its own shipped params file, the shared files it loads too, docs page,
# rows of rclpy's own parameters there)
NODES: dict[str, tuple[Mapping[str, ParameterSpec], str, tuple[str, ...], str,
                       tuple[str, ...]]] = {
    'controller': (controller.PARAMETER_TABLE, 'config/controller.yaml', (GAIN_POLICY_FILE,),
                   'docs/controller.md', ('use_sim_time',)),
    'gain_service': (gain_service.PARAMETER_TABLE, 'config/gain_service.yaml',
                     (GAIN_POLICY_FILE,), 'docs/controller.md', ()),
    'plant': (plant.PARAMETER_TABLE, 'config/plant.yaml', (), 'docs/plant.md', ()),
}


def node_files_problems(table: Mapping[str, ParameterSpec], own: str,
                        shared: Mapping[str, str],
                        shared_tables: Mapping[str, Mapping[str, ParameterSpec]]) -> list[str]:
    """
    Return one line per way a node's params files disagree with its table.

    ``own`` is the text of the node's own file, ``shared`` the texts of the shared files it
    loads (by name). Each shared file's parameters must be declared by the node from the very
    same entries, and set in that file only: the own file holds the rest, with the checks of
    ``params_file_problems`` on each file.
    """
    problems = []
    elsewhere: dict[str, str] = {}
    for name, text in shared.items():
        for parameter, spec in shared_tables[name].items():
            if table.get(parameter) is not spec:
                problems.append(f'{parameter}: set in the shared {name}, but the node does not '
                                'declare it from the shared entry')
            elsewhere[parameter] = name
        problems += [f'{name}: {line}'
                     for line in params_file_problems(text, shared_tables[name])]
    try:
        values = dict(yaml.safe_load(own)[ANY_NODE_KEY][PARAMS_KEY])
    except (TypeError, KeyError, ValueError):
        values = {}   # a malformed file: params_file_problems below says so
    problems += [f'{parameter}: belongs in {elsewhere[parameter]} only (shared by the nodes '
                 'that load it); remove it here' for parameter in values
                 if parameter in elsewhere]
    own_table = {name: spec for name, spec in table.items() if name not in elsewhere}
    problems += [line for line in params_file_problems(own, own_table)
                 if line.split(':', 1)[0] not in elsewhere]
    return problems


@pytest.mark.parametrize('name', sorted(NODES))
def test_shipped_params_file_sets_the_declared_defaults(name: str) -> None:
    table, shipped, shared, _, _ = NODES[name]
    problems = node_files_problems(
        table, (ROOT / shipped).read_text(), {f: (ROOT / f).read_text() for f in shared},
        SHARED_FILES)
    assert not problems, f'{shipped} (with {", ".join(shared) or "no shared file"}):\n' + (
        '\n'.join(problems))


def test_the_gain_policy_is_one_set_of_entries_in_one_file() -> None:
    """The controller and the gain service declare the policy from the same specs (issue)."""
    for spec in GAIN_POLICY_PARAMETERS:
        assert controller.PARAMETER_TABLE[spec.name] is spec
        assert gain_service.PARAMETER_TABLE[spec.name] is spec
    assert set(SHARED_FILES[GAIN_POLICY_FILE]) == {s.name for s in GAIN_POLICY_PARAMETERS}


def test_every_shipped_params_file_is_checked() -> None:
    """A params file under config/ that no node's entry names would drift unseen."""
    shipped = {str(path.relative_to(ROOT)) for path in (ROOT / 'config').glob('*.yaml')
               if PARAMS_KEY in path.read_text()}
    checked = {own for _, own, _, _, _ in NODES.values()} | set(SHARED_FILES)
    assert shipped == checked


@pytest.mark.parametrize('name', sorted(NODES))
def test_docs_table_names_every_parameter_with_its_default(name: str) -> None:
    table, _, _, page, others = NODES[name]
    problems = docs_table_problems((ROOT / page).read_text(), table, others)
    assert not problems, f'{page}, parameters of {name}:\n' + '\n'.join(problems)


def test_the_safety_defaults_are_what_the_docs_promise() -> None:
    """0 V within 20 ms of the last state: stale_timeout 10 ms, checked every third of it."""
    stale = controller.PARAMETER_TABLE['stale_timeout'].default
    assert stale == 0.010
    assert stale + stale / controller.FAILSAFE_CHECKS_PER_TIMEOUT < 0.020
    # Persistence is off unless asked for.
    assert gain_service.PARAMETER_TABLE['persist_file'].default == ''


def test_every_table_entry_gives_its_ros_descriptor() -> None:
    for table in (plant.PARAMETER_TABLE, controller.PARAMETER_TABLE,
                  gain_service.PARAMETER_TABLE):
        for name, spec in table.items():
            descriptor = spec_descriptor(spec)
            assert descriptor.read_only == spec.read_only, name
            # A choice list is named in the description (the one place `ros2 param describe`
            # shows it), after the entry's own words.
            assert descriptor.description.startswith(spec.description), name
            if spec.choices is not None:
                assert descriptor.description.endswith(
                    f'(one of: {", ".join(spec.choices)})'), name
            else:
                assert descriptor.description == spec.description, name
            assert descriptor.type == ROS_TYPES[spec.kind], name


# -- the checkers break on what they must find ---------------------------------------------
TABLE = parameter_table((
    ParameterSpec('rate_hz', 200.0, DOUBLE, 'Hz', 'loop rate (Hz)', read_only=True,
                  bounds=(1.0, 1000.0)),
    ParameterSpec('stale_timeout', 0.01, DOUBLE, 's', 'state age (s)', read_only=True),
    ParameterSpec('node', 'plant', STRING, '', 'a name'),
))
GOOD_FILE = """/**:
  ros__parameters:
    rate_hz: 200.0
    stale_timeout: 0.01   # a comment
    node: plant
"""


def _file(**lines: str) -> str:
    text = GOOD_FILE
    for key, line in lines.items():
        text = '\n'.join(line if row.strip().startswith(f'{key}:') else row
                         for row in text.splitlines()) + '\n'
    return text


@pytest.mark.parametrize('lines, expected', [
    ({}, None),
    ({'stale_timeout': '    stale_timeout: 0.1'}, 'differs from the declared default 0.01'),
    ({'stale_timeout': '    stale_timeout: 0.1  # override: a slower test rig'}, None),
    ({'stale_timeout': '    stale_timeout: 0.1  # override:'}, 'override without a reason'),
    ({'stale_timeout': '    stale_timeout: 0.01  # override: why'}, 'equals the default'),
    ({'rate_hz': '    rate_hz: 200'}, 'is not a double'),
    ({'node': '    nodes: plant'}, 'nodes: not a declared parameter'),
    ({'node': ''}, 'node: declared but not in the file'),
])
def test_params_file_checker_finds_each_kind_of_drift(lines: dict[str, str],
                                                      expected: str | None) -> None:
    problems = params_file_problems(_file(**lines), TABLE)
    if expected is None:
        assert problems == []
    else:
        assert any(expected in problem for problem in problems), problems


def test_params_file_checker_wants_one_any_node_mapping() -> None:
    assert params_file_problems('/controller:\n  ros__parameters: {}\n', TABLE)


SHARED_TABLE = parameter_table([TABLE['stale_timeout']])
SHARED_GOOD = '/**:\n  ros__parameters:\n    stale_timeout: 0.01\n'
OWN_GOOD = '/**:\n  ros__parameters:\n    rate_hz: 200.0\n    node: plant\n'


@pytest.mark.parametrize('own, shared, table, expected', [
    (OWN_GOOD, SHARED_GOOD, TABLE, None),
    (GOOD_FILE, SHARED_GOOD, TABLE, 'stale_timeout: belongs in shared.yaml only'),
    (OWN_GOOD, SHARED_GOOD.replace('0.01', '0.1'), TABLE,
     'shared.yaml: stale_timeout: 0.1 differs from the declared default 0.01'),
    (OWN_GOOD, '/**:\n  ros__parameters: {}\n', TABLE,
     'shared.yaml: stale_timeout: declared but not in the file'),
    (OWN_GOOD.replace('    node: plant\n', ''), SHARED_GOOD, TABLE,
     'node: declared but not in the file'),
    (OWN_GOOD, SHARED_GOOD, parameter_table([
        TABLE['rate_hz'], TABLE['node'], ParameterSpec(
            'stale_timeout', 0.01, DOUBLE, 's', 'a copy of the shared entry', read_only=True)]),
     'does not declare it from the shared entry'),
])
def test_shared_file_checker_finds_each_kind_of_drift(own: str, shared: str,
                                                      table: Mapping[str, ParameterSpec],
                                                      expected: str | None) -> None:
    problems = node_files_problems(table, own, {'shared.yaml': shared},
                                   {'shared.yaml': SHARED_TABLE})
    if expected is None:
        assert problems == []
    else:
        assert any(expected in problem for problem in problems), problems


GOOD_DOCS = """Some text.

| name | type, unit | default | |
|---|---|---|---|
| `rate_hz` | double, Hz | 200.0 | read-only, 1..1000 |
| `stale_timeout` | double, s | 0.010 | read-only |
| `node` | string | `plant` | live |
"""


@pytest.mark.parametrize('old, new, expected', [
    ('', '', None),
    ('| 0.010 |', '| 0.1 |', "stale_timeout: documented default '0.1'"),
    ('| `node` | string | `plant` | live |\n', '', 'node: declared but not documented'),
    ('double, Hz', 'double', 'does not give the unit Hz'),
    ('double, Hz', 'int, Hz', "rate_hz: type 'int, Hz'"),
    ('| live |', '| read-only |', 'node: the row must say "read-only"'),
    ('| `node` |', '| `node`, `extra` |', 'extra: documented but not declared'),
])
def test_docs_checker_finds_each_kind_of_drift(old: str, new: str, expected: str | None) -> None:
    problems = docs_table_problems(GOOD_DOCS.replace(old, new) if old else GOOD_DOCS, TABLE)
    if expected is None:
        assert problems == []
    else:
        assert any(expected in problem for problem in problems), problems


def test_a_table_refuses_a_default_that_does_not_fit() -> None:
    with pytest.raises(ConfigError, match='not a double'):
        ParameterSpec('rate_hz', 200, DOUBLE, 'Hz', 'loop rate')
    with pytest.raises(ConfigError, match='outside'):
        ParameterSpec('rate_hz', 0.5, DOUBLE, 'Hz', 'loop rate', bounds=(1.0, 2.0))
    with pytest.raises(ConfigError, match='twice'):
        parameter_table([TABLE['node'], TABLE['node']])
