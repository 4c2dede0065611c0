"""
Timing of the control loop as the recorder saw it, from receive timestamps only.

Pure numpy. Definitions (``docs/metrics.md``):

- command rate: (number of commands - 1) / (last - first command receive time);
- intervals: differences of consecutive command receive times; a gap is an interval longer
  than ``GAP_FACTOR`` times the median interval;
- state-to-command latency: for each command, its receive time minus the receive time of the
  newest joint_states received before it (the state it most likely answers). Both times come
  from the recorder's clock, so the recorder's own delivery delay mostly cancels; with
  ``use_sim_time`` the clock only moves with the plant and latencies read as zero.
"""
from __future__ import annotations

from typing import Any

import numpy as np

GAP_FACTOR = 2.0
LARGEST_GAPS = 5
PERCENTILES = (50.0, 90.0, 99.0)
MS_PER_S = 1000.0


def _distribution_ms(values_s: np.ndarray) -> dict[str, float | None]:
    if values_s.size == 0:
        return {'mean_ms': None, 'min_ms': None, 'max_ms': None,
                **{f'p{p:g}_ms': None for p in PERCENTILES}}
    ms = values_s * MS_PER_S
    stats = {'mean_ms': float(np.mean(ms)), 'min_ms': float(np.min(ms)),
             'max_ms': float(np.max(ms))}
    values = np.percentile(ms, PERCENTILES)
    stats.update({f'p{p:g}_ms': float(v) for p, v in zip(PERCENTILES, values)})
    return stats


def stream_timing(t: np.ndarray, t_origin: float) -> dict[str, Any]:
    """Rate, interval distribution and gaps of one stream of receive times (s)."""
    t = np.asarray(t, dtype=float)
    out: dict[str, Any] = {'count': int(t.size), 'rate_hz': None}
    if t.size < 2:
        out.update({'interval': _distribution_ms(np.array([])), 'gaps': {'count': 0}})
        return out
    intervals = np.diff(t)
    span = t[-1] - t[0]
    out['rate_hz'] = float((t.size - 1) / span) if span > 0 else None
    out['interval'] = _distribution_ms(intervals)
    threshold = GAP_FACTOR * float(np.median(intervals))
    gap_idx = np.flatnonzero(intervals > threshold)
    largest = gap_idx[np.argsort(intervals[gap_idx])[::-1][:LARGEST_GAPS]]
    out['gaps'] = {
        'threshold_ms': threshold * MS_PER_S,
        'count': int(gap_idx.size),
        'total_s': float(np.sum(intervals[gap_idx])),
        'largest': [{'at_s': float(t[i] - t_origin), 'length_ms': float(intervals[i] * MS_PER_S)}
                    for i in largest],
    }
    return out


def state_to_command(t_state: np.ndarray, t_command: np.ndarray) -> dict[str, Any]:
    """Latency from the newest state to each command, and unanswered or repeated states."""
    t_state = np.asarray(t_state, dtype=float)
    t_command = np.asarray(t_command, dtype=float)
    answered = np.searchsorted(t_state, t_command, side='right') - 1
    valid = answered >= 0
    latency = t_command[valid] - t_state[answered[valid]]
    idx = answered[valid]
    first = int(idx[0]) if idx.size else t_state.size
    states_after_start = t_state.size - first
    distinct = np.unique(idx).size
    return {
        'latency': _distribution_ms(latency),
        'commands_before_first_state': int(np.count_nonzero(~valid)),
        'commands_repeating_a_state': int(idx.size - distinct),
        'states_without_command': int(max(states_after_start - distinct, 0)),
    }


def loop_timing(t_state_recv: np.ndarray, t_command_recv: np.ndarray) -> dict[str, Any]:
    """Report a run's timing: command stream, state stream, state-to-command latency."""
    origin = float(min(t_state_recv[0], t_command_recv[0]))
    return {
        'commands': stream_timing(t_command_recv, origin),
        'states': stream_timing(t_state_recv, origin),
        'state_to_command': state_to_command(t_state_recv, t_command_recv),
        'definitions': {
            'command_rate': '(commands - 1) / (last - first command receive time)',
            'gap': f'command interval longer than {GAP_FACTOR:g} x the median interval',
            'latency': 'command receive time - receive time of the newest joint_states '
                       'received before it (recorder clock)',
        },
    }
