"""
One declaration per node parameter, and the checks that keep its copies true. No ROS in here.

Each node holds one table of :class:`ParameterSpec` (``PARAMETER_TABLE`` in its module): name,
default, type, unit, range, read-only flag and description. The node declares its parameters
from it (the ROS descriptors come from the same entries); two copies of it are checked
against it by ``test/test_params_files.py``:

* the shipped ``config/<node>.yaml``: every key a declared parameter, every declared parameter
  listed, each value of the declared type and equal to the declared default unless its line
  says why not (``# override: <reason>``, :func:`params_file_problems`);
* the parameter table of the node's page in ``docs/`` (a markdown table whose first column is
  ``name``): every parameter named, with its default, type, unit and read-only flag
  (:func:`docs_table_problems`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Any, Iterable, Mapping, Sequence

from ipc_lmi.contract import DEFAULT_EXECUTOR, EXECUTORS
from ipc_lmi.errors import ConfigError
import yaml

BOOL = 'bool'
INTEGER = 'integer'
DOUBLE = 'double'
STRING = 'string'
DOUBLE_ARRAY = 'double_array'
KINDS = (BOOL, INTEGER, DOUBLE, STRING, DOUBLE_ARRAY)
# How a docs table writes each type (the first word of its type cell; an array adds its size).
DOCS_TYPE = {BOOL: 'bool', INTEGER: 'int', DOUBLE: 'double', STRING: 'string',
             DOUBLE_ARRAY: 'double['}
# The marker of a deliberate override in a shipped params file, and of where its values sit.
OVERRIDE_MARKER = '# override:'
PARAMS_KEY = 'ros__parameters'
ANY_NODE_KEY = '/**'


@dataclass(frozen=True)
class ParameterSpec:
    """
    One parameter of a node: what declares it, documents it and ships it.

    ``kind`` is one of ``KINDS`` (the ROS type: ``double_array`` is ``double[]``); ``unit`` is
    how the docs write it ('' for none); ``bounds`` the inclusive (low, high) range of a double
    or integer, None for none; ``description`` the text of its ROS descriptor (with units).
    """

    name: str
    default: Any
    kind: str
    unit: str
    description: str
    read_only: bool = False
    bounds: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None   # the values a string may take, None for any

    def __post_init__(self) -> None:
        """Refuse an entry whose default does not fit its own type and range."""
        if self.kind not in KINDS:
            raise ConfigError(f'{self.name}: unknown kind {self.kind!r} (one of {KINDS})')
        problem = type_problem(self.kind, self.default)
        if problem is not None:
            raise ConfigError(f'{self.name}: default {self.default!r} {problem}')
        if self.bounds is not None:
            if self.kind not in (DOUBLE, INTEGER):
                raise ConfigError(f'{self.name}: a range needs a double or an integer')
            low, high = self.bounds
            if not low <= self.default <= high:
                raise ConfigError(f'{self.name}: default {self.default!r} outside [{low}, {high}]')
        if self.choices is not None:
            # Checked once, at declaration (``declare_spec``): a live choice would need the
            # same check on every set, which no parameter needs yet.
            if self.kind != STRING or not self.read_only:
                raise ConfigError(f'{self.name}: choices need a read-only string')
            if (problem := self.choice_problem(self.default)) is not None:
                raise ConfigError(f'{self.name}: default {problem}')

    def choice_problem(self, value: Any) -> str | None:
        """Return why ``value`` is not one of ``choices``; None if it is (or any is allowed)."""
        if self.choices is None or value in self.choices:
            return None
        shown = value if len(str(value)) <= 40 else f'{str(value)[:40]}...'
        return f'{shown!r} is not one of {", ".join(self.choices)}'

    def descriptor_args(self) -> dict[str, Any]:
        """Return the keyword arguments of ``parameter_services.descriptor`` for this entry."""
        description = self.description
        if self.choices is not None:
            description += f' (one of: {", ".join(self.choices)})'
        args: dict[str, Any] = {'description': description, 'read_only': self.read_only}
        if self.bounds is not None:
            key = 'float_range' if self.kind == DOUBLE else 'integer_range'
            args[key] = self.bounds
        return args


def parameter_table(specs: Iterable[ParameterSpec]) -> dict[str, ParameterSpec]:
    """Return the specs by name, in declaration order; a name declared twice is refused."""
    table: dict[str, ParameterSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ConfigError(f'parameter {spec.name} is declared twice')
        table[spec.name] = spec
    return table


def defaults(table: Mapping[str, ParameterSpec]) -> dict[str, Any]:
    """Return every parameter's default by name."""
    return {name: spec.default for name, spec in table.items()}


def type_problem(kind: str, value: Any) -> str | None:
    """Return why ``value`` is not a value of the ROS type ``kind``; None if it is."""
    if kind == BOOL:
        good = isinstance(value, bool)
    elif kind == INTEGER:
        good = isinstance(value, int) and not isinstance(value, bool)
    elif kind == DOUBLE:
        good = isinstance(value, float)
    elif kind == STRING:
        good = isinstance(value, str)
    else:
        good = isinstance(value, list) and all(isinstance(v, float) for v in value)
    return None if good else f'is not a {kind} (doubles need a decimal point, e.g. 1.0)'


def same_value(value: Any, default: Any) -> bool:
    """Tell whether two parameter values are equal (doubles exactly, NaN equal to NaN)."""
    if isinstance(value, float) and isinstance(default, float):
        return value == default or (math.isnan(value) and math.isnan(default))
    if isinstance(value, list) and isinstance(default, list):
        return len(value) == len(default) and all(map(same_value, value, default))
    return type(value) is type(default) and value == default


# -- the shipped params file ----------------------------------------------------------------
_KEY_LINE = re.compile(r'^\s+(\w+)\s*:')


def override_reasons(text: str) -> dict[str, str]:
    """Return the parameters whose line in a params file is marked ``# override: <reason>``."""
    reasons = {}
    for line in text.splitlines():
        match = _KEY_LINE.match(line)
        if match is not None and OVERRIDE_MARKER in line:
            reasons[match.group(1)] = line.split(OVERRIDE_MARKER, 1)[1].strip()
    return reasons


def params_file_problems(text: str, table: Mapping[str, ParameterSpec]) -> list[str]:
    """
    Return one line per way a shipped params file disagrees with the node's table.

    The file holds one ``/**: ros__parameters:`` mapping (it applies under any name); each key
    must be declared, of its type, and equal to its default unless its line carries
    ``# override: <reason>`` (with a reason; a marked value equal to the default is a stale
    marker); each declared parameter must be listed.
    """
    document = yaml.safe_load(text)
    if not isinstance(document, dict) or list(document) != [ANY_NODE_KEY] or not isinstance(
            document[ANY_NODE_KEY], dict) or not isinstance(
                document[ANY_NODE_KEY].get(PARAMS_KEY), dict):
        return [f'the file must hold one {ANY_NODE_KEY!r}: {{{PARAMS_KEY}: ...}} mapping']
    values = document[ANY_NODE_KEY][PARAMS_KEY]
    reasons = override_reasons(text)
    problems = []
    for name, value in values.items():
        spec = table.get(name)
        if spec is None:
            problems.append(f'{name}: not a declared parameter')
            continue
        problem = type_problem(spec.kind, value)
        if problem is not None and not (value == [] and spec.kind == DOUBLE_ARRAY):
            problems.append(f'{name}: {value!r} {problem}')
        reason = reasons.get(name)
        if same_value(value, spec.default):
            if reason is not None:
                problems.append(f'{name}: marked as an override but equals the default '
                                f'{spec.default!r}')
        elif reason is None:
            problems.append(f'{name}: {value!r} differs from the declared default '
                            f'{spec.default!r}; set the default, or mark the line '
                            f"'{OVERRIDE_MARKER} <reason>'")
        elif not reason:
            problems.append(f'{name}: override without a reason')
    problems += [f'{name}: declared but not in the file' for name in table if name not in values]
    return problems


# -- the docs' parameter tables -------------------------------------------------------------
def markdown_tables(text: str) -> list[list[list[str]]]:
    """Return every markdown table of ``text`` as rows of stripped cells (header first)."""
    tables: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*text.splitlines(), '']:
        stripped = line.strip()
        if stripped.startswith('|') and stripped.endswith('|') and len(stripped) > 1:
            cells = [cell.strip() for cell in re.split(r'(?<!\\)\|', stripped[1:-1])]
            if not all(set(cell) <= set('-: ') for cell in cells):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def parameter_rows(text: str, first: str) -> dict[str, list[str]]:
    """
    Return the rows of the markdown parameter table whose first row names ``first``.

    Keyed by parameter name; a row naming several (`` `a`, `b` ``) stands for each. Columns
    as in the header: name, type (with unit), default, then anything.
    """
    for table in markdown_tables(text):
        header, *rows = table
        if header[0] != 'name' or not rows or first not in re.findall(r'`(\w+)`', rows[0][0]):
            continue
        found = {}
        for row in rows:
            for name in re.findall(r'`(\w+)`', row[0]):
                found[name] = row
        return found
    return {}


def docs_default(cell: str) -> Any:
    """Return the value a docs default cell gives (``'' = share ...`` -> '', `` `[0, 1]` ``)."""
    text = cell.replace('`', '').split(' = ', 1)[0].strip()
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _docs_equal(value: Any, default: Any) -> bool:
    if isinstance(default, list):
        return isinstance(value, list) and len(value) == len(default) and all(
            _docs_equal(v, d) for v, d in zip(value, default))
    if isinstance(default, float):
        return (isinstance(value, (int, float)) and not isinstance(value, bool)
                and float(value) == default)
    return value == default


def docs_table_problems(text: str, table: Mapping[str, ParameterSpec],
                        others: Sequence[str] = ()) -> list[str]:
    """
    Return one line per way a page's parameter table disagrees with the node's table.

    The docs table is the one whose first row names the first declared parameter; each
    declared parameter must have a row with its default (third column), its type and unit
    (second column: ``double, Hz``) and "read-only" in the row exactly when it is. ``others``
    are rows allowed beyond the table (rclpy's own parameters, e.g. ``use_sim_time``).
    """
    first = next(iter(table))
    rows = parameter_rows(text, first)
    if not rows:
        return [f'no parameter table (a markdown table starting with `{first}`)']
    problems = [f'{name}: documented but not declared' for name in rows
                if name not in table and name not in others]
    for name, spec in table.items():
        row = rows.get(name)
        if row is None:
            problems.append(f'{name}: declared but not documented')
            continue
        if len(row) < 3:
            problems.append(f'{name}: the row needs name, type, default columns')
            continue
        kind, default = row[1].replace('`', ''), docs_default(row[2])
        if not kind.startswith(DOCS_TYPE[spec.kind]):
            problems.append(f'{name}: type {row[1]!r}, declared {DOCS_TYPE[spec.kind]}')
        if spec.unit and spec.unit not in kind:
            problems.append(f'{name}: type cell {row[1]!r} does not give the unit {spec.unit}')
        if not _docs_equal(default, spec.default):
            problems.append(f'{name}: documented default {row[2]!r}, declared '
                            f'{spec.default!r}')
        if ('read-only' in ' '.join(row[1:])) != spec.read_only:
            problems.append(f'{name}: the row must say "read-only" exactly when it is '
                            f'(declared read_only={spec.read_only})')
    return problems


# The one entry the controller, the plant and the gain service share: which executor runs the
# node's callbacks (ipc_lmi/ros/runner.py ``make_executor``; docs/controller.md, "Executors").
EXECUTOR_SPEC = ParameterSpec(
    'executor', DEFAULT_EXECUTOR, STRING, '',
    'how the node runs its callbacks, from its main thread: events = '
    'rclpy.experimental.EventsExecutor, single_threaded = rclpy SingleThreadedExecutor',
    read_only=True, choices=EXECUTORS)
