"""
PNG plots of a run, drawn on matplotlib's Agg canvas without pyplot state.

``response.png``: x, theta and V against time with the specification bands, settling
deadline, rise and overshoot marks and the segment markers; ``timing.png``: the loop-timing
distributions.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ipc_control.analysis import find_segments, Segment, state_index
from ipc_control.bag_reader import BagData
from matplotlib.figure import Figure
import numpy as np

# Long series are drawn as a min/max envelope of this many bins (an hour at 200 Hz is 720k).
MAX_POINTS = 20_000
DPI = 110
RESPONSE_SIZE_IN = (11.0, 8.5)
TIMING_SIZE_IN = (11.0, 4.0)
HIST_BINS = 60
LABEL_STEP = 0.09
LABEL_ROWS = 3
COLORS = {'signal': '#1f77b4', 'ref': '#444444', 'band': '#2ca02c', 'limit': '#d62728',
          'event': '#9467bd'}


def envelope(t: np.ndarray, y: np.ndarray,
             max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Decimate to min/max pairs per bin so that peaks survive in the drawing."""
    if t.size <= max_points:
        return t, y
    bins = max_points // 2
    edges = np.linspace(0, t.size, bins + 1).astype(int)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    tt = np.repeat(t[edges[:-1]], 2)
    yy = np.column_stack([lo, hi]).ravel()
    return tt, yy


def _mark_segments(axes: list[Any], t0: float, bag: BagData, segments: list[Segment]) -> None:
    js = bag.joint_states
    for seg in segments:
        t = js.t_stamp[seg.i_start] - t0
        if seg.cause == 'gain change':
            label = 'K=[' + ', '.join(f'{k:.3g}' for k in seg.gain) + ']'
        elif seg.cause == 'x_ref change':
            label = f'x_ref -> {seg.x_ref:g} m'
        else:
            label = seg.cause
        for ax in axes:
            ax.axvline(t, color=COLORS['event'], linestyle='--', linewidth=1.0)
        height = 1.0 - LABEL_STEP * (seg.index % LABEL_ROWS)
        axes[0].annotate(f'[{seg.index}] {label}', (t, height),
                         xycoords=('data', 'axes fraction'), xytext=(3, -3),
                         textcoords='offset points', va='top', fontsize=7,
                         color=COLORS['event'])


def _spec_overlays(ax_x: Any, ax_th: Any, t0: float, bag: BagData, seg_report: dict[str, Any],
                   seg: Segment, spec: dict[str, float]) -> None:
    """Band, settling deadline and marks of t_s, rise interval and overshoot of a segment."""
    js = bag.joint_states
    m = seg_report.get('metrics')
    if not m or not m['excited']:
        return
    first = seg.index == 0
    t_a = js.t_stamp[seg.i_start] - t0
    t_b = js.t_stamp[max(seg.i_end - 1, seg.i_start)] - t0
    if m['kind'] == 'tilt_recovery':
        ax, band, centre = ax_th, m['theta_band_deg'], 0.0
        start = m['initial_theta_deg']
    else:
        ax, band, centre = ax_x, m['x_band_m'], seg.x_ref
        start = m['initial_x_m']
    ax.fill_between([t_a, t_b], centre - band, centre + band, color=COLORS['band'],
                    alpha=0.3, linewidth=0, label='settling band (2%)' if first else None)
    deadline = t_a + spec['settling_time_s']
    if deadline <= t_b:
        ax.axvline(deadline, color=COLORS['limit'], linestyle=':', linewidth=1.2,
                   label=f'settling deadline ({spec["settling_time_s"]:g} s)' if first else None)
    if m['settling_time_s'] is not None:
        ts = t_a + m['settling_time_s']
        ax.plot([ts], [centre], marker='v', color=COLORS['band'], markersize=8)
        ax.annotate(f't_s = {m["settling_time_s"]:.2f} s', (ts, centre), xytext=(4, -14),
                    textcoords='offset points', fontsize=8, color=COLORS['band'])
    if m['t10_s'] is not None and m['t90_s'] is not None:
        level = start + 0.5 * (centre - start)
        ax.plot([t_a + m['t10_s'], t_a + m['t90_s']], [level, level], color=COLORS['limit'],
                linewidth=3, solid_capstyle='butt')
        ax.annotate(f'rise {m["rise_time_s"]:.3f} s (< {spec["rise_time_s"]:g})',
                    (t_a + m['t90_s'], level), xytext=(6, 0), textcoords='offset points',
                    va='center', fontsize=8, color=COLORS['limit'])
    if m['kind'] == 'tilt_recovery' and m['overshoot_time_s'] is not None:
        peak = -math.copysign(m['overshoot_deg'], start)
        ax.plot([t_a + m['overshoot_time_s']], [peak], marker='o', color=COLORS['limit'])
        ax.annotate(f'overshoot {m["overshoot_deg"]:.2f} deg (< {spec["overshoot_deg"]:g})',
                    (t_a + m['overshoot_time_s'], peak), xytext=(8, -4),
                    textcoords='offset points', fontsize=8, color=COLORS['limit'])


def response_plot(bag: BagData, report: dict[str, Any], path: Path) -> Path:
    """Draw x, theta (deg) and V against time with bands, spec lines and segment markers."""
    js = bag.joint_states
    t0 = float(js.t_stamp[0])
    t = js.t_stamp - t0
    segments = find_segments(bag, _x_ref_default(report))
    fig = Figure(figsize=RESPONSE_SIZE_IN, dpi=DPI, layout='constrained')
    ax_x, ax_th, ax_v = fig.subplots(3, 1, sharex=True)
    ax_x.plot(*envelope(t, js.x), color=COLORS['signal'], linewidth=1.0, label='x')
    ref_t = [js.t_stamp[s.i_start] - t0 for s in segments] + [t[-1]]
    ref_v = [s.x_ref for s in segments] + [segments[-1].x_ref]
    ax_x.step(ref_t, ref_v, where='post', color=COLORS['ref'], linestyle='--', linewidth=1.0,
              label='x_ref')
    ax_th.plot(*envelope(t, np.degrees(js.theta)), color=COLORS['signal'], linewidth=1.0,
               label='theta')
    ax_th.axhline(0.0, color=COLORS['ref'], linewidth=0.6)
    cmd = state_index(js.t_recv, bag.voltage.t_recv)
    ax_v.step(*envelope(js.t_stamp[cmd] - t0, bag.voltage.values), where='post',
              color=COLORS['signal'], linewidth=0.8, label='V')
    for seg, seg_report in zip(segments, report['segments']):
        _spec_overlays(ax_x, ax_th, t0, bag, seg_report, seg, report['specification'])
    _mark_segments([ax_x, ax_th, ax_v], t0, bag, segments)
    ax_x.set_ylabel('cart x (m)')
    ax_th.set_ylabel('theta (deg)')
    ax_v.set_ylabel('motor voltage (V)')
    ax_v.set_xlabel('plant time since the first state (s)')
    for ax in (ax_x, ax_th, ax_v):
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    verdicts = '; '.join(f'[{s["index"]}] {s["verdict"]}' for s in report['segments'][:4])
    more = '' if len(report['segments']) <= 4 else f' (+{len(report["segments"]) - 4} more)'
    fig.suptitle(f'{bag.path.name}: {verdicts}{more}', fontsize=10)
    fig.savefig(path)
    return path


def timing_plot(bag: BagData, report: dict[str, Any], path: Path) -> Path:
    """Histograms of command intervals and state-to-command latency (log counts)."""
    js = bag.joint_states
    fig = Figure(figsize=TIMING_SIZE_IN, dpi=DPI, layout='constrained')
    ax_i, ax_l = fig.subplots(1, 2)
    intervals = np.diff(bag.voltage.t_recv) * 1000.0
    cmd = np.searchsorted(js.t_recv, bag.voltage.t_recv, side='right') - 1
    valid = cmd >= 0
    latency = (bag.voltage.t_recv[valid] - js.t_recv[cmd[valid]]) * 1000.0
    timing = report['loop_timing']
    for ax, data, title, stats in (
            (ax_i, intervals, 'command interval (ms)', timing['commands']['interval']),
            (ax_l, latency, 'state-to-command latency (ms)',
             timing['state_to_command']['latency'])):
        if data.size:
            ax.hist(data, bins=HIST_BINS, color=COLORS['signal'], log=True)
        if stats.get('p99_ms') is not None:
            ax.axvline(stats['p50_ms'], color=COLORS['ref'], linestyle='--', label='p50')
            ax.axvline(stats['p99_ms'], color=COLORS['limit'], linestyle=':', label='p99')
            ax.legend(fontsize=8)
        ax.set_xlabel(title)
        ax.set_ylabel('count')
        ax.grid(True, alpha=0.3)
    rate = timing['commands']['rate_hz']
    fig.suptitle(f'{bag.path.name}: command rate '
                 f'{"n/a" if rate is None or not math.isfinite(rate) else f"{rate:.1f} Hz"}, '
                 f'{timing["commands"]["gaps"]["count"]} gaps', fontsize=10)
    fig.savefig(path)
    return path


def _x_ref_default(report: dict[str, Any]) -> float:
    return float(report.get('x_ref_default_m', 0.0))
