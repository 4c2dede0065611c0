"""
``identify``: linearise the simulated robot numerically and compare it with the paper's model.

Prints the identified ``A`` and ``B`` (finite differences of the pybullet dynamics with the
motor, about upright) beside the paper's, the relative error of every non-zero entry, the
unstable pole of the identified ``A`` and the growth rate fitted to a simulated open-loop fall.
Exit code 0 when every non-zero entry is within the tolerance (default 2%) and the growth rate
within 5% of the paper's unstable pole; 1 otherwise; 2 for bad input.

    ros2 run ipc_lmi identify [--physical-params FILE] [--tolerance 0.02]
"""
from __future__ import annotations

import argparse
import sys

from ipc_control.design.model import PAPER_A, PAPER_B
from ipc_lmi.arguments import positive_float
from ipc_lmi.contract import STATE_NAMES
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_sim.identify import (
    identify_linear_model, IDENTIFY_RATE_HZ, open_loop_growth_rate, relative_errors, unstable_pole)
import numpy as np

DEFAULT_TOLERANCE = 0.02
GROWTH_TOLERANCE = 0.05
PLANT_PHYSICS_RATE_HZ = 1000.0


def _table(title: str, identified: np.ndarray, paper: np.ndarray) -> tuple[list[str], float]:
    """Format one matrix row by row; return the lines and the worst relative error."""
    errors = relative_errors(identified, paper)
    lines = [f'{title} (identified | paper | relative error of non-zero paper entries)']
    for row, name in enumerate(STATE_NAMES):
        ident = ' '.join(f'{v:10.4f}' for v in identified[row])
        ref = ' '.join(f'{v:8.2f}' for v in paper[row])
        err = ' '.join('       -' if np.isnan(e) else f'{100.0 * e:7.3f}%' for e in errors[row])
        lines.append(f'  d{name:<9} [{ident}] | [{ref}] | {err}')
    worst = float(np.nanmax(errors)) if np.any(~np.isnan(errors)) else 0.0
    return lines, worst


def main(argv: list[str] | None = None) -> int:
    """Run the identification and print the comparison."""
    parser = argparse.ArgumentParser(
        prog='identify', description='Linearise the pybullet robot and compare with the paper.')
    parser.add_argument('--physical-params', default=None,
                        help='physical parameters YAML (default: share config/physical.yaml)')
    parser.add_argument('--tolerance', type=positive_float, default=DEFAULT_TOLERANCE,
                        help='allowed relative error per non-zero entry (default 0.02)')
    parser.add_argument('--physics-rate', type=positive_float, default=IDENTIFY_RATE_HZ,
                        help='physics rate (Hz) of the finite-difference step (default 1e5)')
    args = parser.parse_args(argv)
    path = args.physical_params or str(default_config_dir() / 'physical.yaml')

    def body() -> int:
        params = load_physical_params(path)
        model = identify_linear_model(params, args.physics_rate)
        growth = open_loop_growth_rate(params, PLANT_PHYSICS_RATE_HZ)
        print(f'physical parameters: {path}')
        print(f'finite differences of the simulated dynamics about upright, physics step '
              f'{1.0 / args.physics_rate:g} s')
        lines_a, worst_a = _table('A', model.a, PAPER_A)
        lines_b, worst_b = _table('B', model.b, PAPER_B)
        print('\n'.join(lines_a + lines_b))
        paper_pole = unstable_pole(PAPER_A)
        pole = unstable_pole(model.a)
        growth_error = abs(growth.rate - paper_pole) / paper_pole
        print(f'unstable pole: identified {pole:.4f} 1/s, paper {paper_pole:.4f} 1/s '
              f'({100.0 * abs(pole - paper_pole) / paper_pole:.3f}%)')
        print(f'open-loop fall at 0 V ({PLANT_PHYSICS_RATE_HZ:g} Hz physics): growth rate '
              f'{growth.rate:.4f} 1/s over {growth.samples} samples '
              f"({100.0 * growth_error:.3f}% from the paper's pole)")
        worst = max(worst_a, worst_b)
        passed = worst <= args.tolerance and growth_error <= GROWTH_TOLERANCE
        print(f'worst entry error {100.0 * worst:.3f}% (tolerance {100.0 * args.tolerance:g}%), '
              f'growth within {100.0 * GROWTH_TOLERANCE:g}%: {"PASS" if passed else "FAIL"}')
        return EXIT_DONE if passed else EXIT_FAILED

    return run_command('identify', body)


if __name__ == '__main__':
    sys.exit(main())
