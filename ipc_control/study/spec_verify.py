"""
The spec design's verifier: each candidate gain on the nonlinear pybullet robot, real loop.

``robot_verifier`` opens a robot and yields a ``verify(K)`` callable; ``spec_search``
(``design.spec``) takes the factory (e.g. ``functools.partial(robot_verifier, params, spec,
rate_hz)``), so each candidate opens its own robot wherever it runs. ``verify`` runs the
tilt recovery and the cart step of the specification on ``ipc_sim.closed_loop`` (physics at
1 kHz, state sampled and V = K (x - x_ref) computed at the control rate, held,
``delay_samples`` periods of delay, saturated to the supply; the controller's safety limits).
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

from ipc_control.design.spec import Run, Specification, Verifier
from ipc_lmi.physical import PhysicalParams
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings, Trajectory
import numpy as np


def spec_loop(spec: Specification, rate_hz: float = 200.0) -> LoopSettings:
    """Return the loop a spec is verified on: its supply, its delay, the shipped limits."""
    return LoopSettings(control_rate_hz=rate_hz, supply_voltage=spec.supply_voltage,
                        v_max=spec.supply_voltage, delay_samples=spec.delay_samples)


def describe_loop(loop: LoopSettings) -> str:
    """Return one line naming the loop a verification ran on."""
    return (f'nonlinear pybullet robot, physics {loop.physics_rate_hz:g} Hz, control '
            f'{loop.control_rate_hz:g} Hz, zero-order hold, {loop.delay_samples} sample(s) of '
            f'delay, saturation at {loop.v_max:g} V within the {loop.supply_voltage:g} V supply, '
            f'safety limits |theta| {loop.theta_limit:g} rad, |x| {loop.x_limit:g} m')


def _run(trajectory: Trajectory) -> Run:
    return Run(trajectory.t, trajectory.states[:, 0], trajectory.states[:, 2],
               trajectory.voltage, trajectory.fell or trajectory.faulted)


@contextmanager
def robot_verifier(params: PhysicalParams, spec: Specification,
                   rate_hz: float = 200.0) -> Iterator[Verifier]:
    """Yield ``verify(K) -> (tilt recovery, cart step)`` on one reused pybullet robot."""
    with ClosedLoopSimulator(params, spec_loop(spec, rate_hz)) as simulator:
        def verify(gain: np.ndarray) -> tuple[Run, Run]:
            tilt = simulator.run(gain, [0.0, 0.0, spec.tilt_rad, 0.0], spec.duration_s)
            cart = simulator.run(gain, np.zeros(4), spec.duration_s, x_ref=spec.step_m)
            return _run(tilt), _run(cart)

        yield verify
