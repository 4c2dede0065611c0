"""
The batch simulator is the pybullet robot's loop: same law, same equations, same integrator.

``ipc_sim.batch_loop`` runs N loops at once in numpy; the sweep and the attraction checks run
their bulk on it. Here it is checked against the one-run pybullet loop
(``ipc_sim.closed_loop.ClosedLoopSimulator``, itself checked against the nodes in
``test_one_loop.py``) on the same runs: perturbed plants, tilted and moving starts,
saturation, one sample of delay or none, the x latch, a fall, and a push on the rod.

Tolerance: the batch integrates pybullet's own scheme (semi-implicit Euler at the physics
rate), so the two differ by round-off only (measured: at most 1.2e-9 in any state entry over
5 s, 8e-9 V; 1.5e-9 with a push). The integrator's own error is five orders larger: the same
runs by Runge-Kutta differ from pybullet by 1e-3 .. 4e-2
(``test_integrator_error_is_far_above_the_tolerance``). ``STATE_TOLERANCE = 1e-6`` sits
between: a batch on another integrator, a parameter 1e-4 off, or a push on the rod that is
not horizontal at its centre of mass (turned by pybullet's one-step-old link transform: 5.5e-3
off in the swinging case of ``PUSHES``) fails it.
"""
from __future__ import annotations

from dataclasses import replace
import math

from ipc_control.design.gain_file import read_gain_file
from ipc_lmi import loop_law
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_sim.batch_loop import BatchPlants, Pushes, simulate
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings
from ipc_sim.motor import Motor
from ipc_sim.robot import Robot
import numpy as np
import pytest

CONFIG = default_config_dir()
PARAMS = load_physical_params(CONFIG / 'physical.yaml')
GAIN = read_gain_file(CONFIG / 'gain.yaml').K
STATE_TOLERANCE = 1.0e-6   # state units (m, m/s, rad, rad/s); see the module docstring
VOLT_TOLERANCE = 1.0e-5    # V: |K| ~ 100 times the state tolerance
SECONDS = 3.0
# (plant factors, start, loop): each through one part of the loop
RUNS = [
    ({}, [0.0, 0.0, 0.3, 0.0], LoopSettings(delay_samples=1)),           # saturates at v_max
    ({'rod_mass': 1.2, 'motor_alpha': 0.8}, [0.1, -0.5, -0.2, 1.0], LoopSettings(delay_samples=1)),
    ({'cart_mass': 0.8, 'rod_half_length': 1.1}, [-0.2, 0.3, 0.1, -0.8], LoopSettings()),
    ({}, [0.0, 0.0, 0.3, 0.0], LoopSettings(x_limit=0.1)),               # the x latch, a fall
]


def _batch(runs: list, **kwargs: object):
    plants = BatchPlants.of([PARAMS.scaled(**factors) for factors, _, _ in runs])
    settings = runs[0][2]
    return simulate(GAIN, plants, np.array([start for _, start, _ in runs]), SECONDS,
                    settings, record=True, **kwargs)


@pytest.mark.parametrize('run', range(len(RUNS)))
def test_batch_matches_pybullet(run: int) -> None:
    factors, start, settings = RUNS[run]
    with ClosedLoopSimulator(PARAMS.scaled(**factors), settings) as sim:
        reference = sim.run(GAIN, start, SECONDS)
    out = _batch([RUNS[run]])
    n = len(reference.voltage)
    assert int(out.samples[0]) == n and bool(out.fell[0]) == reference.fell
    assert bool(out.faulted[0]) == reference.faulted
    # After a fall pybullet's rod stop acts within the last period: compare up to it.
    last = n - 1 if reference.fell else n
    error = np.max(np.abs(out.states[0, :last] - reference.states[:last]))
    assert error <= STATE_TOLERANCE, f'states differ by {error:.3g}'
    assert np.max(np.abs(out.voltage[0, :n] - reference.voltage)) <= VOLT_TOLERANCE


def test_batch_runs_each_row_as_alone() -> None:
    """A run's result does not depend on the batch around it (rows are independent)."""
    runs = [(factors, start, LoopSettings(delay_samples=1)) for factors, start, _ in RUNS]
    together = _batch(runs)
    for row, run in enumerate(runs):
        alone = _batch([run])
        assert np.array_equal(together.states[row], alone.states[0])


def _pushed_loop(gain: np.ndarray, start: list[float], force: float, first: int,
                 steps: int, seconds: float, settings: LoopSettings) -> np.ndarray:
    """Run the loop on pybullet with a push through ``Robot.step`` (the plant's own path)."""
    n = int(seconds * settings.control_rate_hz) + 1
    motor = Motor.from_params(PARAMS, settings.supply_voltage)
    states, pending, latched = [], [0.0] * settings.delay_samples, False
    with Robot(PARAMS, settings.physics_rate_hz) as robot:
        robot.reset(start)
        for i in range(n):
            state = robot.state()
            states.append(state)
            decision = loop_law.cycle(gain, state.tolist(), 0.0, settings.v_max,
                                      settings.theta_limit, settings.x_limit, latched)
            latched = decision.latched
            pending.append(decision.voltage)
            applied = motor.clip(pending.pop(0)).voltage
            for sub in range(settings.substeps()):
                step = i * settings.substeps() + sub
                rod = force if first <= step < first + steps else 0.0
                robot.step(motor.force(applied, robot.cart_velocity()), rod)
    return np.array(states)


# (gain, start, force N, first physics step, steps, seconds): in the loop, 4 N for 0.1 s
# (theta to 0.4 rad, saturating); open loop (0 V, the motor's back-EMF only), 10 N for 0.1 s
# on a rod swinging at -3 rad/s. A push turned by pybullet's one-step-old link transform
# (LINK_FRAME, what Robot.step did before) is 2e-6 and 5.5e-3 off respectively.
PUSHES = [(GAIN, [0.0, 0.0, 0.05, 0.0], 4.0, 300, 100, SECONDS),
          (np.zeros(4), [0.0, 0.0, 0.1, -3.0], 10.0, 0, 100, 0.2)]


@pytest.mark.parametrize('case', range(len(PUSHES)))
def test_push_matches_pybullet(case: int) -> None:
    """A push on the rod's centre of mass: the batch's against pybullet's, same runs."""
    gain, start, force, first, steps, seconds = PUSHES[case]
    settings = LoopSettings(delay_samples=1)
    reference = _pushed_loop(gain, start, force, first, steps, seconds, settings)
    pushes = Pushes(np.array([force]), np.array([first]), np.array([steps]))
    out = simulate(gain, BatchPlants.repeat(PARAMS, 1), np.array([start]), seconds, settings,
                   pushes=pushes, record=True)
    unpushed = simulate(gain, BatchPlants.repeat(PARAMS, 1), np.array([start]), seconds,
                        settings, record=True)
    assert not out.fell[0]
    assert np.max(np.abs(out.states[0] - unpushed.states[0])) > 0.1   # the push mattered
    assert np.max(np.abs(out.states[0] - reference)) <= STATE_TOLERANCE


def test_integrator_error_is_far_above_the_tolerance() -> None:
    """Runge-Kutta at the physics rate converges (1e-9), and sits 1e-3 from pybullet's Euler."""
    euler = _batch(RUNS[:2])
    rk4 = _batch(RUNS[:2], integrator='rk4')
    finer = _batch(RUNS[:2], integrator='rk4', physics_substeps=4)
    assert np.max(np.abs(rk4.states - finer.states)) < 1.0e-8
    assert np.max(np.abs(rk4.states - euler.states)) > 1000.0 * STATE_TOLERANCE
    shifted = simulate(GAIN, BatchPlants.repeat(PARAMS.scaled(rod_mass=1.0 + 1e-4), 1),
                       np.array([RUNS[0][1]]), SECONDS, RUNS[0][2], record=True)
    assert np.max(np.abs(shifted.states[0] - euler.states[0])) > STATE_TOLERANCE


def test_cycle_batch_is_cycle() -> None:
    """The array form of the law gives every voltage and latch of the scalar cycle, bitwise."""
    rng = np.random.default_rng(3)
    states = rng.normal(scale=[0.6, 1.0, 0.4, 2.0], size=(4000, 4))
    states[:20, 2] = 0.5            # exactly at theta_limit: inside
    states[20:40, 0] = -1.0         # exactly at x_limit: inside
    states[40, 2], states[41, 3], states[42, 0] = math.nan, math.inf, -math.inf
    latched = rng.uniform(size=4000) < 0.1
    voltage, after = loop_law.cycle_batch(GAIN, states, 0.05, 10.0, 0.5, 1.0, latched)
    for row in range(len(states)):
        one = loop_law.cycle(GAIN, states[row].tolist(), 0.05, 10.0, 0.5, 1.0,
                             bool(latched[row]))
        assert (voltage[row], bool(after[row])) == (one.voltage, one.latched), row
        assert math.copysign(1.0, voltage[row]) == math.copysign(1.0, one.voltage)


def test_bad_input_is_refused() -> None:
    with pytest.raises(Exception, match='integrator'):
        simulate(GAIN, BatchPlants.repeat(PARAMS, 1), np.zeros((1, 4)), 0.1,
                 integrator='midpoint')
    with pytest.raises(Exception, match='noise'):
        simulate(GAIN, BatchPlants.repeat(PARAMS, 1), np.zeros((1, 4)), 0.1,
                 noise=np.zeros((3, 4, 1)))
    with pytest.raises(Exception, match='whole multiple'):
        simulate(GAIN, BatchPlants.repeat(PARAMS, 1), np.zeros((1, 4)), 0.1,
                 replace(LoopSettings(), physics_rate_hz=1001.0))
