"""The pybullet robot alone: URDF, sign convention, frictionless physics, the paper's model."""
from __future__ import annotations

import math
from pathlib import Path
import re
from typing import Iterator
import xml.etree.ElementTree as ElementTree

from ipc_control.design.model import linearise, PAPER_A, PAPER_B
from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import load_physical_params, PhysicalParams
from ipc_sim.identify import (
    fit_growth_rate, identify_linear_model, open_loop_fall, open_loop_growth_rate, relative_errors,
    unstable_pole)
from ipc_sim.robot import Robot
from ipc_sim.robot_description import (
    axle_mass, build_urdf, cart_body_mass, main as description_main, rod_inertia_about_com,
    WHEEL_JOINTS, WHEEL_RADIUS)
from node_process import run_executable
import numpy as np
import pybullet
import pytest

ROOT = Path(__file__).resolve().parent.parent
PHYSICAL = ROOT / 'config' / 'physical.yaml'
PARAMS = load_physical_params(PHYSICAL)
SHIPPED_URDF = ROOT / 'urdf' / 'ipc_robot.urdf'
PAPER_POLE = 5.10           # 1/s, the design notes' two decimals (the paper's A gives 5.1008)
# identify's defaults: 2 % per entry, 5 % on the growth rate. Measured: entries 0.035 % off
# the paper (its A printed to two decimals: 0.005 / 15.14 = 3e-4), growth 0.2 % (the fit
# of log|theta| up to 0.1 rad sees the nonlinearity and the stable modes).
ENTRY_TOLERANCE = 0.02
GROWTH_TOLERANCE = 0.05
# identify prints A to 4 decimals (half a unit: 5e-5); the finite differences give the
# acceleration rows exactly (3.6e-11 off linearise() for A[1, 1]).
PRINTED_ENTRY_TOLERANCE = 1e-4


@pytest.fixture
def robot() -> Iterator[Robot]:
    with Robot(PARAMS) as sim:
        yield sim


def _accelerations(robot: Robot, state: list[float], cart_force: float = 0.0,
                   rod_force: float = 0.0) -> np.ndarray:
    """(xddot, thetaddot) over one physics step from ``state``."""
    robot.reset(state)
    robot.step(cart_force, rod_force)
    after = robot.state()
    return (after[[1, 3]] - np.array(state)[[1, 3]]) / robot.time_step


def _energy(params: PhysicalParams, state: np.ndarray) -> float:
    """Kinetic plus potential energy of cart and uniform rod (J), potential 0 at the pivot."""
    _, xdot, theta, thetadot = state
    m, half = params.rod_mass, params.rod_half_length
    total = params.cart_mass + m
    kinetic = (0.5 * total * xdot ** 2 + m * half * xdot * thetadot * math.cos(theta)
               + 0.5 * params.rod_inertia_about_pivot * thetadot ** 2)
    return kinetic + m * params.gravity * half * math.cos(theta)


# -- URDF -------------------------------------------------------------------------------------
def test_shipped_urdf_is_the_one_generated_from_config_physical_yaml() -> None:
    assert SHIPPED_URDF.read_text() == build_urdf(PARAMS), (
        'urdf/ipc_robot.urdf is stale: run '
        'python -m ipc_sim.robot_description config/physical.yaml urdf/ipc_robot.urdf')


def test_description_command_writes_the_urdf(tmp_path: Path) -> None:
    out = tmp_path / 'robot.urdf'
    assert description_main([str(ROOT / 'config' / 'physical.yaml'), str(out)]) == 0
    assert out.read_text() == build_urdf(PARAMS)
    assert description_main([str(tmp_path / 'missing.yaml'), str(out)]) == 1


def test_urdf_joints_and_masses_come_from_the_physical_parameters() -> None:
    root = ElementTree.fromstring(build_urdf(PARAMS))
    joints = {j.get('name'): j for j in root.iter('joint')}
    assert joints['cart_joint'].get('type') == 'prismatic'
    assert joints['cart_joint'].find('axis').get('xyz') == '1 0 0'
    assert joints['pendulum_joint'].get('type') == 'revolute'
    assert joints['pendulum_joint'].find('axis').get('xyz') == '0 1 0'
    for name in WHEEL_JOINTS:
        mimic = joints[name].find('mimic')
        assert mimic.get('joint') == 'cart_joint'
        assert float(mimic.get('multiplier')) == pytest.approx(1.0 / WHEEL_RADIUS)
    links = {link.get('name'): link for link in root.iter('link')}
    rod = links['rod'].find('inertial')
    assert float(rod.find('mass').get('value')) == pytest.approx(PARAMS.rod_mass)
    assert float(rod.find('origin').get('xyz').split()[2]) == pytest.approx(
        PARAMS.rod_half_length)
    assert float(rod.find('inertia').get('iyy')) == pytest.approx(
        PARAMS.rod_mass * (2.0 * PARAMS.rod_half_length) ** 2 / 12.0)
    assert not list(root.iter('collision'))
    assert cart_body_mass(PARAMS) + len(WHEEL_JOINTS) * axle_mass(PARAMS) == pytest.approx(
        PARAMS.cart_mass)


def test_urdf_follows_other_physical_parameters() -> None:
    heavier = PARAMS.scaled(rod_mass=2.0, rod_half_length=1.5)
    root = ElementTree.fromstring(build_urdf(heavier))
    rod = next(link for link in root.iter('link') if link.get('name') == 'rod')
    assert float(rod.find('inertial/mass').get('value')) == pytest.approx(2.0 * PARAMS.rod_mass)
    assert float(rod.find('inertial/inertia').get('iyy')) == pytest.approx(
        rod_inertia_about_com(heavier))


def test_pybullet_keeps_the_inertias_of_the_file(robot: Robot) -> None:
    body, client = robot._body, robot._client
    links = pybullet.getNumJoints(body, physicsClientId=client)
    masses = [pybullet.getDynamicsInfo(body, j, physicsClientId=client)[0] for j in range(links)]
    assert sum(masses) == pytest.approx(PARAMS.cart_mass + PARAMS.rod_mass)
    rod_inertia = pybullet.getDynamicsInfo(body, robot._rod, physicsClientId=client)[2]
    assert rod_inertia[1] == pytest.approx(rod_inertia_about_com(PARAMS))


# -- physics ----------------------------------------------------------------------------------
def test_positive_theta_tilts_the_top_toward_plus_x(robot: Robot) -> None:
    robot.reset([0.0, 0.0, 0.2, 0.0])
    com = robot.rod_centre_of_mass()
    assert com[0] == pytest.approx(PARAMS.rod_half_length * math.sin(0.2))
    robot.reset([0.0, 0.0, -0.2, 0.0])
    assert robot.rod_centre_of_mass()[0] < 0.0


def test_positive_force_moves_the_cart_plus_x_and_tips_theta_negative(robot: Robot) -> None:
    xddot, thetaddot = _accelerations(robot, [0.0, 0.0, 0.0, 0.0], cart_force=1.0)
    assert xddot > 0.0 and thetaddot < 0.0
    # A tilt toward +x falls further toward +x (gravity), with the cart pushed back.
    xddot, thetaddot = _accelerations(robot, [0.0, 0.0, 0.1, 0.0])
    assert thetaddot > 0.0 and xddot < 0.0


def test_nothing_moves_without_a_force_from_upright_rest(robot: Robot) -> None:
    robot.reset([0.3, 0.0, 0.0, 0.0])
    for _ in range(1000):
        robot.step(0.0)
    # No force at all: pybullet leaves the state exactly as it was (measured 0).
    assert robot.state() == pytest.approx([0.3, 0.0, 0.0, 0.0], abs=1e-12)


def test_the_rail_is_frictionless(robot: Robot) -> None:
    robot.reset([-0.5, 0.4, 0.0, 0.0])
    for _ in range(1000):
        robot.step(0.0)
    x, xdot, theta, thetadot = robot.state()
    # Semi-implicit Euler keeps a constant velocity exactly and sums 1000 steps of it into x:
    # round-off (1e-14 measured); any friction or damping would show far above these bounds.
    assert xdot == pytest.approx(0.4, abs=1e-9)
    assert x == pytest.approx(-0.1, abs=1e-6)
    assert (theta, thetadot) == pytest.approx((0.0, 0.0), abs=1e-12)


def _fall_energy_drift(physics_rate_hz: float) -> float:
    """Relative change of the energy from a small tilt until the rod passes 1.2 rad."""
    start = np.array([0.0, 0.0, 0.05, 0.0])
    with Robot(PARAMS, physics_rate_hz) as sim:
        sim.reset(start)
        for _ in range(int(2.0 * physics_rate_hz)):
            sim.step(0.0)
            state = sim.state()
            if abs(state[2]) > 1.2:
                break
    assert abs(state[2]) > 1.2, 'the pendulum should fall'
    return (_energy(PARAMS, state) - _energy(PARAMS, start)) / _energy(PARAMS, start)


def test_a_free_fall_conserves_energy() -> None:
    # Semi-implicit Euler drifts in proportion to the step; damping or friction would not
    # shrink tenfold with a ten times smaller step. Measured -2.1e-3 at 1 kHz, -2.1e-4 at 10 kHz
    # (pybullet is deterministic: the integrator's O(dt) error, the same on any machine).
    coarse, fine = _fall_energy_drift(1000.0), _fall_energy_drift(10000.0)
    assert abs(coarse) < 3e-3
    assert abs(fine) < abs(coarse) / 5.0


def test_wheels_turn_with_the_cart_without_changing_its_motion() -> None:
    start = [0.0, 0.5, 0.1, 0.0]
    with Robot(PARAMS) as plain, Robot(PARAMS) as spun:
        plain.reset(start)
        spun.reset(start)
        for _ in range(300):
            plain.step(0.2)
            spun.step(0.2)
            x, xdot = spun.state()[:2]
            spun.sync_wheels(x, 3.0 * xdot)  # any wheel spin at all
        # The same steps in two pybullet clients of one process: the wheels' spin must not
        # change the motion at all; 1e-12 allows round-off only.
        assert spun.state() == pytest.approx(plain.state(), abs=1e-12)
        assert spun.wheel_angles() == pytest.approx([spun.state()[0] / WHEEL_RADIUS] * 2)


def test_a_force_at_the_rod_centre_of_mass_acts_like_its_generalised_forces(
        robot: Robot) -> None:
    theta, push = 0.3, 2.0
    state = [0.0, 0.0, theta, 0.0]
    pushed = _accelerations(robot, state, rod_force=push)
    free = _accelerations(robot, state)
    m, half = PARAMS.rod_mass, PARAMS.rod_half_length
    mass = np.array([[PARAMS.cart_mass + m, m * half * math.cos(theta)],
                     [m * half * math.cos(theta), PARAMS.rod_inertia_about_pivot]])
    expected = np.linalg.solve(mass, [push, push * half * math.cos(theta)])
    # One step from rest gives pybullet's forward dynamics exactly (identify.py): the
    # difference of two such steps over 1 ms is round-off, 2e-10 relative measured.
    assert pushed - free == pytest.approx(expected, rel=1e-6)


def test_a_push_on_a_swinging_rod_is_horizontal_at_its_centre_of_mass(robot: Robot) -> None:
    """
    The push of ``step`` after a step and with the rod swinging: still horizontal at the COM.

    pybullet's cached link transform lags one step behind a moving rod; a push turned with it
    (LINK_FRAME) has a vertical part f thetadot dt, here a relative error of about
    thetadot dt tan(theta) = 1.2e-3 in the pushed acceleration. Both twins take the same
    first step, so the second starts from the same state and the difference of their
    velocities over one step is the push alone (round-off, as in the test above).
    """
    start, push = [0.0, 0.5, 0.3, 4.0], 2.0
    after = []
    for rod_force in (push, 0.0):
        robot.reset(start)
        robot.step(1.0)                     # the rod has moved since its transform was cached
        middle = robot.state()
        robot.step(1.0, rod_force)
        after.append(robot.state())
    theta = middle[2]
    m, half = PARAMS.rod_mass, PARAMS.rod_half_length
    mass = np.array([[PARAMS.cart_mass + m, m * half * math.cos(theta)],
                     [m * half * math.cos(theta), PARAMS.rod_inertia_about_pivot]])
    expected = np.linalg.solve(mass, [push, push * half * math.cos(theta)])
    pushed = (after[0] - after[1])[[1, 3]] / robot.time_step
    assert pushed == pytest.approx(expected, rel=1e-6)


def test_the_cart_stops_at_the_travel_limit(robot: Robot) -> None:
    robot.reset([0.9, 1.0, 0.0, 0.0])
    for _ in range(1000):
        robot.step(5.0)
    x, xdot = robot.state()[:2]
    # pybullet holds the joint at its limit (4e-16 m, 9e-14 m/s measured); 1 mm allows a
    # stop that gives a little.
    assert x == pytest.approx(robot.travel_limit, abs=1e-3)
    assert xdot == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize('state', [[0.0, 0.0, 0.0], [0.0, math.nan, 0.0, 0.0]])
def test_reset_refuses_a_bad_state(robot: Robot, state: list[float]) -> None:
    with pytest.raises(ConfigError, match='4 finite'):
        robot.reset(state)


@pytest.mark.parametrize('rate', [0.0, -1000.0, math.nan, 1e9])
def test_physics_rate_out_of_range_is_refused(rate: float) -> None:
    with pytest.raises(ConfigError, match='physics rate'):
        Robot(PARAMS, physics_rate_hz=rate)


def test_two_robots_have_their_own_clients() -> None:
    with Robot(PARAMS) as first, Robot(PARAMS) as second:
        first.reset([0.0, 1.0, 0.0, 0.0])
        first.step(0.0)
        assert second.state() == pytest.approx([0.0, 0.0, 0.0, 0.0])
    first.close()  # closing twice is harmless


# -- faithful to the paper ---------------------------------------------------------------------
def test_numerical_linearisation_gives_the_papers_a_and_b() -> None:
    model = identify_linear_model(PARAMS)
    for identified, paper in ((model.a, PAPER_A), (model.b, PAPER_B)):
        errors = relative_errors(identified, paper)
        nonzero = paper != 0.0
        assert np.all(errors[nonzero] <= ENTRY_TOLERANCE), errors
        # Position rows carry dt times an acceleration (identify.py): 1e-5 s x 37 = 4e-4.
        assert np.all(np.abs(identified[~nonzero]) < 1e-2), identified
    assert unstable_pole(model.a) == pytest.approx(PAPER_POLE, rel=0.01)


def test_identification_sees_a_wrong_rod() -> None:
    """The check can fail: a rod with a different mass moves the entries well beyond 2%."""
    model = identify_linear_model(PARAMS.scaled(rod_mass=1.3))
    errors = relative_errors(model.a, PAPER_A)
    assert np.nanmax(errors) > ENTRY_TOLERANCE


def test_open_loop_fall_grows_at_the_unstable_pole() -> None:
    fit = open_loop_growth_rate(PARAMS)
    assert fit.rate == pytest.approx(PAPER_POLE, rel=GROWTH_TOLERANCE)
    assert fit.samples >= 100


def test_growth_fit_refuses_a_pendulum_that_does_not_fall() -> None:
    times = np.linspace(0.0, 2.0, 201)
    with pytest.raises(ConfigError, match='did not fall'):
        fit_growth_rate(times, np.zeros_like(times))
    times, thetas = open_loop_fall(PARAMS, tilt=-1e-3)
    assert thetas[-1] < -0.05


def test_gui_without_a_display_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv('DISPLAY', raising=False)
    with pytest.raises(ConfigError, match='display'):
        Robot(PARAMS, gui=True)


@pytest.mark.ros
def test_identify_command_prints_the_comparison_and_passes() -> None:
    done = run_executable('identify', ['--physical-params', str(PHYSICAL)],
                          timeout=120.0)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'PASS' in done.stdout and 'unstable pole' in done.stdout
    # The identified A[1, 1], beside the paper's -15.14: read back, not matched by its digits.
    row = re.search(r'dxdot\s+\[\s*(\S+)\s+(\S+)', done.stdout)
    assert row, done.stdout
    assert float(row.group(2)) == pytest.approx(linearise(PARAMS)[0][1, 1],
                                                abs=PRINTED_ENTRY_TOLERANCE)


@pytest.mark.ros
def test_identify_command_fails_for_a_model_off_the_paper(tmp_path: Path) -> None:
    heavy = tmp_path / 'heavy.yaml'
    heavy.write_text(PHYSICAL.read_text().replace(
        'rod_mass: 0.23', 'rod_mass: 0.30'))
    done = run_executable('identify', ['--physical-params', str(heavy)], timeout=120.0)
    assert done.returncode == 1 and 'FAIL' in done.stdout, done.stdout
    done = run_executable('identify', ['--physical-params', str(tmp_path / 'none.yaml')])
    assert done.returncode == 2 and 'Traceback' not in done.stderr, done.stderr
