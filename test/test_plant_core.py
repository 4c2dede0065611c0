"""The plant's loop without ROS: hold, zero-order hold, bad commands, timeout, stops, pacing."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterator

from ipc_lmi.errors import ConfigError
from ipc_lmi.physical import load_physical_params
from ipc_sim.plant.core import CommandOutcome, PlantCore, PlantSettings, steps_per_publish
from ipc_sim.plant.health import ERROR, OK, plant_health, WARN
from ipc_sim.plant.inbox import Inbox, Kind
from ipc_sim.plant.pacing import Pacer, RateWindow
from ipc_sim.plant.stepper import PlantIo, Stepper
from ipc_sim.robot import Robot
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PARAMS = load_physical_params(ROOT / 'config' / 'physical.yaml')
PERIOD = 0.005
TIMEOUT_PERIODS = 10  # 50 ms command timeout / 5 ms period


@pytest.fixture
def robot() -> Iterator[Robot]:
    with Robot(PARAMS) as sim:
        yield sim


class FakeRobot:
    """Records the forces it is given; the state never changes."""

    def __init__(self) -> None:
        self.params = PARAMS
        self.physics_rate_hz = 1000.0
        self.time_step = 1e-3
        self.travel_limit = 1.0
        self.gui = False
        self.forces: list[tuple[float, float]] = []

    def reset(self, state: object) -> None:
        pass

    def state(self) -> np.ndarray:
        return np.zeros(4)

    def cart_velocity(self) -> float:
        return 0.0

    def step(self, cart_force: float, rod_force: float = 0.0) -> None:
        self.forces.append((cart_force, rod_force))


def _core(robot: object, **settings: object) -> PlantCore:
    return PlantCore(robot, PlantSettings(**settings))


def _applied_voltage(core: PlantCore) -> float:
    """Return the voltage of the period just simulated, from its force (FakeRobot: xdot 0)."""
    return core.applied_force / core.motor.alpha


# -- rates ------------------------------------------------------------------------------------
@pytest.mark.parametrize('physics, publish, steps', [(1000.0, 200.0, 5), (1000.0, 1000.0, 1),
                                                     (2000.0, 100.0, 20)])
def test_physics_steps_per_published_state(physics: float, publish: float, steps: int) -> None:
    assert steps_per_publish(physics, publish) == steps


@pytest.mark.parametrize('physics, publish', [(1000.0, 300.0), (1000.0, 2000.0),
                                              (1000.0, 0.0), (math.nan, 200.0)])
def test_a_publish_rate_that_does_not_divide_the_physics_rate_is_refused(
        physics: float, publish: float) -> None:
    with pytest.raises(ConfigError, match='publish_rate_hz|whole multiple|physics_rate_hz'):
        steps_per_publish(physics, publish)


# -- hold -------------------------------------------------------------------------------------
def test_hold_keeps_the_initial_state_while_sim_time_runs(robot: Robot) -> None:
    core = _core(robot, initial_state=(0.1, 0.0, 0.1, 0.0))
    for _ in range(20):
        state = core.advance()
    assert core.holding
    assert state == pytest.approx([0.1, 0.0, 0.1, 0.0])
    assert core.sim_time == pytest.approx(20 * PERIOD)
    assert core.sim_time_ns == 100_000_000
    assert core.counters.physics_steps == 0
    assert core.command(0.0) is CommandOutcome.ACCEPTED
    assert not core.holding
    assert core.advance()[2] > 0.1  # now it falls
    assert core.counters.physics_steps == 5


def test_without_wait_for_command_it_runs_at_once(robot: Robot) -> None:
    core = _core(robot, initial_state=(0.0, 0.0, 0.1, 0.0), wait_for_command=False)
    assert not core.holding
    assert core.advance()[2] > 0.1


def test_reset_goes_back_to_the_initial_state_and_holds_again(robot: Robot) -> None:
    core = _core(robot, initial_state=(0.0, 0.0, 0.05, 0.0))
    core.command(3.0)
    for _ in range(10):
        core.advance()
    time_before = core.sim_time
    core.reset()
    assert core.holding and core.voltage == 0.0
    assert core.state == pytest.approx([0.0, 0.0, 0.05, 0.0])
    assert core.sim_time == time_before  # sim time never jumps back
    assert core.counters.resets == 1


# -- commands ---------------------------------------------------------------------------------
def test_the_command_is_held_for_the_whole_period() -> None:
    fake = FakeRobot()
    core = _core(fake)
    core.command(2.0)
    core.advance()
    assert fake.forces == [(pytest.approx(2.0 * PARAMS.motor_alpha), 0.0)] * 5


def test_back_emf_uses_the_cart_speed_at_every_physics_step(robot: Robot) -> None:
    core = _core(robot, wait_for_command=False, initial_state=(0.0, 0.5, 0.0, 0.0))
    core.command(1.0)
    core.advance()
    # The last step's force used xdot before that step, which is close to the final xdot.
    expected = core.motor.force(1.0, core.state[1])
    assert core.applied_force == pytest.approx(expected, abs=0.5)
    assert core.applied_force < PARAMS.motor_alpha * 1.0  # back-EMF of a moving cart


def test_out_of_range_voltage_is_clipped_and_counted() -> None:
    core = _core(FakeRobot(), supply_voltage=12.0)
    assert core.command(30.0) is CommandOutcome.CLIPPED
    assert core.voltage == 12.0
    assert core.command(-12.5) is CommandOutcome.CLIPPED
    assert core.command(5.0) is CommandOutcome.ACCEPTED
    assert core.counters.clipped == 2 and core.counters.commands == 3
    core.advance()
    assert _applied_voltage(core) == pytest.approx(5.0)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_voltage_is_dropped_and_the_last_good_command_stays(bad: float) -> None:
    core = _core(FakeRobot())
    core.command(4.0)
    assert core.command(bad) is CommandOutcome.DROPPED
    assert core.counters.dropped == 1 and core.counters.commands == 1
    core.advance()
    assert _applied_voltage(core) == pytest.approx(4.0)


def test_a_dropped_command_does_not_end_the_hold(robot: Robot) -> None:
    core = _core(robot)
    core.command(math.nan)
    assert core.holding


def test_command_timeout_applies_zero_volts_until_commands_return() -> None:
    core = _core(FakeRobot(), command_timeout=0.05)
    core.command(3.0)
    for _ in range(TIMEOUT_PERIODS + 1):  # periods starting 0 .. 50 ms after the command
        core.advance()
        assert _applied_voltage(core) == pytest.approx(3.0)
    core.advance()  # starts 55 ms after it
    assert core.timed_out and _applied_voltage(core) == 0.0
    core.advance()
    assert core.counters.timeouts == 1 and core.counters.timeout_periods == 2
    core.command(1.0)
    core.advance()
    assert not core.timed_out and _applied_voltage(core) == pytest.approx(1.0)


def test_non_finite_commands_do_not_keep_the_command_alive() -> None:
    core = _core(FakeRobot())
    core.command(3.0)
    for _ in range(TIMEOUT_PERIODS + 2):
        core.command(math.nan)
        core.advance()
    assert core.timed_out and core.counters.dropped == TIMEOUT_PERIODS + 2


def test_disturbance_acts_for_its_duration_only() -> None:
    fake = FakeRobot()
    core = _core(fake, disturbance_duration=0.1)
    core.command(0.0)
    assert core.disturb(2.5)
    for _ in range(30):
        core.advance()
    pushes = [rod for _, rod in fake.forces]
    assert pushes[:100] == [2.5] * 100 and not any(pushes[100:])
    assert not core.disturb(math.nan)
    assert core.counters.disturbances == 1 and core.counters.disturbances_dropped == 1


# -- stops ------------------------------------------------------------------------------------
def test_travel_limit_and_fall_are_detected_and_counted_once(robot: Robot) -> None:
    core = _core(robot)
    core.command(12.0)
    for _ in range(400):  # 2 s at full voltage
        core.command(12.0)
        core.advance()
    assert core.at_limit and core.counters.limit_hits == 1
    # pybullet's joint limit holds the cart at it (to 1e-15 in test_robot.py); 1 mm only
    # allows a stop that gives a little.
    assert core.state[0] == pytest.approx(robot.travel_limit, abs=1e-3)
    assert core.fallen and core.counters.falls == 1
    health = plant_health(core, RateWindow().take(), 'lockstep', {})
    assert health.level == ERROR and 'fallen' in health.message
    assert ('limit_hits', '1') in health.values


def test_health_is_ok_while_balanced_and_warns_on_new_drops(robot: Robot) -> None:
    core = _core(robot)
    core.command(0.0)
    core.advance()
    rates = RateWindow().take()
    assert plant_health(core, rates, 'real time x1', {}).level == OK
    reported = core.counters.as_dict()
    core.command(math.nan)
    health = plant_health(core, rates, 'real time x1', reported)
    assert health.level == WARN and 'dropped' in health.message


# -- settings ---------------------------------------------------------------------------------
def test_bad_updates_change_nothing(robot: Robot) -> None:
    core = _core(robot)
    before = core.settings
    for change in ({'publish_rate_hz': 300.0}, {'initial_state': (0.0, 0.0)},
                   {'initial_state': (2.0, 0.0, 0.0, 0.0)}, {'command_timeout': -1.0},
                   {'supply_voltage': math.nan}):
        with pytest.raises(ConfigError):
            core.update(**change)
        assert core.settings == before and core.steps_per_publish == 5


def test_updates_take_effect(robot: Robot) -> None:
    core = _core(robot)
    core.update(publish_rate_hz=100.0, initial_state=(0.0, 0.0, 0.2, 0.0))
    assert core.steps_per_publish == 10 and core.period == pytest.approx(0.01)
    assert core.state[2] == pytest.approx(0.2)  # held: the new initial state at once
    core.update(wait_for_command=False)
    assert not core.holding


def test_initial_state_outside_the_stops_is_refused(robot: Robot) -> None:
    with pytest.raises(ConfigError, match='travel limit'):
        _core(robot, initial_state=(1.5, 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match='rod stops'):
        _core(robot, initial_state=(0.0, 0.0, 2.0, 0.0))


# -- pacing and hand-over ---------------------------------------------------------------------
class FakeClock:
    """A monotonic clock the test moves."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pacer_deadlines_come_from_one_anchor() -> None:
    clock = FakeClock()
    pacer = Pacer(clock)
    pacer.start(2.0, sim_time=10.0)
    assert pacer.deadline(10.0) == 100.0
    assert pacer.deadline(10.0 + 1000 * PERIOD) == pytest.approx(100.0 + 1000 * PERIOD / 2.0)


def test_pacer_slips_instead_of_building_a_backlog() -> None:
    clock = FakeClock()
    pacer = Pacer(clock)
    pacer.start(1.0, sim_time=0.0)
    clock.now += 0.004
    assert not pacer.check(0.005, PERIOD)      # on time
    assert pacer.deadline(0.010) == pytest.approx(100.010)
    clock.now += 0.0055
    assert not pacer.check(0.005, PERIOD)      # 4.5 ms late: within a period, no slip
    clock.now += 0.0035
    assert pacer.check(0.005, PERIOD)          # 8 ms late: a miss, and the schedule slips
    assert pacer.deadline(0.005) == pytest.approx(clock.now)
    assert pacer.deadline(0.010) == pytest.approx(clock.now + PERIOD)


def test_a_stall_never_leaves_more_than_one_period_due() -> None:
    """After any stall, each following period is due one period after the previous."""
    clock = FakeClock()
    pacer = Pacer(clock)
    pacer.start(1.0, sim_time=0.0)
    clock.now += 1.0                             # a 1 s stall
    assert pacer.check(PERIOD, PERIOD)
    due_now = [k for k in range(2, 200) if pacer.deadline(k * PERIOD) <= clock.now]
    assert due_now == []                         # nothing beyond the current period is due


def test_rate_window_measures_publish_rate_and_real_time_factor() -> None:
    clock = FakeClock()
    window = RateWindow(clock)
    window.restart(0.0)
    for k in range(1, 101):
        window.tick(k * PERIOD)
    clock.now += 0.25
    rates = window.take()
    assert rates.publish_rate_hz == pytest.approx(400.0)
    assert rates.real_time_factor == pytest.approx(2.0)


def test_inbox_keeps_order_and_counts_commands() -> None:
    inbox = Inbox()
    assert not inbox
    inbox.put(Kind.COMMAND, 1.0)
    inbox.put(Kind.DISTURBANCE, 2.0)
    inbox.put(Kind.COMMAND, 3.0)
    assert inbox.commands_received == 2 and inbox.received == 3
    assert [(i.kind, i.payload) for i in inbox.take_all()] == [
        (Kind.COMMAND, 1.0), (Kind.DISTURBANCE, 2.0), (Kind.COMMAND, 3.0)]
    assert inbox.take_all() == [] and not inbox


def test_health_reports_a_slipping_paced_run_and_not_a_lockstep_one() -> None:
    core = _core(FakeRobot())
    clock = FakeClock()
    window = RateWindow(clock)
    window.restart(0.0)
    for k in range(1, 161):                     # 0.8 s of sim time in 1 s of wall time
        window.tick(k * PERIOD)
    clock.now += 1.0
    rates = window.take()
    slipping = plant_health(core, rates, 'real time x1', {}, requested_factor=1.0)
    assert slipping.level == WARN and 'slipping: real-time factor 0.800' in slipping.message
    assert slipping.slip is not None
    assert plant_health(core, rates, 'real time x0.8', {}, requested_factor=0.8).slip is None
    assert plant_health(core, rates, 'lockstep', {}, requested_factor=None).slip is None


class LockstepPeer:
    """The node's side of a Stepper in lockstep: answers each published state, N times."""

    def __init__(self, stepper_box: list[Stepper], answers: list[float]) -> None:
        self.box = stepper_box
        self.answers = list(answers)
        self.published = 0
        self.waits = 0
        self.reports: list[bool] = []

    def io(self) -> PlantIo:
        return PlantIo(running=lambda: self.published <= len(self.answers), wait=self.wait,
                       poll=self.deliver, publish_state=self.publish,
                       publish_report=self.reports.append, state_readers=lambda: 1,
                       command_writers=lambda: 1, log=lambda line: None)

    def publish(self) -> None:
        self.published += 1

    def wait(self, timeout: float) -> None:
        """Deliver the answer to the last state (the node's wait runs callbacks)."""
        self.waits += 1
        self.deliver()

    def deliver(self) -> None:
        """Put the answer to the last state in the inbox, once."""
        inbox = self.box[0].inbox
        if inbox.commands_received < min(self.published, len(self.answers)):
            inbox.put(Kind.COMMAND, self.answers[inbox.commands_received])


def _run_answered(peer_class: type[LockstepPeer], real_time_factor: float, lockstep: bool
                  ) -> tuple[LockstepPeer, PlantCore, list[float]]:
    """Run a stepper whose peer answers three states with 1, 2, 3 V; return the voltages."""
    fake = FakeRobot()
    core = _core(fake, supply_voltage=12.0)
    box: list[Stepper] = []
    peer = peer_class(box, [1.0, 2.0, 3.0])
    box.append(Stepper(core, peer.io(), real_time_factor=real_time_factor, lockstep=lockstep,
                       lockstep_timeout=5.0, pause_at=-1.0, hold_until_subscribers=0))
    box[0].run()
    steps = round(core.period * fake.physics_rate_hz)
    # The voltage of each period (the fake robot never moves: the force is alpha V).
    return peer, core, [force / core.motor.alpha for force, _ in fake.forces[::steps]]


def test_the_stepper_advances_one_period_per_answer_with_that_answer() -> None:
    peer, core, voltages = _run_answered(LockstepPeer, 1.0, lockstep=True)
    assert peer.published == 4 and core.counters.commands == 3
    assert peer.waits == 3  # one wait per state: the answer is taken the moment it runs
    # Each period on the answer to the state before it; the last period, run as the context
    # ended, keeps the last command.
    assert voltages[:3] == pytest.approx([1.0, 2.0, 3.0])


class PacedPeer(LockstepPeer):
    """The node's side at real time: an answer arrives while the loop sleeps, not in a wait."""

    def wait(self, timeout: float) -> None:
        self.waits += 1  # the loop sleeps instead: nothing comes here


def test_at_real_time_what_came_while_sleeping_applies_to_the_next_period() -> None:
    # 1000x: each period's sleep is 5 us of wall time; the voltages, not the timing, are
    # checked.
    peer, core, voltages = _run_answered(PacedPeer, 1000.0, lockstep=False)
    assert peer.published == 4 and core.counters.commands == 3
    assert peer.waits == 0  # every answer was there when the sleep ended
    assert voltages[:3] == pytest.approx([1.0, 2.0, 3.0])
