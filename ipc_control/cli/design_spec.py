"""
``design`` with a specification: search, verify on the robot, print and write the spec table.

Called by ``ipc_control.cli.design`` when the configuration has a ``spec`` section or the
command line gives ``--spec KEY=VALUE``. Thin: the search is ``design.spec.spec_search``, the
verifier ``study.spec_verify.robot_verifier`` (one robot per candidate, in the process that
runs it), the executors ``ipc_lmi.task_map``; this module formats and writes.
"""
from __future__ import annotations

import functools
from pathlib import Path
import sys
import time
from typing import Any, Sequence

from ipc_control.design.config import DesignConfig
from ipc_control.design.gain_check import check_gain
from ipc_control.design.gain_file import FIGURE_DIGITS, write_gain_file
from ipc_control.design.lmi import DesignOptions, DesignResult
from ipc_control.design.regional import GAIN_DIGITS, RegionalResult, SOLVER
from ipc_control.design.spec import (
    Candidate, parse_spec, spec_search, spec_with_overrides, Specification, SpecOutcome)
from ipc_control.study.spec_verify import describe_loop, robot_verifier, spec_loop
from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.physical import default_config_dir, load_physical_params, PhysicalParams
from ipc_lmi.task_map import dask_client
import numpy as np
from tqdm import tqdm

PARAMS_NAME = 'physical.yaml'
# The spec lines in the file: a simulation with 1 ms physics and 5 ms control steps resolves
# them to far less than 1e-6 s (or deg, V); the last digits differ between CPUs' round-off.
LINE_DECIMALS = 6
ACCURACY_NOTE = (
    f'K is given to {GAIN_DIGITS} significant digits and is the same on any machine: the '
    'polished LMI answer (re-centred solves that agree to better than 1e-6 relative), rounded, '
    'then certified on its own (P and gamma from the problem with K fixed, every LMI checked '
    'with them). P and gamma are accurate to about 1e-7 relative (their last digits differ '
    'between CPUs); the poles and the spectral radius are those of this K, to 10 digits; the '
    f'spec lines are measured on the robot with this K, to {LINE_DECIMALS} decimals.')
CONTINUOUS = 'continuous linear loop (no sampling, no delay)'


def _chosen(outcome: SpecOutcome) -> tuple[Candidate, RegionalResult]:
    """Return the chosen candidate and its gain; only called once a certified one is chosen."""
    chosen = outcome.chosen
    if chosen is None or chosen.result is None:
        raise IpcLmiError('no certified candidate was chosen')
    return chosen, chosen.result


def certificates(outcome: SpecOutcome, rate_hz: float, loop_text: str) -> list[dict[str, str]]:
    """Return what is certified or verified for the chosen gain, and for which loop."""
    spec = outcome.spec
    chosen, result = _chosen(outcome)
    name = result.worst_residual[0]
    return [
        {'what': f'poles in the region {chosen.region.label()}; J <= gamma = '
         f'{result.gamma:.4g} from each test state; |V| <= {spec.supply_voltage:g} V on an '
         f'ellipsoid holding both test states (LMIs checked with the returned P and K, worst '
         f'{name})',
         'loop': CONTINUOUS},
        {'what': f'sampled loop stable with margin ({rate_hz:g} Hz, zero-order hold, one sample '
         'of delay; gain_check)', 'loop': f'linear sampled loop at {rate_hz:g} Hz with delay'},
        {'what': 'every spec line measured (the table)', 'loop': loop_text},
    ]


def _table(outcome: SpecOutcome) -> list[str]:
    lines = [f'{"case":<28}{"line":<15}{"required":>12}{"achieved":>16}  met']
    for line in _chosen(outcome)[0].lines:
        achieved = '—' if line.value is None else f'{line.value:.3f} {line.unit}'
        lines.append(f'{line.case:<28}{line.metric:<15}{line.required():>12}{achieved:>16}  '
                     f'{"yes" if line.met else "NO"}')
    return lines


def _search(config: DesignConfig, spec: Specification, params: PhysicalParams, workers: int,
            scheduler: str | None, quiet: bool) -> SpecOutcome:
    """Run the candidates on ``workers`` local processes or the Dask cluster at ``scheduler``."""
    # Each candidate opens its own pybullet robot (DIRECT) and closes it when verified.
    verifier = functools.partial(robot_verifier, params, spec, config.rate_hz)
    client = dask_client(scheduler) if scheduler else None
    try:
        with tqdm(total=len(spec.grid.regions()), desc='spec search (LMI + nonlinear robot)',
                  file=sys.stderr, leave=False, disable=quiet) as bar:
            return spec_search(spec, config.a, config.b, config.q, config.r, verifier,
                               config.rate_hz, workers=workers, client=client,
                               progress=lambda candidate: bar.update())
    finally:
        if client is not None:
            client.close()


def run_spec(config: DesignConfig, overrides: Sequence[str], output: Path,
             config_label: str | None, quiet: bool = False, workers: int = 1,
             scheduler: str | None = None) -> tuple[bool, str]:
    """
    Search, verify and (when every line is met) write; return (met, text to print).

    The candidates run on ``workers`` local processes, or on the Dask cluster at
    ``scheduler`` (``tcp://HOST:PORT``); the outcome and the file are the same on any.
    """
    spec = parse_spec(spec_with_overrides(config.spec, overrides), config.source)
    params = config.params or load_physical_params(default_config_dir() / PARAMS_NAME)
    start = time.perf_counter()
    outcome = _search(config, spec, params, workers, scheduler, quiet)
    elapsed = time.perf_counter() - start
    loop_text = describe_loop(spec_loop(spec, config.rate_hz))
    where = f'Dask {scheduler}' if scheduler else f'{workers} local process(es)'
    text = [f'design to a specification, config {config.source}',
            f'plant (design): {config.plant}; verified on: {loop_text}',
            f'searched {len(outcome.candidates)} pole regions (LMI: decay rate x damping '
            f'sector inside |s| < {spec.grid.max_pole_magnitude:g}, |V| <= '
            f'{spec.supply_voltage:g} V, gamma cost) in {elapsed:.1f} s on {where}; '
            f'{sum(c.dropped is None for c in outcome.candidates)} certified and verified']
    if outcome.chosen is None:
        return False, '\n'.join(text + [f'NOT MET: {outcome.explanation}'])
    chosen, result = _chosen(outcome)
    text += ['', ('every line met' if outcome.met else 'NOT every line met') +
             f': region {chosen.region.label()}', *_table(outcome), '',
             f'{"":<6}' + ''.join(f'{name:>11}' for name in STATE_NAMES),
             'K     ' + ''.join(f'{k:>11.4f}' for k in result.K)]
    certs = certificates(outcome, config.rate_hz, loop_text)
    text += ['certificates (which loop each covers):'] + [
        f'  - {c["what"]} [{c["loop"]}]' for c in certs]
    if not outcome.met:
        text.append(f'NOT MET: {outcome.explanation}; nothing written')
        return False, '\n'.join(text)
    _write(output, config, spec, outcome, certs, config_label, loop_text)
    return True, '\n'.join(text + [f'wrote {output}'])


def _resolved(line: dict[str, Any]) -> dict[str, Any]:
    """Return a spec line with its measured value rounded to ``LINE_DECIMALS``."""
    value = line['value']
    return {**line, 'value': None if value is None else round(value, LINE_DECIMALS)}


def _peak(outcome: SpecOutcome) -> float:
    # Written only when every line is met, and a met line is measured (never None).
    values = [line.value for line in _chosen(outcome)[0].lines if line.unit == 'V']
    if any(value is None for value in values):
        raise IpcLmiError('a voltage line of the chosen gain was not measured')
    return max(value for value in values if value is not None)


def _write(output: Path, config: DesignConfig, spec: Specification, outcome: SpecOutcome,
           certs: list[dict[str, str]], config_label: str | None, loop_text: str) -> None:
    chosen, result = _chosen(outcome)
    check = check_gain(result.K, config.a, config.b, config.rate_hz)
    design = DesignResult(
        K=result.K, P=result.P, gamma=result.gamma, eigenvalues=result.eigenvalues,
        sampled_spectral_radius=check.sampled_spectral_radius, status=result.status,
        solver=SOLVER, solve_time_s=0.0, Q=config.q, R=np.array([[config.r]]),
        x0=spec.test_states()[0],
        options=DesignOptions(decay_rate=chosen.region.decay_rate, v_max=spec.supply_voltage))
    metadata: dict[str, Any] = {
        'plant': config.plant, 'config': config_label or config.source,
        'rate_hz': config.rate_hz,
        'spec': {
            'met': outcome.met,
            'region': {'decay_rate': chosen.region.decay_rate,
                       'sector_deg': chosen.region.sector_deg,
                       'max_pole_magnitude': chosen.region.max_pole_magnitude},
            'verified_on': loop_text,
            'lines': [_resolved(line.as_dict()) for line in chosen.lines],
            'certificates': certs,
            'supply_voltage': spec.supply_voltage,
            'note': f'the verified runs peak at {_peak(outcome):.2f} V: a controller whose '
                    'v_max is at least that applies them unsaturated'},
        'accuracy': ACCURACY_NOTE,
    }
    write_gain_file(output, design, metadata, FIGURE_DIGITS)
