"""The report's closed-loop simulator: shipped limits, and known behaviour of the loop."""
from __future__ import annotations

from pathlib import Path

from ipc_control.design.model import PAPER_K
from ipc_lmi.physical import load_physical_params
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings
import numpy as np
import yaml

CONFIG = Path(__file__).resolve().parent.parent / 'config'
PARAMS = load_physical_params(CONFIG / 'physical.yaml')


def _shipped(node: str) -> dict:
    return yaml.safe_load((CONFIG / f'{node}.yaml').read_text())['/**']['ros__parameters']


def test_defaults_are_the_shipped_node_parameters() -> None:
    plant, controller, loop = _shipped('plant'), _shipped('controller'), LoopSettings()
    assert loop.physics_rate_hz == plant['physics_rate_hz']
    assert loop.control_rate_hz == plant['publish_rate_hz'] == controller['rate_hz']
    assert loop.supply_voltage == plant['supply_voltage']
    assert (loop.v_max, loop.theta_limit, loop.x_limit) == (
        controller['v_max'], controller['theta_limit'], controller['x_limit'])


def test_paper_gain_recovers_and_saturates_at_v_max() -> None:
    with ClosedLoopSimulator(PARAMS) as sim:
        small = sim.run(PAPER_K, [0.0, 0.0, 0.1, 0.0], 10.0)
        large = sim.run(PAPER_K, [0.0, 0.0, 0.4, 0.0], 10.0)
    assert small.recovered() and not small.faulted
    assert np.max(np.abs(small.voltage)) < LoopSettings().v_max
    assert np.isclose(np.max(np.abs(large.voltage)), LoopSettings().v_max)  # clipped to it


def test_tilt_beyond_the_controller_limit_latches_zero_volts() -> None:
    with ClosedLoopSimulator(PARAMS) as sim:
        run = sim.run(PAPER_K, [0.0, 0.0, 0.55, 0.0], 3.0)
    assert run.faulted and not run.recovered()
    assert np.all(run.voltage == 0.0)
