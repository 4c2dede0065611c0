"""
The report of a run as text: the terminal table and the Markdown report.

Pure: formats the typed report of ``ipc_control.analysis.report.analyse``. The recording
gaps are printed in the summary and beside the metrics of every segment whose window holds
one.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from ipc_control.analysis import metrics
from ipc_control.analysis.loop_timing import DEFINITIONS as TIMING_DEFINITIONS, LONG_FACTOR
from ipc_control.analysis.report import DEFINITIONS, missing_seconds, RunReport, summary_rows
from ipc_control.analysis.segment_report import SegmentReport

RESPONSE_PNG = 'response.png'
TIMING_PNG = 'timing.png'
NO_GAIN = 'not in the bag (the gain file the controller loaded)'
KIND_TITLES = {'tilt_recovery': 'tilt recovery', 'cart_step': 'cart step',
               'disturbance': 'disturbance rejection'}


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


def _cell(text: str) -> str:
    """Escape the pipes of |theta| for a Markdown table cell."""
    return text.replace('|', '\\|')


def _cause(seg: SegmentReport) -> str:
    if seg.push_force_n is not None:
        return f'push {seg.push_force_n:+g} N at {seg.t_start_s:.3f} s'
    return f'{seg.cause} at {seg.t_start_s:.3f} s'


def _heading(seg: SegmentReport) -> str:
    return f'{_cause(seg)} ({seg.duration_s:.2f} s)'


def _gain(gain: Sequence[float] | None) -> str:
    return NO_GAIN if gain is None else '[' + ', '.join(f'{k:.4g}' for k in gain) + ']'


def _verdict_text(seg: SegmentReport) -> str:
    reason = seg.not_excited_reason
    return f'{seg.verdict} ({reason})' if seg.verdict == 'not excited' and reason else (
        seg.verdict)


def disturbance_summary(m: metrics.DisturbanceRejection) -> str:
    """One sentence with a push's response figures."""
    return (f'theta at the push {_fmt(m.theta_at_push_deg)} deg; peak tilt '
            f'{_fmt(m.peak_theta_deg, 2)} deg at +{_fmt(m.peak_time_s)} s; recovery '
            f'(|theta| <= {_fmt(m.theta_band_deg)} deg for good) after '
            f'{_fmt(m.settling_time_s)} s; cart peak excursion '
            f'{_fmt(1000.0 * m.peak_abs_x_m, 1)} mm from x_ref at +'
            f'{_fmt(m.peak_x_time_s)} s, back within '
            f'{_fmt(1000.0 * m.cart_band_m, 1)} mm after {_fmt(m.cart_settling_time_s)} s')


def _effort_line(seg: SegmentReport) -> str:
    effort, final = seg.effort, seg.final
    return (f'peak |V| {_fmt(effort and effort.peak_abs_voltage_v, 2)} V, energy '
            f'{_fmt(effort and effort.control_energy_v2s, 2)} V^2 s, final error x '
            f'{_fmt(final and final.final_error_x_m, 4)} m, theta '
            f'{_fmt(final and final.final_error_theta_deg, 3)} deg')


def terminal_table(report: RunReport) -> str:
    """Format the specification table of every segment, one line per metric."""
    head = f'{"seg":>3} {"kind":<14} {"metric":<14} {"spec":>8} {"value":>9} {"unit":<4} result'
    lines = [head, '-' * len(head)]
    placement = report.event_placement.note
    if placement:
        lines.insert(0, f'WARNING: {placement}')
    for item in summary_rows(report):
        row = item.row
        lines.append(f'{item.segment:>3} {item.kind:<14} {row.metric:<14} '
                     f'{row.spec:>8} {_fmt(row.value):>9} {row.unit:<4} {row.result}')
    for seg in report.segments:
        lines.append(f'[{seg.index}] {_heading(seg)}: {_verdict_text(seg)}; '
                     f'{_effort_line(seg)}')
        if isinstance(seg.response, metrics.DisturbanceRejection):
            lines.append(f'    {disturbance_summary(seg.response)}')
        if seg.note:
            lines.append(f'    note: {seg.note}')
        if seg.latch_note:
            lines.append(f'    {seg.latch_note}')
        if seg.gap_note:
            lines.append(f'    GAPS: {seg.gap_note}')
    lines += [f'segment {note}' for note in report.segment_notes]
    lines += recording_lines(report) + latched_lines(report) + missing_topic_lines(report)
    if report.diagnostics_source.note:
        lines.append(f'diagnostics: {report.diagnostics_source.note}')
    cmd = report.loop_timing.commands
    lat = report.loop_timing.state_to_command.latency
    # Receive-time intervals, not plant time: "gaps" is kept for the recording check above.
    lines.append(f'loop (receive times): {cmd.count} commands at {_fmt(cmd.rate_hz, 1)} Hz, '
                 f'interval p99 {_fmt(cmd.interval.p99_ms, 2)} ms, {missed_cycles_text(report)}'
                 f'; state-to-command latency p50 {_fmt(lat.p50_ms, 2)} ms, p99 '
                 f'{_fmt(lat.p99_ms, 2)} ms, max {_fmt(lat.max_ms, 2)} ms')
    if report.timing_note:
        lines.append(f'    note: {report.timing_note}')
    return '\n'.join(lines)


def _segment_markdown(seg: SegmentReport) -> list[str]:
    out = [f'## Segment {seg.index}: {KIND_TITLES.get(seg.kind, seg.kind)} '
           f'({_cause(seg)}, {seg.duration_s:.2f} s long)', '',
           f'Gain K = {_gain(seg.gain)}, x_ref = {seg.x_ref_m:g} m. **{seg.verdict}**', '']
    if seg.verdict == 'not excited' and seg.not_excited_reason:
        out += [f'Not excited: {seg.not_excited_reason}. Every row is n/a; the values '
                'are shown for information only.', '']
    if seg.note:
        out += [f'Note: {seg.note}.', '']
    if seg.latch_note:
        out += [f'{seg.latch_note[0].upper()}{seg.latch_note[1:]}.', '']
    if seg.gap_note:
        out += [f'**Gaps**: {seg.gap_note}.', '']
    if isinstance(seg.response, metrics.DisturbanceRejection):
        out += [f'Response to the push: {disturbance_summary(seg.response)}.', '']
    if seg.spec_table and seg.effort is not None and seg.final is not None:
        out += ['| metric | definition | spec | measured | result |', '|---|---|---|---|---|']
        out += [f'| {r.metric} | {_cell(r.definition)} | {r.spec} {r.unit} | '
                f'{_fmt(r.value)} {r.unit} | {r.result} |' for r in seg.spec_table]
        out += ['', f'Peak |V| {_fmt(seg.effort.peak_abs_voltage_v, 2)} V, control energy '
                f'{_fmt(seg.effort.control_energy_v2s, 3)} V^2 s, final errors: x '
                f'{_fmt(seg.final.final_error_x_m, 4)} m, theta '
                f'{_fmt(seg.final.final_error_theta_deg, 3)} deg (mean of the last '
                f'{seg.final.final_window_s:g} s).', '']
    return out


def markdown(report: RunReport) -> str:
    """Write the human report: bag, per-segment tables, timing, plots, definitions."""
    bag = report.bag
    out = [f'# Run analysis: {Path(bag.path).name}', '',
           f'Bag `{bag.path}` ({bag.storage}, ros_distro {bag.ros_distro}), '
           f'{bag.duration_s:.2f} s of plant time; control starts at '
           f'{report.control_start_s:.3f} s. Set-point: {report.x_ref_source}.', '',
           '| topic | type | messages |', '|---|---|---|']
    out += [f'| {name} | {info["type"]} | {info["count"]} |'
            for name, info in sorted(bag.topics.items())]
    out += ['', '## Recording', '']
    out += [f'- {line.strip()}' for line in recording_lines(report) + latched_lines(report)]
    out += [f'- {line}' for line in missing_topic_lines(report)]
    out += [f'- segment {note}' for note in report.segment_notes]
    if report.diagnostics_source.note:
        out += [f'- diagnostics: {report.diagnostics_source.note}']
    out += ['', f'![response]({RESPONSE_PNG})', '']
    if report.event_placement.note:
        out += [f'**Warning**: {report.event_placement.note}.', '']
    for seg in report.segments:
        out += _segment_markdown(seg)
    out += _timing_markdown(report)
    out += ['', '## Definitions', '']
    for key, text in DEFINITIONS.items():
        if isinstance(text, dict):
            out.append(f'- {key}:')
            out += [f'  - {k}: {v}' for k, v in text.items()]
        else:
            out.append(f'- {key}: {text}')
    if report.non_ok:
        out += ['', '## Diagnostics (non-OK)', '']
        out += [f'- {d.name} level {d.level}: {d.message} (first at '
                f'{d.first_at_s:.2f} s, {d.count}x)' for d in report.non_ok]
    return '\n'.join(out) + '\n'


def _timing_markdown(report: RunReport) -> list[str]:
    timing = report.loop_timing
    cmd, lat = timing.commands, timing.state_to_command.latency
    out = ['## Loop timing (receive times)', '']
    if report.timing_note:
        out += [f'**Caution**: {report.timing_note}.', '']
    out += [f'![timing]({TIMING_PNG})', '',
            '| quantity | p50 | p90 | p99 | max |', '|---|---|---|---|---|',
            f'| command interval (ms) | {_fmt(cmd.interval.p50_ms, 2)} | '
            f'{_fmt(cmd.interval.p90_ms, 2)} | {_fmt(cmd.interval.p99_ms, 2)} | '
            f'{_fmt(cmd.interval.max_ms, 2)} |',
            f'| state-to-command latency (ms) | {_fmt(lat.p50_ms, 2)} | '
            f'{_fmt(lat.p90_ms, 2)} | {_fmt(lat.p99_ms, 2)} | {_fmt(lat.max_ms, 2)} |',
            '', f'Command rate {_fmt(cmd.rate_hz, 2)} Hz over {cmd.count} commands; '
            f'{missed_cycles_text(report)} ({LONG_FACTOR:g} x the median interval). '
            f'States without a command: {timing.state_to_command.states_without_command}; '
            f'commands repeating a state: '
            f'{timing.state_to_command.commands_repeating_a_state}.', '']
    out += [f'- {key}: {text}' for key, text in TIMING_DEFINITIONS.items()]
    return out


def recording_lines(report: RunReport) -> list[str]:
    """One line on what the recording lost (or that it lost nothing), then one per gap."""
    rec = report.recording
    if rec.lossless:
        checked = ', '.join(f'{s.stream} {s.samples}' for s in rec.streams)
        return [f'recording: no gaps ({checked} samples checked)']
    lines = [f'recording: {len(rec.gaps)} GAPS, {missing_seconds(rec):.3f} s of plant time '
             'missing in all']
    lines += [f'    {g.stream}: {g.missing} missing, {g.duration_s:.3f} s, between '
              f'{g.start_s:.3f} s and {g.end_s:.3f} s' for g in rec.gaps]
    return lines


def latched_lines(report: RunReport) -> list[str]:
    """One line per latched fault of the controller: its silence is no loss."""
    return [f'latched: {item.text}' for item in report.latched]


def missed_cycles_text(report: RunReport) -> str:
    """Return the missed cycles: from the receive times, and as the controller counted them."""
    long = report.loop_timing.commands.long_intervals
    if report.recording.lockstep:
        return (f'{long.count} command intervals > {_fmt(long.threshold_ms, 2)} ms (lockstep: '
                "the loop runs at the plant's pace, no timer cycle to miss)")
    text = (f'{long.missed_cycles} missed cycles ({long.count} command intervals > '
            f'{_fmt(long.threshold_ms, 2)} ms)')
    if report.controller_missed_cycles is not None:
        text += f", {report.controller_missed_cycles} by the controller's count"
    runs = report.recording.unanswered_runs
    if runs:
        text += (f'; {sum(r.missing for r in runs)} states unanswered in {len(runs)} runs '
                 '(a timer loop answers the newest state it has)')
    return text


def missing_topic_lines(report: RunReport) -> list[str]:
    """Return a line per optional topic the bag lacks, with what the analysis did instead."""
    return [f'missing topic {m.topic}: {m.fallback}' for m in report.missing_topics]
