"""
The ``design`` executable: offline LMI design from a YAML configuration to a gain file.

``ros2 run ipc_lmi design [--config FILE] [--output FILE] [--workers K] [--scheduler
tcp://HOST:PORT]``. The default configuration is the installed
``share/ipc_lmi/config/design.yaml`` (the paper's case); the default output is
``runs/gain.yaml`` under the current folder (``runs/`` is created if need be; it is ignored by
git in the source tree). The controller's default gain file is the installed
``config/gain.yaml``; ``make gains`` regenerates the committed ones from the source tree. A
spec design (a ``spec`` section or ``--spec``) runs its candidates on every local core by
default, or on a Dask cluster with ``--scheduler``: the same gain file on any.
Prints K, gamma, the closed-loop poles, the sampled-loop check, the solve time and the LQR
cross-check (SciPy's CARE). Exit status (the table of ``ipc_lmi.exit_status``): 0 done, 1 the
design failed (infeasible, solver failure, gain rejected), 2 bad configuration or command
line, 130 interrupted. Nothing is written on error.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import os
from pathlib import Path
import sys
from typing import Sequence

from ipc_control.design.certificate import describe
from ipc_control.design.config import DesignConfig, load_design_config
from ipc_control.design.discrete import (
    certify_sampled, design_sampled_input_bound, SampledCertificate)
from ipc_control.design.gain_file import FIGURE_DIGITS, significant, write_gain_file
from ipc_control.design.lmi import CONTINUOUS_LOOP, DesignResult, LmiDesigner, lqr_gain
from ipc_lmi.arguments import positive_int
from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.errors import ConfigError, DesignInputError
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
from ipc_lmi.physical import default_config_dir
import numpy as np

DEFAULT_CONFIG_NAME = 'design.yaml'
DEFAULT_OUTPUT = Path('runs') / 'gain.yaml'
COLUMN = 11
# Differences below this are round-off; their digits differ between CPUs (issue 9).
REPRODUCIBLE_DIFFERENCE = 1.0e-10
ACCURACY_NOTE = (
    'K, gamma, P, the poles and lqr_K are given to 10 significant digits (the plain design is '
    'polished to the Riccati solution, 1e-12): the same on any machine. A constrained design '
    "(options) is the solver's answer, checked: its K is accurate to about 1e-5 relative. "
    'Residuals, lqr_max_relative_difference and the sampled-loop figures are computed to '
    'round-off: their last digits differ between machines.')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='design', description='Design the balancing gain by LMI (cvxpy + Clarabel) and '
        'write it to a gain file the controller reads.')
    parser.add_argument('--config', type=Path, default=None,
                        help='design configuration YAML (default: the installed '
                        f"share/ipc_lmi/config/{DEFAULT_CONFIG_NAME}, the paper's case)")
    parser.add_argument('--output', type=Path, default=None,
                        help=f'gain file to write (default: ./{DEFAULT_OUTPUT}, folder created)')
    parser.add_argument('--spec', action='append', default=[], metavar='KEY=VALUE',
                        help="design to a specification: override a line of the config's "
                        "`spec` section (or of the paper's specification when it has none), "
                        'e.g. --spec supply_voltage=12.0 --spec cart_step.rise_time_s=0.5; '
                        'repeatable. See config/design_spec.yaml')
    parser.add_argument('--workers', type=positive_int, default=os.cpu_count() or 1,
                        help="the spec design's candidates (LMI + robot) on this many local "
                        'processes (default: every core); the same gain on any number')
    parser.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                        help="run the spec design's candidates on this Dask scheduler's "
                        'cluster instead (--workers is then ignored: the cluster has its own)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def _row(label: str, values: np.ndarray) -> str:
    return f'{label:<6}' + ''.join(f'{value:>{COLUMN}.5f}' for value in values)


def _matrix(matrix: np.ndarray) -> str:
    if np.array_equal(matrix, np.diag(np.diag(matrix))):
        return 'diag(' + ', '.join(f'{value:g}' for value in np.diag(matrix)) + ')'
    return '[' + '; '.join(' '.join(f'{value:g}' for value in row) for row in matrix) + ']'


def _poles(eigenvalues: np.ndarray) -> str:
    shown = []
    for value in sorted(eigenvalues, key=lambda v: (v.real, -v.imag)):
        if value.imag < 0.0 and any(np.isclose(value.conjugate(), v) for v in eigenvalues):
            continue
        shown.append(f'{value.real:.3f} ± {abs(value.imag):.3f}j' if value.imag > 0.0
                     else f'{value.real:.3f}')
    return ', '.join(shown)


def _report(config: DesignConfig, result: DesignResult, lqr: np.ndarray,
            difference: float) -> str:
    options = result.options
    constrained = options.decay_rate > 0.0 or options.v_max is not None or options.vertices
    lines = [
        f'LMI design ({result.solver}), config {config.source}',
        f'plant: {config.plant}; rate {config.rate_hz:g} Hz',
        f'Q = {_matrix(config.q)}   R = {config.r:g}   x0 = {config.x0.tolist()}',
        f'options: decay rate {options.decay_rate:g} 1/s, v_max '
        f'{"none" if options.v_max is None else f"{options.v_max:g} V"}, '
        f'polytope: {f"{len(options.vertices)} vertices" if options.vertices else "none"}',
        '',
        f'{"":<6}' + ''.join(f'{name:>{COLUMN}}' for name in STATE_NAMES),
        _row('K', result.K),
        _row('LQR', lqr),
        f'max relative difference K vs LQR (SciPy CARE): {_difference(difference)}'
        + (' (options active: a difference is expected)' if constrained else ''),
        '',
        f'gamma (bound on the cost from x0, >= x0^T P x0): {result.gamma:.6f}',
        f'closed-loop poles: {_poles(result.eigenvalues)}',
        f'sampled loop ({config.rate_hz:g} Hz, zero-order hold, one sample of delay): '
        f'spectral radius {result.sampled_spectral_radius:.5f}',
        f'solve time: {result.solve_time_s * 1e3:.1f} ms (status {result.status})',
    ]
    if result.certificate is not None:
        lines.append(describe(result.certificate))
        lines += [f'  {note}' for note in result.certificate.notes]
    return '\n'.join(lines)


def _sampled_metadata(cert: SampledCertificate, config: DesignConfig,
                      bound_used: float | None) -> dict[str, object]:
    """Return what the gain file records of the sampled-loop certificate."""
    return {'loop': cert.loop, 'gamma': cert.gamma, 'spectral_radius': cert.spectral_radius,
            'peak_input_v': cert.peak_input, 'input_bound_loop': config.loop,
            'continuous_bound_used_v': bound_used,
            'worst_relative_residual': min(cert.residuals.values())}


def _sampled_lines(cert: SampledCertificate, config: DesignConfig,
                   bound_used: float | None) -> str:
    """Return the sampled-loop certificate, in the digits that reproduce."""
    lines = [f'sampled-loop certificate ({cert.loop}): J <= {cert.gamma:.4f} from [x0; 0], '
             f'decay |z| <= {cert.spectral_radius:.5f} per step, |u| <= '
             f'{cert.peak_input:.3f} V from every start in an invariant ellipsoid through x0']
    if config.options.v_max is not None:
        lines.append(
            f'input bound {config.options.v_max:g} V certified for the '
            + (f'{cert.loop} (continuous design bound {bound_used:.3f} V)'
               if config.loop == 'sampled' else CONTINUOUS_LOOP + '; on the sampled loop '
               f'the certified peak is {cert.peak_input:.3f} V'))
    return '\n'.join(lines)


def _certificate_metadata(result: DesignResult) -> dict[str, object]:
    """Return what the gain file records of the checked certificate."""
    check = result.certificate
    if check is None:
        return {}
    name, value = check.worst()
    return {'loop': check.loop, 'holds': check.holds(), 'worst_lmi': name,
            'worst_relative_min_eigenvalue': value, 'notes': list(check.notes)}


def _difference(value: float) -> str:
    """Return a relative difference with the digits that reproduce on any machine."""
    if value < REPRODUCIBLE_DIFFERENCE:
        # The polished plain answer and CARE differ by round-off only (about 1e-14 here).
        return f'< {REPRODUCIBLE_DIFFERENCE:.0e}'
    return f'{value:.2e}'


def run(config_path: Path, output: Path, config_label: str | None = None,
        spec_overrides: Sequence[str] = (), quiet: bool = False, workers: int = 1,
        scheduler: str | None = None) -> tuple[bool, str]:
    """
    Design from ``config_path`` and write ``output``; return (done, the report to print).

    ``workers`` and ``scheduler`` say where a spec design runs its candidates; the plain
    design is one solve in this process.
    """
    config = load_design_config(config_path)
    if config.spec is not None or spec_overrides:
        # Only the spec design needs the robot (pybullet): imported when asked for.
        from ipc_control.cli.design_spec import run_spec
        return run_spec(config, spec_overrides, output, config_label, quiet, workers,
                        scheduler)
    try:
        designer = LmiDesigner(config.a, config.b, config.options, config.rate_hz)
    except DesignInputError as err:
        raise ConfigError(f"design config {config.source}: field 'plant': {err}") from err
    bound_used = None
    if config.loop == 'sampled':
        def continuous(bound: float) -> np.ndarray:
            options = replace(config.options, v_max=bound)
            return LmiDesigner(config.a, config.b, options, config.rate_hz).solve(
                config.q, config.r, config.x0).K
        v_max = config.options.v_max
        if v_max is None:  # load_design_config refuses a sampled loop without v_max
            raise ConfigError(f'design config {config.source}: sampled: give v_max')
        _, bound_used = design_sampled_input_bound(
            config.a, config.b, config.q, config.r, config.x0, v_max,
            config.rate_hz, continuous)
        designer = LmiDesigner(config.a, config.b, replace(config.options, v_max=bound_used),
                               config.rate_hz)
    result = designer.solve(config.q, config.r, config.x0)
    sampled = certify_sampled(config.a, config.b, result.K, config.q, config.r, config.x0,
                              config.rate_hz)
    lqr = lqr_gain(config.a, config.b, config.q, config.r)
    difference = float(np.max(np.abs(result.K - lqr) / np.maximum(np.abs(lqr), 1e-12)))
    metadata = {
        'plant': config.plant,
        'config': config_label or config.source,
        'rate_hz': config.rate_hz,
        'robust_ranges': {name: list(bounds) for name, bounds in config.robust_ranges.items()},
        'lqr_K': [significant(k) for k in lqr],
        'lqr_max_relative_difference': difference,
        'certificate': _certificate_metadata(result),
        'sampled_loop_certificate': _sampled_metadata(sampled, config, bound_used),
        'accuracy': ACCURACY_NOTE,
    }
    write_gain_file(output, result, metadata, FIGURE_DIGITS)
    return True, (_report(config, result, lqr, difference) + '\n' +
                  _sampled_lines(sampled, config, bound_used) + f'\nwrote {output}')


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ipc_lmi design``; exit status from ``ipc_lmi.exit_status``."""
    parsed = _parser().parse_args(sys.argv[1:] if args is None else list(args))
    config_path = parsed.config or default_config_dir() / DEFAULT_CONFIG_NAME
    # The default is named by its place in the package, not this machine's install path.
    label = None if parsed.config else f'share/ipc_lmi/config/{DEFAULT_CONFIG_NAME} (default)'
    output = parsed.output
    if output is None:
        output = DEFAULT_OUTPUT
        output.parent.mkdir(exist_ok=True)

    def body() -> int:
        done, text = run(config_path, output, label, parsed.spec, parsed.quiet,
                         parsed.workers, parsed.scheduler)
        print(text)
        return EXIT_DONE if done else EXIT_FAILED
    return run_command('design', body, note='nothing written')


if __name__ == '__main__':
    sys.exit(main())
