"""The analyze command: reports of simulated runs, segments, and one clear line per bad input."""
from __future__ import annotations

import json
from pathlib import Path
import shutil

from bag_fixtures import float64_cdr, joint_state_cdr, simulated_theta_settling, SimulatedRun
from ipc_control.analysis import metrics
from ipc_control.bag.writer import BagRecorder
from ipc_control.cli import analyze as analyze_cli
from ipc_control.design.model import PAPER_K
from ipc_lmi.exit_status import EXIT_FAILED, EXIT_USAGE
from node_process import run_executable
import numpy as np
import pytest

SAMPLE_S = 0.005  # the 200 Hz sampling grid: an event lands on a sample, within SAMPLE_S / 2
# The report against the metrics of the same simulated samples, in this process: the bag
# holds them as exact float64 and integer-ns stamps, so only the times' round-off differs
# (~1e-15 s); 1e-9 is far above it and far below any real difference.
SAME_SAMPLES_S = 1e-9


def analyse(bag: Path, out: Path, *extra: str) -> dict:
    assert analyze_cli.main([str(bag), '--out', str(out), *extra]) == 0
    return json.loads((out / 'report.json').read_text())


def test_tilt_recovery_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = SimulatedRun(theta0=0.1, duration_s=6.0)
    report = analyse(run.write(tmp_path / 'run'), tmp_path / 'out')
    assert {p.name for p in (tmp_path / 'out').iterdir()} == {
        'report.json', 'report.md', 'response.png', 'timing.png'}
    (seg,) = report['segments']
    assert seg['kind'] == 'tilt_recovery' and seg['cause'] == 'control start'
    assert seg['t_start_s'] == pytest.approx(run.hold_s)
    t, theta = simulated_theta_settling(run)
    expected = metrics.tilt_recovery(t, np.zeros_like(t), theta, 0.0)
    m = seg['metrics']
    assert m['settling_time_s'] == pytest.approx(expected.settling_time_s, abs=SAME_SAMPLES_S)
    assert m['overshoot_deg'] == pytest.approx(expected.overshoot_deg, abs=SAME_SAMPLES_S)
    # design.md erratum 6: with the paper's K, from 0.1 rad: about 2.4 s, 1.26 deg, 6.5 V.
    # The linear model with the paper's printed K (no solver): 2.3467 s and 1.2509 deg to
    # round-off on any machine; the bands are the erratum's rounding plus a margin.
    assert 2.2 < m['settling_time_s'] < 2.6
    assert 1.1 < m['overshoot_deg'] < 1.4
    # The peak is the first command, K x0 = K[2] theta0 exactly (round-off only).
    assert m['peak_abs_voltage_v'] == pytest.approx(float(PAPER_K[2]) * 0.1, rel=1e-6)
    assert [row['result'] for row in seg['spec_table']] == ['pass', 'pass', 'pass']
    timing = report['loop_timing']
    # Receive times are integer-ns stamps plus fixed delays: rate and latency exact to
    # round-off.
    assert timing['commands']['rate_hz'] == pytest.approx(200.0, rel=1e-6)
    assert timing['commands']['long_intervals']['count'] == 0
    assert timing['state_to_command']['latency']['p50_ms'] == pytest.approx(0.5, abs=1e-6)
    assert timing['state_to_command']['states_without_command'] == 0
    printed = capsys.readouterr().out
    assert 'settling time' in printed and 'pass' in printed
    # Loop timing is on receive times; "gaps" is left to the recording check (plant stamps).
    assert 'loop (receive times):' in printed
    assert '0 missed cycles (0 command intervals > ' in printed
    text = (tmp_path / 'out' / 'report.md').read_text()
    assert 'max(2% |theta0|, 1 mrad)' in text and '![response](response.png)' in text


def test_segments_per_gain_and_set_point_change(tmp_path: Path) -> None:
    stiffer = [1.5 * k for k in PAPER_K]
    run = SimulatedRun(duration_s=12.0, gain_changes=[(6.0, stiffer)],
                       x_ref_changes=[(8.0, 0.1)])
    report = analyse(run.write(tmp_path / 'run', 'sqlite3'), tmp_path / 'out')
    causes = [(s['cause'], s['kind']) for s in report['segments']]
    assert causes == [('control start', 'tilt_recovery'), ('gain change', 'tilt_recovery'),
                      ('x_ref change', 'cart_step')]
    starts = [s['t_start_s'] - run.hold_s for s in report['segments']]
    assert starts == pytest.approx([0.0, 6.0, 8.0], abs=SAMPLE_S / 2)
    gain_seg, step_seg = report['segments'][1:]
    assert gain_seg['gain'] == pytest.approx(stiffer)  # float64 through the bag: exact
    assert gain_seg['verdict'] == 'not excited'
    assert step_seg['x_ref_m'] == 0.1 and step_seg['x_ref_before_m'] == 0.0
    step = step_seg['metrics']
    # step = x_ref - x at the step: the cart is back near 0 after the first recovery, well
    # within 1 mm (not a property of the arithmetic).
    assert step['step_m'] == pytest.approx(0.1, abs=1e-3)
    assert step['cart_undershoot_m'] > 0.0
    assert {r['metric']: r['result'] for r in step_seg['spec_table']}['rise time'] == 'fail'


def test_set_point_from_command_info_is_exact(tmp_path: Path) -> None:
    # command_info (the set-point of every command) is preferred over /diagnostics.
    run = SimulatedRun(duration_s=8.0, x_ref_changes=[(3.3, 0.1)], diagnostics_period_s=2.0)
    report = analyse(run.write(tmp_path / 'run', command_info=True), tmp_path / 'out')
    assert report['x_ref_source'] == '/controller/command_info (every command)'
    step = report['segments'][1]
    assert step['kind'] == 'cart_step'
    assert step['t_start_s'] - run.hold_s == pytest.approx(3.3, abs=SAMPLE_S / 2)


def test_lost_first_commands_start_the_segment_at_the_end_of_the_hold(tmp_path: Path) -> None:
    run = SimulatedRun(duration_s=6.0)
    full = analyse(run.write(tmp_path / 'full'), tmp_path / 'o_full')['segments'][0]
    late = analyse(run.write(tmp_path / 'late', drop_first_commands=14),
                   tmp_path / 'o_late')['segments'][0]
    assert late['unrecorded_commands'] == 14 and 'not in the bag' in late['note']
    # The same samples: the start and the settling time are those of the full bag (round-off).
    assert late['t_start_s'] == pytest.approx(full['t_start_s'])
    assert late['metrics']['settling_time_s'] == pytest.approx(
        full['metrics']['settling_time_s'])
    assert late['metrics']['peak_abs_voltage_v'] < full['metrics']['peak_abs_voltage_v']


@pytest.mark.ros
def test_executable_writes_the_report(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=3.0).write(tmp_path / 'run')
    result = run_executable('analyze', [str(bag)], timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'Traceback' not in result.stderr
    assert (tmp_path / 'run_analysis' / 'report.json').exists()
    assert 'state-to-command latency' in result.stdout


def bad_bags(tmp: Path) -> dict[str, Path]:
    good = SimulatedRun(duration_s=10.0).write(tmp / 'good')
    corrupt = tmp / 'corrupt'
    corrupt.mkdir()
    (corrupt / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  version: [\n')
    (corrupt / 'corrupt_0.mcap').write_bytes(np.random.default_rng(3).bytes(4096))
    truncated = tmp / 'truncated'
    shutil.copytree(good, truncated)
    data = (good / 'good.mcap').read_bytes()
    (truncated / 'good.mcap').write_bytes(data[:len(data) // 2])
    unfinished = tmp / 'unfinished'
    shutil.copytree(good, unfinished)
    (unfinished / 'metadata.yaml').unlink()
    return {'missing': tmp / 'missing', 'corrupt': corrupt, 'truncated': truncated,
            'unfinished': unfinished}


@pytest.mark.ros
def test_bad_inputs_get_one_line_and_exit_2(tmp_path: Path) -> None:
    for name, bag in bad_bags(tmp_path).items():
        result = run_executable('analyze', [str(bag), '--out', str(tmp_path / f'out_{name}')],
                                timeout=120)
        assert result.returncode == EXIT_USAGE, name  # bad input (ipc_lmi.exit_status)
        assert 'Traceback' not in result.stderr + result.stdout, name
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('analyze: bad input: '), (name, lines)


def test_unwritable_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = SimulatedRun(duration_s=2.0).write(tmp_path / 'run')
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder')
    assert analyze_cli.main([str(bag), '--out', str(blocker)]) == EXIT_USAGE
    assert 'cannot write the report' in capsys.readouterr().err


def test_recover_option_reads_a_killed_recording(tmp_path: Path) -> None:
    recorder = BagRecorder(tmp_path / 'live', 'mcap')
    recorder.create()
    recorder.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [])
    recorder.add_topic('/motor_voltage', 'std_msgs/msg/Float64', [])
    n = 400
    for k in range(n):
        stamp = k * 5_000_000
        recorder.write('/joint_states', stamp + 1000, joint_state_cdr(stamp, [0, 0, 0.1, 0]))
        recorder.write('/motor_voltage', stamp + 2000, float64_cdr(0.5))
    recorder.flush()
    # What a SIGKILL leaves: the flushed file, no footer, no metadata.yaml.
    shutil.copytree(tmp_path / 'live', tmp_path / 'killed')
    recorder.close()
    killed = [str(tmp_path / 'killed'), '--out', str(tmp_path / 'o1')]
    assert analyze_cli.main(killed) == EXIT_USAGE
    report = analyse(tmp_path / 'killed', tmp_path / 'o2', '--recover')
    assert report['bag']['topics']['/joint_states']['count'] == n


# The demo's live retune, Q = diag(400, 1, 2000, 1): the gain in use when the demo pushes.
RETUNED_K = [20.0, 21.879, 72.996, 11.556]
PUSH_N = 1.5


def simulated_push(run: SimulatedRun, t_push: float) -> dict:
    """Metrics of the push computed straight from the simulated signal (no bag), as JSON."""
    stamps, states, voltage, x_ref = run.simulate()
    k = run.push_index(t_push)
    t = (stamps[k:] - stamps[k]) / 1e9
    expected = metrics.disturbance_rejection(
        t, states[k:, 0], states[k:, 2], x_ref[k], PUSH_N).to_dict()
    theta = states[k:, 2]
    # Independent of the metrics module: the peak, and the last exit from the band.
    band = max(0.02 * np.max(np.abs(theta)), 1.0e-3)
    j = int(np.flatnonzero(np.abs(theta) > band)[-1])
    frac = (abs(theta[j]) - band) / (abs(theta[j]) - abs(theta[j + 1]))
    expected['brute_force'] = {
        'peak_abs_theta_deg': float(np.degrees(np.max(np.abs(theta)))),
        'settling_time_s': float(t[j] + frac * (t[j + 1] - t[j])),
        'peak_abs_x_m': float(np.max(np.abs(states[k:, 0] - x_ref[k]))),
        'peak_abs_voltage_v': float(np.max(np.abs(voltage[k:]))),
    }
    return expected


def test_a_push_received_late_is_placed_where_the_plant_says_it_acted(tmp_path: Path) -> None:
    """The recorder got the push 60 ms (12 states) late; the plant's report places it exactly."""
    run = SimulatedRun(theta0=0.1, duration_s=12.0, pushes=[(7.0, PUSH_N)])
    late = 60 * 10**6
    exact_stamp = run.simulate()[0][run.push_index(7.0)] / 1e9
    placed = {}
    for report_it in (False, True):
        bag = run.write(tmp_path / f'run{report_it}', push_receive_delay_ns=late,
                        push_report=report_it)
        report = analyse(bag, tmp_path / f'out{report_it}')
        (push_seg,) = [s for s in report['segments'] if s['kind'] == 'disturbance']
        placed[report_it] = push_seg['t_start_s']
        if report_it:
            m, expected = push_seg['metrics'], simulated_push(run, 7.0)
            assert m['peak_abs_theta_deg'] == pytest.approx(expected['peak_abs_theta_deg'],
                                                            abs=SAME_SAMPLES_S)
            assert m['settling_time_s'] == pytest.approx(expected['settling_time_s'],
                                                         abs=SAME_SAMPLES_S)
    first_stamp = run.simulate()[0][0] / 1e9
    assert placed[True] == pytest.approx(exact_stamp - first_stamp, abs=SAME_SAMPLES_S)
    # From the receive order alone the push lands about 12 states late (12 x 5 ms = 60 ms,
    # to two samples: it is popped at the next state after its receive time).
    assert placed[False] - placed[True] == pytest.approx(late / 1e9, abs=2 * SAMPLE_S)


def test_a_gain_message_received_late_starts_its_segment_at_the_new_version(
        tmp_path: Path) -> None:
    """command_info's gain versions place a gain change the recorder heard of 60 ms late."""
    run = SimulatedRun(theta0=0.1, duration_s=9.0, gain_changes=[(5.0, RETUNED_K)])
    late = 60 * 10**6
    starts = {}
    for info in (False, True):
        bag = run.write(tmp_path / f'run{info}', command_info=info, gain_receive_delay_ns=late)
        report = analyse(bag, tmp_path / f'out{info}')
        (seg,) = [s for s in report['segments'] if s['cause'] == 'gain change']
        assert seg['gain'] == pytest.approx(RETUNED_K)
        starts[info] = seg['t_start_s'] - run.hold_s
    # command_info places it on the very state: round-off of the stamps only.
    assert starts[True] == pytest.approx(5.0, abs=1e-6)
    # From the receive order alone the change lands about 12 states late (to two samples).
    assert starts[False] - starts[True] == pytest.approx(late / 1e9, abs=2 * SAMPLE_S)


def test_push_gets_its_own_disturbance_segment(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    # Demo-like: a retune while at rest, then a push that tilts the pendulum past 10 deg.
    run = SimulatedRun(theta0=0.1, duration_s=14.0, gain_changes=[(5.0, RETUNED_K)],
                       pushes=[(7.0, PUSH_N)])
    report = analyse(run.write(tmp_path / 'run'), tmp_path / 'out')
    assert report['bag']['topics']['/disturbance']['type'] == 'geometry_msgs/msg/Wrench'
    causes = [(s['cause'], s['kind']) for s in report['segments']]
    assert causes == [('control start', 'tilt_recovery'), ('gain change', 'tilt_recovery'),
                      ('disturbance', 'disturbance')]
    gain_seg, push_seg = report['segments'][1:]
    assert gain_seg['verdict'] == 'not excited'
    assert 'no tilt to recover from' in gain_seg['not_excited_reason']
    assert push_seg['t_start_s'] - run.hold_s == pytest.approx(7.0, abs=SAMPLE_S)
    assert push_seg['push_force_n'] == PUSH_N and push_seg['gain'] == pytest.approx(RETUNED_K)
    m, expected = push_seg['metrics'], simulated_push(run, 7.0)
    for key in ('peak_abs_theta_deg', 'peak_theta_deg', 'peak_time_s', 'settling_time_s',
                'peak_abs_x_m', 'peak_x_time_s', 'cart_settling_time_s', 'theta_band_deg'):
        assert m[key] == pytest.approx(expected[key], abs=SAME_SAMPLES_S), key
    # The same samples through independent arithmetic: round-off only.
    for key, value in expected['brute_force'].items():
        assert m[key] == pytest.approx(value, rel=1e-9), key
    # The linear model's answer, which the pybullet plant in the demo reproduces closely:
    # 10.52 deg and 2.727 s from the hard-coded K and push (no solver), to round-off.
    assert 10.0 < m['peak_abs_theta_deg'] < 11.0 and m['peak_theta_deg'] < 0.0
    assert 2.5 < m['settling_time_s'] < 3.0
    rows = {r['metric']: r['result'] for r in push_seg['spec_table']}
    assert rows == {'settling time': 'pass', 'peak tilt': 'fail', 'rise time': 'n/a'}
    assert push_seg['verdict'] == 'fails: peak tilt'
    printed = capsys.readouterr().out
    assert 'push +1.5 N at' in printed and 'peak tilt' in printed
    text = (tmp_path / 'out' / 'report.md').read_text()
    assert '## Segment 2: disturbance rejection (push +1.5 N at' in text
    assert 'not defined for a push' in text and 'Not excited: |theta0| =' in text


def test_small_push_meets_the_specification_with_rise_time_na(tmp_path: Path) -> None:
    run = SimulatedRun(theta0=0.1, duration_s=12.0, pushes=[(6.0, 1.0)])
    push_seg = analyse(run.write(tmp_path / 'run', 'sqlite3'), tmp_path / 'out')['segments'][1]
    assert push_seg['kind'] == 'disturbance'
    assert push_seg['verdict'] == 'meets the specification (rise time: n/a)'
    assert push_seg['metrics']['peak_abs_theta_deg'] < 10.0


def test_push_on_the_state_of_a_gain_change_names_the_segment(tmp_path: Path) -> None:
    # The gain message arrives just before the push, both after the same state.
    run = SimulatedRun(theta0=0.1, duration_s=10.0, gain_changes=[(5.0, RETUNED_K)],
                       pushes=[(5.0, PUSH_N), (8.0, 0.0)])
    segments = analyse(run.write(tmp_path / 'run'), tmp_path / 'out')['segments']
    # A zero force is no push: no segment.
    assert [s['cause'] for s in segments] == ['control start', 'disturbance']
    assert segments[1]['gain'] == pytest.approx(RETUNED_K)  # float64 through the bag: exact
    assert segments[1]['t_start_s'] - run.hold_s == pytest.approx(5.0, abs=SAMPLE_S)


def test_bag_without_the_disturbance_topic_analyses_as_before(tmp_path: Path) -> None:
    run = SimulatedRun(duration_s=12.0, gain_changes=[(6.0, RETUNED_K)])
    report = analyse(run.write(tmp_path / 'run'), tmp_path / 'out')
    assert '/disturbance' not in report['bag']['topics']
    assert [s['kind'] for s in report['segments']] == ['tilt_recovery', 'tilt_recovery']
    assert [s['push_force_n'] for s in report['segments']] == [None, None]
    t, theta = simulated_theta_settling(run)
    first = report['segments'][0]['metrics']
    expected = metrics.tilt_recovery(t[t < 6.0], np.zeros(int(np.sum(t < 6.0))),
                                     theta[t < 6.0], 0.0)
    assert first['settling_time_s'] == pytest.approx(expected.settling_time_s,
                                                     abs=SAME_SAMPLES_S)


def test_sim_time_receive_clock_gets_a_timing_caution(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    run = SimulatedRun(duration_s=2.0)
    plain = analyse(run.write(tmp_path / 'wall'), tmp_path / 'o_wall')
    assert plain['timing_note'] is None
    sim = analyse(run.write(tmp_path / 'sim', custom_data={
        'receive_clock': 'sim time (node clock at the callback)'}), tmp_path / 'o_sim')
    assert 'artefacts of that clock' in sim['timing_note']
    assert '**Caution**' in (tmp_path / 'o_sim' / 'report.md').read_text()
    assert 'artefacts of that clock' in capsys.readouterr().out


def test_a_sim_time_recorder_that_fell_behind_is_flagged(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = SimulatedRun(duration_s=4.0, pushes=[(3.0, PUSH_N)])
    sim = {'receive_clock': 'sim time (node clock at the callback)'}
    kept_up = analyse(run.write(tmp_path / 'ok', custom_data=sim), tmp_path / 'o_ok')
    assert kept_up['event_placement']['note'] is None
    # The recorder's joint_states backlog grows to 0.8 s: the states get later receive times.
    n = int(round((run.hold_s + run.duration_s) * 200.0))
    lag = np.linspace(0.0, 0.8e9, n).astype(np.int64)
    late = analyse(run.write(tmp_path / 'late', custom_data=sim, state_lag_ns=lag),
                   tmp_path / 'o_late')
    placement = late['event_placement']
    # The spread of receive time - stamp is the lag's 0.8 s range exactly, but in epoch seconds
    # (float64 ulp 2.4e-7 s at 1.7e9 s): 1e-3 is that round-off with room to spare.
    assert placement['uncertainty_s'] == pytest.approx(0.8, abs=1e-3)
    assert 'segment boundaries are unreliable' in placement['note']
    assert 'WARNING: the sim-time recorder fell behind' in capsys.readouterr().out
    assert '**Warning**' in (tmp_path / 'o_late' / 'report.md').read_text()
    # The push is placed early by about the lag at that time: the warning is warranted.
    push_start = late['segments'][-1]['t_start_s'] - run.hold_s
    assert push_start < 3.0 - 0.3


def test_a_second_of_joint_states_cut_out_is_reported_as_a_one_second_gap(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = SimulatedRun(duration_s=6.0, x_ref_changes=[(3.0, 0.1)])
    bag = run.write(tmp_path / 'cut', command_info=True, cut_states=(1.0, 2.0))
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out)]) == 0
    report = json.loads((out / 'report.json').read_text())
    recording = report['recording']
    assert not recording['lossless']
    [gap] = [g for g in recording['gaps'] if g['stream'] == '/joint_states']
    # 200 states at 200 Hz; the gap lies between the states before and after the cut. Its
    # ends are plant stamps (integer ns): exact to round-off.
    assert gap['missing'] == 200 and gap['duration_s'] == pytest.approx(1.0, abs=SAME_SAMPLES_S)
    hold = run.hold_s
    assert gap['start_s'] == pytest.approx(hold + 1.0 - 0.005, abs=SAME_SAMPLES_S)
    assert gap['end_s'] == pytest.approx(hold + 2.0, abs=SAME_SAMPLES_S)
    # The cut lies in the first segment (the tilt recovery), not in the cart step's window.
    first, step = report['segments'][:2]
    assert first['gaps'] and 'gaps' in first['gap_note']
    assert step['gaps'] == [] and step['gap_note'] is None
    printed = capsys.readouterr().out
    assert 'recording: 1 GAPS, 1.000 s of plant time missing' in printed
    assert '200 missing, 1.000 s' in printed
    assert '**Gaps**' in (out / 'report.md').read_text()
    assert analyze_cli.main([str(bag), '--out', str(out), '--strict']) == EXIT_FAILED


def test_a_complete_recording_has_no_gap_and_passes_strict(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=3.0).write(tmp_path / 'whole', command_info=True)
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out), '--strict']) == 0
    report = json.loads((out / 'report.json').read_text())
    assert report['recording']['lossless'] and report['recording']['gap_count'] == 0
    assert {s['stream'] for s in report['recording']['streams']} == {
        '/joint_states', '/motor_voltage', '/controller/command_info'}
    assert 'no gaps' in (out / 'report.md').read_text()


def test_lost_commands_are_a_gap_of_the_command_stream(tmp_path: Path) -> None:
    bag = SimulatedRun(duration_s=3.0).write(tmp_path / 'cut', cut_commands=(0.5, 0.6))
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out)]) == 0
    report = json.loads((out / 'report.json').read_text())
    [gap] = report['recording']['gaps']
    assert gap['stream'] == '/motor_voltage' and gap['missing'] == 20


def test_commands_ignored_during_the_hold_do_not_start_the_response(tmp_path: Path) -> None:
    # The plant held until enough subscribers listened and ignored the commands meanwhile:
    # the response starts at the end of the hold, and its settling time is the simulated one.
    run = SimulatedRun(theta0=0.1, duration_s=6.0, hold_s=2.0)
    bag = run.write(tmp_path / 'held', ignored_hold_commands=True)
    out = tmp_path / 'out'
    assert analyze_cli.main([str(bag), '--out', str(out)]) == 0
    report = json.loads((out / 'report.json').read_text())
    first = report['segments'][0]
    # The last held state is the one the first real command answers: 2.0 s minus one period
    # counts from 0 at the first state; the hold end is exact to the state.
    assert report['control_start_s'] == pytest.approx(run.hold_s, abs=SAME_SAMPLES_S)
    t, theta = simulated_theta_settling(run)
    expected = metrics.tilt_recovery(t, np.zeros_like(t), theta, 0.0).settling_time_s
    assert first['metrics']['settling_time_s'] == pytest.approx(expected, abs=SAME_SAMPLES_S)


def test_a_reset_ends_the_segment_and_the_response_starts_at_the_end_of_its_hold(
        tmp_path: Path) -> None:
    # Reset at 4 s after control start, held 0.5 s, released from the 0.1 rad tilt again: the
    # new response is measured from the last held state, like the first one.
    run = SimulatedRun(theta0=0.1, duration_s=10.0, reset=(4.0, 0.5))
    out = tmp_path / 'out'
    assert analyze_cli.main([str(run.write(tmp_path / 'reset')), '--out', str(out)]) == 0
    report = json.loads((out / 'report.json').read_text())
    first, second = report['segments']
    assert second['cause'] == 'hold end' and second['kind'] == 'tilt_recovery'
    # The hold's last state, the one the first effective command answers: 0.5 s (the first
    # hold) + 4.0 s + 0.5 s, as the first response starts at the end of the first hold.
    assert second['t_start_s'] == pytest.approx(run.hold_s + 4.5, abs=SAME_SAMPLES_S)
    assert first['t_start_s'] == pytest.approx(run.hold_s, abs=SAME_SAMPLES_S)
    # The first segment ends where the hold starts (the held stretch is no response), to one
    # 5 ms sample (the last state before the hold or the first held one).
    assert first['t_start_s'] + first['duration_s'] == pytest.approx(run.hold_s + 4.0,
                                                                     abs=0.0051)
    # Both releases start from the same tilt: the same recursion from the same state, so the
    # same numbers but for the time axis' round-off.
    assert second['metrics']['initial_theta_deg'] == pytest.approx(
        first['metrics']['initial_theta_deg'], abs=1e-12)
    assert second['metrics']['settling_time_s'] == pytest.approx(
        first['metrics']['settling_time_s'], abs=SAME_SAMPLES_S)
