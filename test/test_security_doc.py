"""docs/security.md lists every parameter another node can set at run time (issue 21)."""
from __future__ import annotations

from pathlib import Path
import re

from ipc_control.loop.controller_parameters import PARAMETER_TABLE as CONTROLLER
from ipc_control.nodes.gain_service import PARAMETER_TABLE as GAIN_SERVICE
from ipc_lmi.parameters import ParameterSpec
from ipc_lmi.ros.parameter_services import START_UP_ONLY
from ipc_sim.plant.parameters import PARAMETER_TABLE as PLANT

DOC = Path(__file__).resolve().parent.parent / 'docs' / 'security.md'
TABLES: dict[str, dict[str, ParameterSpec]] = {
    'controller': CONTROLLER, 'gain_service': GAIN_SERVICE, 'plant': PLANT}


def documented() -> dict[str, set[str]]:
    text = DOC.read_text()
    table = text.split('<!-- live-parameters -->')[1].split('<!-- /live-parameters -->')[0]
    rows: dict[str, set[str]] = {}
    for line in table.strip().splitlines()[2:]:     # after the header and its rule
        cells = [cell.strip() for cell in line.strip('|').split('|')]
        if len(cells) == 4:
            rows.setdefault(cells[0], set()).update(re.findall(r'`([a-z_0-9]+)`', cells[1]))
    return rows


def test_the_table_lists_exactly_the_live_parameters_of_each_node() -> None:
    rows = documented()
    for node, table in TABLES.items():
        live = {spec.name for spec in table.values() if not spec.read_only}
        assert rows.get(node, set()) == live, (node, live ^ rows.get(node, set()))
    assert set(rows) == set(TABLES)


def test_rclpy_parameters_refused_at_run_time_are_documented() -> None:
    assert all(f'`{name}`' in DOC.read_text() for name in START_UP_ONLY)
