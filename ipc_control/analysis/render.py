"""
The report of a run as text: the terminal table and the Markdown report.

Pure: formats the machine-readable report of ``ipc_control.analysis.segments.analyse``
(after ``clean_json``). The recording gaps are printed in the summary and beside the metrics
of every segment whose window holds one.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

from ipc_control.analysis import segments as analysis

RESPONSE_PNG = 'response.png'
TIMING_PNG = 'timing.png'
NO_GAIN = 'not in the bag (the gain file the controller loaded)'
KIND_TITLES = {'tilt_recovery': 'tilt recovery', 'cart_step': 'cart step',
               'disturbance': 'disturbance rejection'}


def clean_json(value: Any) -> Any:
    """Make a report JSON-safe: numpy scalars to Python, NaN and inf to None."""
    if isinstance(value, dict):
        return {str(k): clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    if hasattr(value, 'item') and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


def _cell(text: str) -> str:
    """Escape the pipes of |theta| for a Markdown table cell."""
    return text.replace('|', '\\|')


def _cause(seg: dict[str, Any]) -> str:
    if seg.get('push_force_n') is not None:
        return f'push {seg["push_force_n"]:+g} N at {seg["t_start_s"]:.3f} s'
    return f'{seg["cause"]} at {seg["t_start_s"]:.3f} s'


def _heading(seg: dict[str, Any]) -> str:
    return f'{_cause(seg)} ({seg["duration_s"]:.2f} s)'


def _gain(gain: Sequence[float] | None) -> str:
    return NO_GAIN if gain is None else '[' + ', '.join(f'{k:.4g}' for k in gain) + ']'


def _verdict_text(seg: dict[str, Any]) -> str:
    reason = seg.get('not_excited_reason')
    return f'{seg["verdict"]} ({reason})' if seg['verdict'] == 'not excited' and reason else (
        seg['verdict'])


def disturbance_summary(m: dict[str, Any]) -> str:
    """One sentence with a push's response figures (metrics.disturbance_rejection)."""
    return (f'theta at the push {_fmt(m["theta_at_push_deg"])} deg; peak tilt '
            f'{_fmt(m["peak_theta_deg"], 2)} deg at +{_fmt(m["peak_time_s"])} s; recovery '
            f'(|theta| <= {_fmt(m["theta_band_deg"])} deg for good) after '
            f'{_fmt(m["settling_time_s"])} s; cart peak excursion '
            f'{_fmt(1000.0 * m["peak_abs_x_m"], 1)} mm from x_ref at +'
            f'{_fmt(m["peak_x_time_s"])} s, back within '
            f'{_fmt(1000.0 * m["cart_band_m"], 1)} mm after {_fmt(m["cart_settling_time_s"])} s')


def terminal_table(report: dict[str, Any]) -> str:
    """Format the specification table of every segment, one line per metric."""
    head = f'{"seg":>3} {"kind":<14} {"metric":<14} {"spec":>8} {"value":>9} {"unit":<4} result'
    lines = [head, '-' * len(head)]
    placement = report.get('event_placement', {}).get('note')
    if placement:
        lines.insert(0, f'WARNING: {placement}')
    for row in analysis.summary_rows(report):
        lines.append(f'{row["segment"]:>3} {row["kind"]:<14} {row["metric"]:<14} '
                     f'{row["spec"]:>8} {_fmt(row["value"]):>9} {row["unit"]:<4} '
                     f'{row["result"]}')
    for seg in report['segments']:
        m = seg['metrics'] or {}
        lines.append(f'[{seg["index"]}] {_heading(seg)}: {_verdict_text(seg)}; peak |V| '
                     f'{_fmt(m.get("peak_abs_voltage_v"), 2)} V, energy '
                     f'{_fmt(m.get("control_energy_v2s"), 2)} V^2 s, final error x '
                     f'{_fmt(m.get("final_error_x_m"), 4)} m, theta '
                     f'{_fmt(m.get("final_error_theta_deg"), 3)} deg')
        if m.get('kind') == 'disturbance':
            lines.append(f'    {disturbance_summary(m)}')
        if seg.get('note'):
            lines.append(f'    note: {seg["note"]}')
        if seg.get('gap_note'):
            lines.append(f'    GAPS: {seg["gap_note"]}')
    lines += recording_lines(report) + missing_topic_lines(report)
    cmd = report['loop_timing']['commands']
    lat = report['loop_timing']['state_to_command']['latency']
    lines.append(f'loop: {cmd["count"]} commands at {_fmt(cmd["rate_hz"], 1)} Hz, interval p99 '
                 f'{_fmt(cmd["interval"]["p99_ms"], 2)} ms, {cmd["gaps"]["count"]} gaps; '
                 f'state-to-command latency p50 {_fmt(lat["p50_ms"], 2)} ms, p99 '
                 f'{_fmt(lat["p99_ms"], 2)} ms, max {_fmt(lat["max_ms"], 2)} ms')
    if report.get('timing_note'):
        lines.append(f'    note: {report["timing_note"]}')
    return '\n'.join(lines)


def markdown(report: dict[str, Any]) -> str:
    """Write the human report: bag, per-segment tables, timing, plots, definitions."""
    bag = report['bag']
    out = [f'# Run analysis: {Path(bag["path"]).name}', '',
           f'Bag `{bag["path"]}` ({bag["storage"]}, ros_distro {bag["ros_distro"]}), '
           f'{bag["duration_s"]:.2f} s of plant time; control starts at '
           f'{report["control_start_s"]:.3f} s. Set-point: {report["x_ref_source"]}.', '',
           '| topic | type | messages |', '|---|---|---|']
    out += [f'| {name} | {info["type"]} | {info["count"]} |'
            for name, info in sorted(bag['topics'].items())]
    out += ['', '## Recording', '']
    out += [f'- {line.strip()}' for line in recording_lines(report)]
    out += [f'- {line}' for line in missing_topic_lines(report)]
    out += ['', f'![response]({RESPONSE_PNG})', '']
    placement = report.get('event_placement', {}).get('note')
    if placement:
        out += [f'**Warning**: {placement}.', '']
    for seg in report['segments']:
        out += [f'## Segment {seg["index"]}: {KIND_TITLES.get(seg["kind"], seg["kind"])} '
                f'({_cause(seg)}, {seg["duration_s"]:.2f} s long)', '',
                f'Gain K = {_gain(seg["gain"])}, x_ref = {seg["x_ref_m"]:g} m. '
                f'**{seg["verdict"]}**', '']
        if seg['verdict'] == 'not excited' and seg.get('not_excited_reason'):
            out += [f'Not excited: {seg["not_excited_reason"]}. Every row is n/a; the values '
                    'are shown for information only.', '']
        if seg.get('note'):
            out += [f'Note: {seg["note"]}.', '']
        if seg.get('gap_note'):
            out += [f'**Gaps**: {seg["gap_note"]}.', '']
        if (seg['metrics'] or {}).get('kind') == 'disturbance':
            out += [f'Response to the push: {disturbance_summary(seg["metrics"])}.', '']
        if seg['spec_table']:
            out += ['| metric | definition | spec | measured | result |', '|---|---|---|---|---|']
            out += [f'| {r["metric"]} | {_cell(r["definition"])} | {r["spec"]} {r["unit"]} | '
                    f'{_fmt(r["value"])} {r["unit"]} | {r["result"]} |'
                    for r in seg['spec_table']]
            m = seg['metrics']
            out += ['', f'Peak |V| {_fmt(m["peak_abs_voltage_v"], 2)} V, control energy '
                    f'{_fmt(m["control_energy_v2s"], 3)} V^2 s, final errors: x '
                    f'{_fmt(m["final_error_x_m"], 4)} m, theta '
                    f'{_fmt(m["final_error_theta_deg"], 3)} deg (mean of the last '
                    f'{m["final_window_s"]:g} s).', '']
    timing = report['loop_timing']
    cmd, lat = timing['commands'], timing['state_to_command']['latency']
    out += ['## Loop timing (receive times)', '']
    if report.get('timing_note'):
        out += [f'**Caution**: {report["timing_note"]}.', '']
    out += [f'![timing]({TIMING_PNG})', '',
            '| quantity | p50 | p90 | p99 | max |', '|---|---|---|---|---|',
            f'| command interval (ms) | {_fmt(cmd["interval"]["p50_ms"], 2)} | '
            f'{_fmt(cmd["interval"]["p90_ms"], 2)} | {_fmt(cmd["interval"]["p99_ms"], 2)} | '
            f'{_fmt(cmd["interval"]["max_ms"], 2)} |',
            f'| state-to-command latency (ms) | {_fmt(lat["p50_ms"], 2)} | '
            f'{_fmt(lat["p90_ms"], 2)} | {_fmt(lat["p99_ms"], 2)} | {_fmt(lat["max_ms"], 2)} |',
            '', f'Command rate {_fmt(cmd["rate_hz"], 2)} Hz over {cmd["count"]} commands; '
            f'{cmd["gaps"]["count"]} gaps (> {_fmt(cmd["gaps"].get("threshold_ms"), 2)} ms). '
            f'States without a command: '
            f'{timing["state_to_command"]["states_without_command"]}; commands repeating a '
            f'state: {timing["state_to_command"]["commands_repeating_a_state"]}.', '']
    for key, text in timing['definitions'].items():
        out.append(f'- {key}: {text}')
    out += ['', '## Definitions', '']
    for key, text in report['definitions'].items():
        if isinstance(text, dict):
            out.append(f'- {key}:')
            out += [f'  - {k}: {v}' for k, v in text.items()]
        else:
            out.append(f'- {key}: {text}')
    non_ok = report['diagnostics']['non_ok']
    if non_ok:
        out += ['', '## Diagnostics (non-OK)', '']
        out += [f'- {d["name"]} level {d["level"]}: {d["message"]} (first at '
                f'{d["first_at_s"]:.2f} s, {d["count"]}x)' for d in non_ok]
    return '\n'.join(out) + '\n'


def recording_lines(report: dict[str, Any]) -> list[str]:
    """One line on what the recording lost (or that it lost nothing), then one per gap."""
    rec = report['recording']
    if rec['lossless']:
        checked = ', '.join(f'{s["stream"]} {s["samples"]}' for s in rec['streams'])
        return [f'recording: no gaps ({checked} samples checked)']
    lines = [f'recording: {rec["gap_count"]} GAPS, {rec["missing_s"]:.3f} s of plant time '
             'missing in all']
    lines += [f'    {g["stream"]}: {g["missing"]} missing, {g["duration_s"]:.3f} s, between '
              f'{g["start_s"]:.3f} s and {g["end_s"]:.3f} s' for g in rec['gaps']]
    return lines


def missing_topic_lines(report: dict[str, Any]) -> list[str]:
    """Return a line per optional topic the bag lacks, with what the analysis did instead."""
    return [f'missing topic {m["topic"]}: {m["fallback"]}' for m in report['missing_topics']]
