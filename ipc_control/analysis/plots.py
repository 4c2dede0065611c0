"""
PNG plots of a run, drawn on matplotlib's Agg canvas without pyplot state.

``response.png``: x, theta and V against time with the specification bands, settling
deadline, rise and overshoot marks, the segment markers (gain and set-point changes dashed,
pushes dash-dotted in orange; their labels stacked in rows so that none overlaps another),
the latched intervals shaded and, after a push, its peak tilt, recovery time and peak cart
excursion; ``timing.png``: the loop-timing distributions on a robust range (the outliers
beyond it are counted in the axis title, not drawn).
"""
from __future__ import annotations

import math
from pathlib import Path
import textwrap
from typing import Any

from ipc_control.analysis.loop_timing import kept_intervals
from ipc_control.analysis.metrics import (
    CartStep, DisturbanceRejection, Specification, TiltRecovery)
from ipc_control.analysis.render import missed_cycles_text
from ipc_control.analysis.report import RunReport, silent_command_intervals
from ipc_control.analysis.segment_report import SegmentReport
from ipc_control.analysis.segments import (
    CAUSE_DISTURBANCE, CAUSE_GAIN, CAUSE_X_REF, command_states, find_segments,
    latched_intervals, Segment)
from ipc_control.bag.reader import BagData
from ipc_lmi.errors import IpcLmiError
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

# Long series are drawn as a min/max envelope of this many bins (an hour at 200 Hz is 720k).
MAX_POINTS = 20_000
DPI = 110
RESPONSE_SIZE_IN = (11.0, 8.5)
TIMING_SIZE_IN = (11.0, 4.0)
HIST_BINS = 60
TITLE_WIDTH = 120  # characters per line of a figure title at fontsize 10 on 11 inches
# The histograms' range: these percentiles, widened by ROBUST_PAD of their span (or of the
# values' size); points outside are counted, not drawn (one 100 s silence squashes the rest).
ROBUST_PERCENTILES = (0.5, 99.5)
ROBUST_PAD = 0.1
# Segment labels: the next row down this many points when a label would overlap another.
LABEL_ROW_PT = 11.0
LABEL_MARGIN_PX = 2.0
# Free space above the cart's curve for the segment labels, and around theta for the marks
# (fractions of the data range).
LABEL_HEADROOM = 0.45
THETA_MARGIN = 0.12
COLORS = {'signal': '#1f77b4', 'ref': '#444444', 'band': '#2ca02c', 'limit': '#d62728',
          'event': '#9467bd', 'push': '#ff7f0e', 'latched': '#7f7f7f'}
# Labels on a translucent white box stay readable over curves and grid lines.
LABEL_BOX = {'boxstyle': 'round,pad=0.15', 'facecolor': 'white', 'edgecolor': 'none',
             'alpha': 0.75}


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


def _segment_label(seg: Segment) -> str:
    if seg.cause == CAUSE_GAIN:
        if seg.gain is None:  # a gain segment starts at a gain
            raise IpcLmiError('a gain segment without its gain')
        return 'K=[' + ', '.join(f'{k:.3g}' for k in seg.gain) + ']'
    if seg.cause == CAUSE_X_REF:
        return f'x_ref -> {seg.x_ref:g} m'
    if seg.cause == CAUSE_DISTURBANCE:
        return f'push {seg.push_force:+g} N'
    return seg.cause


def place_labels(fig: Figure, ax: Any, items: list[tuple[float, str, str]]) -> list[Any]:
    """
    Label x positions at the top of ``ax``, each in the first row where it overlaps no other.

    ``items``: (x in data units, text, colour); returns the labels' window extents. Call it
    after the figure's layout is final (a draw), so that the extents measured are drawn.
    """
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    renderer = canvas.get_renderer()
    placed: list[Any] = []
    for x, text, color in sorted(items, key=lambda item: item[0]):
        row = 0
        while True:
            label = ax.annotate(text, (x, 1.0), xycoords=('data', 'axes fraction'),
                                xytext=(3, -3 - LABEL_ROW_PT * row), textcoords='offset points',
                                va='top', fontsize=8, color=color, bbox=LABEL_BOX)
            label.set_in_layout(False)
            box = label.get_window_extent(renderer).padded(LABEL_MARGIN_PX)
            if not any(box.overlaps(other) for other in placed):
                break
            label.remove()
            row += 1
        placed.append(box)
    return placed


def _mark_segments(axes: list[Any], t0: float, bag: BagData,
                   segments: list[Segment]) -> list[tuple[float, str, str]]:
    """Vertical line at every segment start on each axis; return the labels to place."""
    js = bag.joint_states
    labels = []
    for seg in segments:
        t = js.t_stamp[seg.i_start] - t0
        push = seg.cause == CAUSE_DISTURBANCE
        color = COLORS['push'] if push else COLORS['event']
        for ax in axes:
            ax.axvline(t, color=color, linestyle='-.' if push else '--',
                       linewidth=1.4 if push else 1.0)
        labels.append((float(t), f'[{seg.index}] {_segment_label(seg)}', color))
    return labels


def _shade_latched(axes: list[Any], report: RunReport, t_end: float) -> None:
    """Shade each latched interval (no control there) on every axis."""
    for n, item in enumerate(report.latched):
        end = t_end if item.rearmed_at_s is None else item.rearmed_at_s
        for ax in axes:
            ax.axvspan(item.latched_at_s, end, color=COLORS['latched'], alpha=0.15,
                       linewidth=0, label=f'fault latched ({item.fault})' if not n else None)


def _label(ax: Any, text: str, xy: tuple[float, float], offset: tuple[float, float],
           color: str, **kwargs: Any) -> None:
    ax.annotate(text, xy, xytext=offset, textcoords='offset points', fontsize=8, color=color,
                bbox=LABEL_BOX, **kwargs)


def _spec_overlays(ax_x: Any, ax_th: Any, t0: float, bag: BagData, seg_report: SegmentReport,
                   seg: Segment, spec: Specification, legend: set[str]) -> None:
    """Band, settling deadline and marks of t_s, rise interval and overshoot of a segment."""
    js = bag.joint_states
    m = seg_report.response
    if m is None or not m.excited:
        return
    t_a = js.t_stamp[seg.i_start] - t0
    t_b = js.t_stamp[max(seg.i_end - 1, seg.i_start)] - t0
    if isinstance(m, CartStep):
        ax, band, centre, start = ax_x, m.x_band_m, seg.x_ref, m.initial_x_m
    else:
        ax, band, centre = ax_th, m.theta_band_deg, 0.0
        start = m.initial_theta_deg if isinstance(m, TiltRecovery) else 0.0

    def once(label: str) -> str | None:
        if label in legend:
            return None
        legend.add(label)
        return label

    ax.fill_between([t_a, t_b], centre - band, centre + band, color=COLORS['band'],
                    alpha=0.3, linewidth=0, label=once('settling band'))
    deadline = t_a + spec.settling_time_s
    if deadline <= t_b:
        ax.axvline(deadline, color=COLORS['limit'], linestyle=':', linewidth=1.2,
                   label=once(f'settling deadline ({spec.settling_time_s:g} s)'))
    if m.settling_time_s is not None:
        ts = t_a + m.settling_time_s
        ax.plot([ts], [centre], marker='v', color=COLORS['band'], markersize=8)
        name = 'recovery' if isinstance(m, DisturbanceRejection) else 't_s'
        _label(ax, f'{name} {m.settling_time_s:.2f} s', (ts, centre), (4, 6), COLORS['band'])
    if m.t10_s is not None and m.t90_s is not None and m.rise_time_s is not None:
        level = start + 0.5 * (centre - start)
        ax.plot([t_a + m.t10_s, t_a + m.t90_s], [level, level], color=COLORS['limit'],
                linewidth=3, solid_capstyle='butt')
        _label(ax, f'rise {m.rise_time_s:.3f} s (< {spec.rise_time_s:g})',
               (t_a + m.t90_s, level), (6, 0), COLORS['limit'], va='center')
    if isinstance(m, TiltRecovery) and m.overshoot_time_s is not None:
        peak = -math.copysign(m.overshoot_deg, start)
        ax.plot([t_a + m.overshoot_time_s], [peak], marker='o', color=COLORS['limit'])
        _label(ax, f'overshoot {m.overshoot_deg:.2f} deg (< {spec.overshoot_deg:g})',
               (t_a + m.overshoot_time_s, peak), (8, -14), COLORS['limit'])
    if isinstance(m, DisturbanceRejection):
        limit = math.copysign(spec.overshoot_deg, m.peak_theta_deg)
        ax_th.plot([t_a, t_b], [limit, limit], color=COLORS['limit'], linestyle='--',
                   linewidth=1.2, label=once(f'angle limit ({spec.overshoot_deg:g} deg)'))
        sl = slice(seg.i_start, max(seg.i_end, seg.i_start + 1))
        x_at = float(np.interp(t_a + m.peak_x_time_s, js.t_stamp[sl] - t0, js.x[sl]))
        _push_marks(ax_x, ax_th, t_a, x_at, m, spec)


def _push_marks(ax_x: Any, ax_th: Any, t_a: float, x_peak: float, m: DisturbanceRejection,
                spec: Specification) -> None:
    """Peak tilt (against the angle limit) and the cart's peak excursion after a push."""
    t_peak = t_a + m.peak_time_s
    ax_th.plot([t_peak], [m.peak_theta_deg], marker='o', color=COLORS['limit'])
    below = m.peak_theta_deg < 0.0
    _label(ax_th, f'peak tilt {m.peak_abs_theta_deg:.2f} deg (< {spec.overshoot_deg:g})',
           (t_peak, m.peak_theta_deg), (8, -4 if below else 4), COLORS['limit'],
           va='top' if below else 'bottom')
    t_x = t_a + m.peak_x_time_s
    ax_x.plot([t_x], [x_peak], marker='o', color=COLORS['push'])
    _label(ax_x, f'peak |x - x_ref| {1000.0 * m.peak_abs_x_m:.0f} mm', (t_x, x_peak),
           (8, 0), COLORS['push'], va='center')


def response_plot(bag: BagData, report: RunReport, path: Path) -> Path:
    """Draw x, theta (deg) and V against time with bands, spec lines and segment markers."""
    js = bag.joint_states
    t0 = float(js.t_stamp[0])
    t = js.t_stamp - t0
    segments = find_segments(bag, report.x_ref_default_m)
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
    cmd = command_states(bag)
    ax_v.step(*envelope(js.t_stamp[cmd] - t0, bag.voltage.values), where='post',
              color=COLORS['signal'], linewidth=0.8, label='V')
    legend: set[str] = set()
    for seg, seg_report in zip(segments, report.segments):
        _spec_overlays(ax_x, ax_th, t0, bag, seg_report, seg, report.specification, legend)
    ax_th.margins(y=THETA_MARGIN)
    low, high = ax_x.get_ylim()
    ax_x.set_ylim(low, high + LABEL_HEADROOM * (high - low))
    labels = _mark_segments([ax_x, ax_th, ax_v], t0, bag, segments)
    _shade_latched([ax_x, ax_th, ax_v], report, float(t[-1]))
    ax_x.set_ylabel('cart x (m)')
    ax_th.set_ylabel('theta (deg)')
    ax_v.set_ylabel('motor voltage (V)')
    ax_v.set_xlabel('plant time since the first state (s)')
    for ax in (ax_x, ax_th, ax_v):
        ax.grid(True, alpha=0.3)
        # Outside the axes, on the right: never over a curve or a label.
        ax.legend(loc='upper left', bbox_to_anchor=(1.0, 1.0), fontsize=8)
    verdicts = '; '.join(f'[{s.index}] {s.verdict}' for s in report.segments[:4])
    more = '' if len(report.segments) <= 4 else f' (+{len(report.segments) - 4} more)'
    placement = report.event_placement
    warning = ('' if not placement.note or placement.uncertainty_s is None else
               f'\nWARNING: segment starts uncertain by up to '
               f'{placement.uncertainty_s:.2f} s '
               '(the sim-time recorder fell behind; see report.md)')
    fig.suptitle(f'{bag.path.name}: {verdicts}{more}{warning}', fontsize=10,
                 color=COLORS['limit'] if warning else 'black')
    FigureCanvasAgg(fig).draw()  # the final layout: the labels' extents are the drawn ones
    place_labels(fig, ax_x, labels)
    fig.savefig(path)
    return path


def robust_range(data: np.ndarray) -> tuple[float, float, int]:
    """Return (low, high, points outside): the central percentiles, widened a little."""
    low, high = (float(v) for v in np.percentile(data, ROBUST_PERCENTILES))
    # At least ROBUST_PAD of the values' size: identical values still get a readable axis.
    pad = ROBUST_PAD * max(high - low, abs(high), abs(low)) or ROBUST_PAD
    low, high = low - pad, high + pad
    return low, high, int(np.count_nonzero((data < low) | (data > high)))


def timing_plot(bag: BagData, report: RunReport, path: Path) -> Path:
    """Histograms of command intervals and state-to-command latency (log counts)."""
    js = bag.joint_states
    fig = Figure(figsize=TIMING_SIZE_IN, dpi=DPI, layout='constrained')
    ax_i, ax_l = fig.subplots(1, 2)
    intervals = kept_intervals(bag.voltage.t_recv, silent_command_intervals(
        latched_intervals(bag), bag.voltage.t_recv.size))[0] * 1000.0
    cmd = np.searchsorted(js.t_recv, bag.voltage.t_recv, side='right') - 1
    valid = cmd >= 0
    latency = (bag.voltage.t_recv[valid] - js.t_recv[cmd[valid]]) * 1000.0
    timing = report.loop_timing
    for ax, data, title, stats in (
            (ax_i, intervals, 'command interval (ms)', timing.commands.interval),
            (ax_l, latency, 'state-to-command latency (ms)', timing.state_to_command.latency)):
        if data.size:
            low, high, clipped = robust_range(data)
            ax.hist(data, bins=HIST_BINS, range=(low, high), color=COLORS['signal'], log=True)
            ax.set_xlim(low, high)
            if clipped:
                title += f'; {clipped} of {data.size} outside, not shown'
        if stats.p99_ms is not None:
            ax.axvline(stats.p50_ms, color=COLORS['ref'], linestyle='--', label='p50')
            ax.axvline(stats.p99_ms, color=COLORS['limit'], linestyle=':', label='p99')
            ax.legend(fontsize=8)
        ax.set_xlabel(title)
        ax.set_ylabel('count')
        ax.grid(True, alpha=0.3)
    rate = timing.commands.rate_hz
    caution = ('\nreceive clock = sim time: these figures are artefacts of /clock, not loop '
               'timing' if report.timing_note else '')
    fig.suptitle(f'{bag.path.name}: command rate '
                 f'{"n/a" if rate is None or not math.isfinite(rate) else f"{rate:.1f} Hz"}\n'
                 f'{textwrap.fill(missed_cycles_text(report), TITLE_WIDTH)}{caution}',
                 fontsize=10,
                 color=COLORS['limit'] if caution else 'black')
    fig.savefig(path)
    return path
