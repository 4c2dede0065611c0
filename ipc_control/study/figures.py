"""
PNG figures of the reproduction report: responses of every design, largest tilt, robustness.

Matplotlib's Agg canvas through ``matplotlib.figure.Figure`` (no pyplot state). The PNGs carry
no software metadata, so a regenerated figure is byte-identical when the numbers are.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

from ipc_control.analysis import metrics
from ipc_control.study.reproduction import input_bound, Reproduction
from matplotlib.figure import Figure
import numpy as np

DPI = 110
RESPONSE_SIZE_IN = (11.0, 7.5)
BAR_SIZE_IN = (11.0, 4.5)
PLOT_WINDOW_S = 6.0
VOLTAGE_WINDOW_S = 1.5             # the voltage acts in the first second; zoom there
LINE_WIDTH = 1.5
PAPER_LINE_WIDTH = 3.0             # the paper's gain is drawn wide: others lie on top of it
# The designs that coincide with the paper's gain are drawn once, as the paper's.
SAME_AS_PAPER = ('lmi', 'lqr')
COLORS = ('#1f77b4', '#7f7f7f', '#bcbd22', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd',
          '#8c564b', '#e377c2', '#17becf')
SPEC_COLOR = '#555555'
BAND_ALPHA = 0.15
PNG_METADATA = {'Software': None}
# Prefixed: they sit in docs/ beside other documents.
FIGURE_NAMES = {
    'tilt': 'reproduction_tilt_recovery.png',
    'bound': 'reproduction_input_bound.png',
    'cart': 'reproduction_cart_step.png',
    'max_tilt': 'reproduction_max_tilt.png',
    'robustness': 'reproduction_robustness.png',
}


def _colors(names: list[str]) -> dict[str, str]:
    return {name: COLORS[i % len(COLORS)] for i, name in enumerate(names)}


def _label(reproduction: Reproduction, name: str) -> str:
    label = reproduction.designs[name].label
    if name == 'paper':
        same = ' = '.join(reproduction.designs[other].label for other in SAME_AS_PAPER
                          if other in reproduction.designs)
        return f'{label} (= {same})' if same else label
    return label


def _drawn(reproduction: Reproduction) -> list[str]:
    return [name for name in reproduction.designs if name not in SAME_AS_PAPER]


def _window(t: np.ndarray, window: float = PLOT_WINDOW_S) -> np.ndarray:
    return t <= window


def _width(name: str) -> float:
    return PAPER_LINE_WIDTH if name == 'paper' else LINE_WIDTH


def _save(figure: Figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path, dpi=DPI, metadata=PNG_METADATA)
    return path


def tilt_figure(reproduction: Reproduction, path: Path) -> Path:
    """Draw theta(t) and V(t) of every design recovering from the test tilt."""
    settings = reproduction.settings
    theta0 = settings.tilt_rad
    band = max(metrics.BAND_FRACTION * theta0, metrics.THETA_BAND_FLOOR_RAD)
    figure = Figure(figsize=RESPONSE_SIZE_IN)
    ax_theta, ax_volt = figure.subplots(2, 1)
    colors = _colors(list(reproduction.designs))
    for name in _drawn(reproduction):
        run = reproduction.evaluations[name].tilt
        shown = _window(run.t)
        ax_theta.plot(run.t[shown], np.degrees(run.states[shown, 2]), color=colors[name],
                      linewidth=_width(name), label=_label(reproduction, name))
        shown = _window(run.t, VOLTAGE_WINDOW_S)
        ax_volt.plot(run.t[shown], run.voltage[shown], color=colors[name],
                     linewidth=_width(name))
    ax_theta.axhspan(-math.degrees(band), math.degrees(band), color=SPEC_COLOR,
                     alpha=BAND_ALPHA, label=f'settling band ±{math.degrees(band):.3f} deg '
                     '(2% of theta0)')
    spec = metrics.Specification()
    ax_theta.axvline(spec.settling_time_s, color=SPEC_COLOR, linestyle='--', linewidth=1.0)
    for ax in (ax_theta, ax_volt):
        ax.grid(True, alpha=0.3)
    ax_theta.set_ylim(-2.0 * math.degrees(theta0) / 3.0, 1.1 * math.degrees(theta0))
    ax_theta.set_ylabel('theta (deg)')
    ax_theta.set_title(f'Tilt recovery from theta0 = {theta0:g} rad on the nonlinear robot '
                       f'(dashed: settling limit {spec.settling_time_s:g} s)')
    ax_theta.legend(fontsize=8, ncol=2, loc='upper right')
    supply = settings.loop.supply_voltage
    for sign in (-1.0, 1.0):
        ax_volt.axhline(sign * supply, color=SPEC_COLOR, linestyle=':')
    ax_volt.set_ylabel('V (V)')
    ax_volt.set_xlabel('t (s)')
    ax_volt.set_title(f'Motor voltage, first {VOLTAGE_WINDOW_S:g} s (dotted: supply '
                      f'±{supply:g} V)')
    return _save(figure, path)


def bound_figure(reproduction: Reproduction, path: Path) -> Path:
    """Draw V(t) from the input-bound tilt, with each input-bound design's bound."""
    settings = reproduction.settings
    figure = Figure(figsize=(RESPONSE_SIZE_IN[0], RESPONSE_SIZE_IN[1] / 1.6))
    axes = figure.subplots(1, 1)
    colors = _colors(list(reproduction.designs))
    for name in _drawn(reproduction):
        run = reproduction.evaluations[name].bound_tilt
        shown = _window(run.t, VOLTAGE_WINDOW_S)
        axes.plot(run.t[shown], run.voltage[shown], color=colors[name],
                  linewidth=_width(name), label=_label(reproduction, name))
        design = reproduction.designs[name]
        if design.promise_kind == 'input_bound':
            for sign in (-1.0, 1.0):
                axes.axhline(sign * input_bound(design), color=colors[name],
                             linestyle='--', linewidth=1.0)
    supply = settings.loop.supply_voltage
    for sign in (-1.0, 1.0):
        axes.axhline(sign * supply, color=SPEC_COLOR, linestyle=':')
    axes.grid(True, alpha=0.3)
    axes.set_xlabel('t (s)')
    axes.set_ylabel('V (V)')
    axes.set_title(f'Motor voltage from a {settings.bound_tilt_rad:g} rad tilt (dashed: the '
                   f'input bounds; dotted: supply ±{supply:g} V)')
    axes.legend(fontsize=8, ncol=2)
    return _save(figure, path)


def cart_figure(reproduction: Reproduction, path: Path) -> Path:
    """Draw x(t) and theta(t) of every design for the cart set-point step."""
    step = reproduction.settings.cart_step_m
    band = max(metrics.BAND_FRACTION * step, metrics.X_BAND_FLOOR_M)
    figure = Figure(figsize=RESPONSE_SIZE_IN)
    ax_x, ax_theta = figure.subplots(2, 1, sharex=True)
    colors = _colors(list(reproduction.designs))
    for name in _drawn(reproduction):
        run = reproduction.evaluations[name].cart
        shown = _window(run.t)
        ax_x.plot(run.t[shown], 100.0 * run.states[shown, 0], color=colors[name],
                  linewidth=_width(name), label=_label(reproduction, name))
        ax_theta.plot(run.t[shown], np.degrees(run.states[shown, 2]), color=colors[name],
                      linewidth=_width(name))
    ax_x.axhspan(100.0 * (step - band), 100.0 * (step + band), color=SPEC_COLOR,
                 alpha=BAND_ALPHA, label=f'settling band ±{100.0 * band:g} cm')
    for level in (metrics.RISE_LOW, metrics.RISE_HIGH):
        ax_x.axhline(100.0 * level * step, color=SPEC_COLOR, linestyle=':', linewidth=1.0)
    ax_x.set_ylabel('x (cm)')
    ax_x.set_title(f'Cart set-point step 0 -> {step:g} m (dotted: 10% and 90% of the step)')
    ax_x.legend(fontsize=8, ncol=2, loc='lower right')
    ax_theta.set_ylabel('theta (deg)')
    ax_theta.set_xlabel('t (s)')
    for ax in (ax_x, ax_theta):
        ax.grid(True, alpha=0.3)
    return _save(figure, path)


def _bars(axes: Any, names: list[str], values: Mapping[str, float], colors: Mapping[str, str],
          offset: float, width: float) -> None:
    positions = np.arange(len(names)) + offset
    bars = axes.bar(positions, [values[n] for n in names], width,
                    color=[colors[n] for n in names])
    axes.bar_label(bars, fmt='%.3g', fontsize=7)


def max_tilt_figure(reproduction: Reproduction, path: Path) -> Path:
    """Draw the largest recoverable initial tilt of every design as bars."""
    names = list(reproduction.designs)
    values = {n: math.degrees(reproduction.evaluations[n].max_tilt_rad) for n in names}
    figure = Figure(figsize=BAR_SIZE_IN)
    axes = figure.subplots(1, 1)
    _bars(axes, names, values, _colors(names), 0.0, 0.7)
    axes.set_xticks(np.arange(len(names)), [reproduction.designs[n].label for n in names],
                    fontsize=8)
    axes.set_ylabel('largest initial tilt (deg)')
    supply = reproduction.settings.loop.supply_voltage
    axes.set_title(f'Largest initial tilt (from rest) recovered on the nonlinear robot, '
                   f'{supply:g} V supply (bisection)')
    axes.grid(True, axis='y', alpha=0.3)
    return _save(figure, path)


def robustness_figure(reproduction: Reproduction, path: Path) -> Path:
    """Draw the share of perturbed plants each gain stabilises, one group per box."""
    names = list(reproduction.designs)
    boxes = list(reproduction.sweeps)
    colors = _colors(names)
    figure = Figure(figsize=BAR_SIZE_IN)
    axes = figure.subplots(1, 1)
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        shares = {box: 100.0 * reproduction.sweeps[box]['share'][name] for box in boxes}
        bars = axes.bar(np.arange(len(boxes)) + (i - (len(names) - 1) / 2.0) * width,
                        [shares[box] for box in boxes], width, color=colors[name],
                        label=reproduction.designs[name].label)
        axes.bar_label(bars, fmt='%.1f', fontsize=6)
    axes.set_xticks(np.arange(len(boxes)),
                    [reproduction.sweeps[box]['label'] for box in boxes])
    axes.set_ylabel('plants stabilised (%)')
    lowest = min(min(s['share'].values()) for s in reproduction.sweeps.values())
    axes.set_ylim(max(0.0, 100.0 * lowest - 10.0), 102.0)
    samples = reproduction.settings.sweep_samples
    axes.set_title(f'Robustness sweep: {samples} random plants per box, sampled loop '
                   f'{reproduction.settings.loop.control_rate_hz:g} Hz with one sample delay')
    axes.legend(fontsize=7, ncol=len(names), loc='upper center', bbox_to_anchor=(0.5, -0.1))
    axes.grid(True, axis='y', alpha=0.3)
    return _save(figure, path)


def write_figures(reproduction: Reproduction, folder: Path) -> dict[str, Path]:
    """Write every figure into ``folder``; return their paths by key."""
    folder.mkdir(parents=True, exist_ok=True)
    writers = {'tilt': tilt_figure, 'bound': bound_figure, 'cart': cart_figure,
               'max_tilt': max_tilt_figure, 'robustness': robustness_figure}
    return {key: writer(reproduction, folder / FIGURE_NAMES[key])
            for key, writer in writers.items()}
