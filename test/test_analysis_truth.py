"""
An analysis that tells the truth (issue 22).

A gap is only what a publisher sent and the bag lacks; a latched controller's silence is
named as such, from its own reports; missed cycles
are loop timing; no segment too short to measure; one robot's statuses per bag.

Pure: bags of the simulated run (``bag_fixtures``) and synthetic message streams.
"""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from bag_fixtures import RATE_HZ, SimulatedRun
from ipc_control.analysis import gaps, plots
from ipc_control.analysis.latch import find_latched
from ipc_control.analysis.report import analyse
from ipc_control.bag.diagnostics import ControllerReport, read_diagnostics
from ipc_control.bag.reader import read_bag
from ipc_control.cli import analyze as analyze_cli
from ipc_control.design.model import PAPER_K
from ipc_lmi.contract import (
    DIAG_FAULT, DIAG_X_REF, NO_FAULT, STATUS_CONTROL_LOOP, status_name, status_node)
from matplotlib.figure import Figure
import numpy as np
import pytest

PERIOD_S = 1.0 / RATE_HZ
ZERO_COMMANDS = 5  # the fixture's latched timer loop: five 0 V commands, then silence


def analyse_cli(bag: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> tuple[dict, str]:
    assert analyze_cli.main([str(bag), '--out', str(out), '--strict']) == 0
    return json.loads((out / 'report.json').read_text()), capsys.readouterr().out


# ------------------------------------------------------------------ status names
def test_status_names_carry_the_fully_qualified_node_name() -> None:
    name = status_name('/robot1/controller', STATUS_CONTROL_LOOP)
    assert name == '/robot1/controller: control loop'
    assert status_node(name) == ('/robot1', 'controller')
    assert status_node('/plant: simulation') == ('/', 'plant')
    # Bags of older runs: no namespace to tell robots apart.
    assert status_node('controller: control loop') == (None, 'controller')
    assert status_node('controller') == (None, 'controller')


def _status(name: str, **values: str) -> SimpleNamespace:
    return SimpleNamespace(name=name, level=0, message='ok', values=[
        SimpleNamespace(key=k, value=v) for k, v in values.items()])


def test_only_the_robots_own_statuses_are_read() -> None:
    messages = [(float(t), SimpleNamespace(status=[
        _status('/robot1/controller: control loop', **{DIAG_X_REF: '0.0', DIAG_FAULT: 'none'}),
        _status('/robot2/controller: control loop', **{DIAG_X_REF: '0.1', DIAG_FAULT: 'limit'}),
    ])) for t in range(3)]
    mine = read_diagnostics(messages, '/robot1')
    assert mine.x_ref_v == (0.0, 0.0, 0.0)
    assert [r.fault for r in mine.controller] == [NO_FAULT] * 3
    assert mine.namespaces == ('/robot1', '/robot2') and mine.skipped == 3
    # Old names (no namespace) are always used: they cannot be told apart.
    old = read_diagnostics([(0.0, SimpleNamespace(status=[
        _status('controller: control loop', **{DIAG_X_REF: '0.2'})]))], '/robot1')
    assert old.x_ref_v == (0.2,) and old.namespaces == () and old.skipped == 0


def test_a_bag_of_one_robot_uses_its_own_set_point(tmp_path: Path) -> None:
    run = SimulatedRun(duration_s=4.0)
    bag = read_bag(run.write(tmp_path / 'run', namespace='/robot1', other_robot_x_ref=0.1),
                   progress=False)
    report = analyse(bag)
    assert [seg.x_ref_m for seg in report.segments] == [0.0]
    assert report.segments[0].final is not None
    assert abs(report.segments[0].final.final_error_x_m) < 1e-3
    source = report.diagnostics_source
    assert source.robot_namespace == '/robot1' and source.namespaces == ('/other', '/robot1')
    assert source.note is not None and '2 robots' in source.note and '/robot1' in source.note
    # The same run with the other robot's statuses mixed in under old names would read
    # x_ref 0.1: the namespace is what keeps them apart.
    assert report.to_dict()['diagnostics']['skipped'] == source.skipped > 0


# ------------------------------------------------------------------ latched intervals
def test_latch_is_placed_from_the_zero_commands_and_the_reports() -> None:
    # 100 states answered one by one; latched at state 40 (five 0 V commands), silent until
    # the re-armed loop answers state 70. Reports: armed at t=0.1, latched at 0.5, armed 0.9.
    answered = np.array(list(range(0, 45)) + list(range(70, 100)))
    voltage = np.where((answered >= 40) & (answered < 45), 0.0, 1.0)
    t_command = answered * PERIOD_S + 0.0008
    reports = [ControllerReport(0.1, NO_FAULT, '', 0),
               ControllerReport(0.25, 'limit', 'theta 0.6 rad beyond 0.5', 0),
               ControllerReport(0.3, 'limit', 'theta 0.6 rad beyond 0.5', 0),
               ControllerReport(0.9, NO_FAULT, '', 0)]
    [latched] = find_latched(reports, t_command, voltage, answered, 100)
    assert (latched.i_latch, latched.i_rearm) == (40, 70)
    assert latched.silent_states == 70 - 45 and latched.reports == 2
    assert latched.fault == 'limit' and 'beyond' in latched.reason
    # No report of a fault: the same silence is not called a latch (no guess).
    assert find_latched(reports[:1] + reports[3:], t_command, voltage, answered, 100) == []


def test_latched_silence_is_no_gap_and_is_named(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The README's flow: a fall latches the fault, the plant is reset (held), then re-armed.
    run = SimulatedRun(duration_s=8.0, latch=(3.0, 5.0), reset=(3.5, 1.5))
    report, printed = analyse_cli(run.write(tmp_path / 'run', command_info=True),
                                  tmp_path / 'out', capsys)
    assert report['recording']['lossless'], report['recording']['gaps']
    [latched] = report['latched']
    assert latched['latched_at_s'] == pytest.approx(run.hold_s + 3.0, abs=PERIOD_S / 2)
    assert latched['rearmed_at_s'] == pytest.approx(run.hold_s + 5.0, abs=PERIOD_S / 2)
    assert latched['silent_states'] == round(2.0 * RATE_HZ) - ZERO_COMMANDS
    assert 'recording: no gaps' in printed
    assert (f'controller silent ({latched["silent_states"]} states without a command), fault '
            f'latched at {run.hold_s + 3.0:.3f} s (limit: ') in printed
    assert f're-armed at {run.hold_s + 5.0:.3f} s' in printed
    first, second = report['segments']
    assert first['duration_s'] == pytest.approx(3.0, abs=PERIOD_S)
    assert 'control ended at the latch' in first['latch_note'] and first['gaps'] == []
    assert second['cause'] == 'hold end' and second['t_start_s'] == pytest.approx(
        run.hold_s + 5.0, abs=PERIOD_S / 2)
    text = (tmp_path / 'out' / 'report.md').read_text()
    assert 'latched: controller silent' in text and 'GAPS' not in printed
    # The silence is no missed cycle either: loop timing leaves the latched loop's intervals
    # out (its five 0 V commands, the last of them across the silence).
    commands = report['loop_timing']['commands']
    assert commands['skipped_intervals'] == ZERO_COMMANDS
    assert commands['long_intervals']['count'] == 0
    assert commands['rate_hz'] == pytest.approx(RATE_HZ, rel=1e-6)


def test_a_lockstep_latch_commands_zero_and_may_never_be_re_armed(tmp_path: Path) -> None:
    run = SimulatedRun(duration_s=5.0, latch=(2.0, None), latch_zero_commands=None)
    report = analyse(read_bag(run.write(tmp_path / 'run'), progress=False))
    [latched] = report.latched
    assert latched.rearmed_at_s is None and latched.silent_states == 0
    assert 'controller commanding 0 V' in latched.text
    assert 'not re-armed before the bag ends' in latched.text
    assert [seg.cause for seg in report.segments] == ['control start']
    assert report.segments[0].duration_s == pytest.approx(2.0, abs=PERIOD_S)
    assert report.recording.lossless


# ------------------------------------------------------------------ missed cycles
def _skipping_loop(timer: bool, info: bool = False) -> gaps.RecordingCheck:
    """200 states, answered one by one except a run of 4 (states 100-103) the loop skipped."""
    t_stamp = np.arange(200) * PERIOD_S
    answered = np.array([i for i in range(200) if not 100 <= i <= 103])
    return gaps.check_recording(t_stamp, answered, t_stamp[answered] if info else None,
                                False, 0, 199, ('/joint_states', '/motor_voltage', 'info'),
                                timer=timer)


def test_a_timer_loops_skipped_states_are_loop_timing_not_gaps() -> None:
    for info in (False, True):
        timer = _skipping_loop(timer=True, info=info)
        assert timer.lossless, timer.gaps
        assert [r.missing for r in timer.unanswered_runs] == [4]
    # A bag that does not say the loop mode (an older run): the grid rule, a gap.
    old = _skipping_loop(timer=False)
    assert [g.missing for g in old.gaps] == [4] and old.unanswered_runs == ()
    # On a timer a loss is what one record per command proves: counts that differ.
    t_stamp = np.arange(200) * PERIOD_S
    lost = gaps.check_recording(t_stamp, np.arange(190), t_stamp[:200], False, 0, 199,
                                ('/joint_states', '/motor_voltage', 'info'), timer=True)
    assert [g.missing for g in lost.gaps] == [10]


def test_loop_timing_counts_missed_cycles_never_gaps(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = SimulatedRun(duration_s=4.0)
    report, printed = analyse_cli(run.write(tmp_path / 'run'), tmp_path / 'out', capsys)
    long = report['loop_timing']['commands']['long_intervals']
    assert long['count'] == 0 and long['missed_cycles'] == 0
    [loop_line] = [line for line in printed.splitlines() if line.startswith('loop ')]
    assert '0 missed cycles (0 command intervals >' in loop_line and 'gap' not in loop_line


# ------------------------------------------------------------------ segments
def test_a_segment_too_short_to_measure_is_dropped_at_the_end(tmp_path: Path) -> None:
    # A reset whose hold lasts to the end of the bag: its "hold end" is the last state.
    run = SimulatedRun(duration_s=6.0, reset=(5.0, 2.0))
    report = analyse(read_bag(run.write(tmp_path / 'run'), progress=False))
    assert all(seg.samples >= 2 and seg.duration_s > 0.0 for seg in report.segments)
    assert [seg.cause for seg in report.segments] == ['control start']
    [note] = report.segment_notes
    assert note.startswith('hold end at') and 'dropped' in note and 'the bag ends' in note


def test_a_segment_too_short_to_measure_is_merged_into_the_next(tmp_path: Path) -> None:
    stiffer = [1.5 * k for k in PAPER_K]
    # The push one state after the gain change: a gain segment of one state.
    run = SimulatedRun(duration_s=6.0, gain_changes=[(2.0, stiffer)], pushes=[(2.005, 1.0)])
    report = analyse(read_bag(run.write(tmp_path / 'run', command_info=True, push_report=True),
                              progress=False))
    assert all(seg.samples >= 2 for seg in report.segments)
    assert [seg.cause for seg in report.segments] == ['control start', 'disturbance']
    assert report.segments[-1].gain == pytest.approx(stiffer)
    assert report.segments[-1].t_start_s == pytest.approx(run.hold_s + 2.0, abs=PERIOD_S / 2)
    [note] = report.segment_notes
    assert note.startswith('gain change at') and '(1 state)' in note
    assert 'merged into the disturbance segment right after it' in note


# ------------------------------------------------------------------ plots
def test_timing_axes_ignore_outliers_and_count_them() -> None:
    data = np.concatenate([5.0 + 0.01 * np.arange(1000) % 0.3, [16_000.0]])
    low, high, clipped = plots.robust_range(data)
    assert clipped >= 1 and high < 10.0 and low > 0.0
    assert np.count_nonzero((data >= low) & (data <= high)) == data.size - clipped


def test_event_labels_never_overlap() -> None:
    fig = Figure(figsize=(11.0, 4.0), dpi=110)
    ax = fig.subplots()
    ax.set_xlim(0.0, 100.0)
    items = [(t, f'[{n}] K=[27.1, 30.2, 80.4, 12.0]', 'k')
             for n, t in enumerate((10.0, 10.01, 10.02, 12.0, 13.0, 60.0))]
    boxes = plots.place_labels(fig, ax, items)
    assert len(boxes) == len(items)
    for a in range(len(boxes)):
        for b in range(a + 1, len(boxes)):
            assert not boxes[a].overlaps(boxes[b]), (a, b)
