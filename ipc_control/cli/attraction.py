"""
``attraction``: certify a gain's region of attraction on the nonlinear loop, and check it.

    python -m ipc_control.cli.attraction --gain-file config/gain.yaml [--runs 10000]
        [--no-write] [--workers K] [--scheduler tcp://HOST:PORT]

Computes the nonlinear certificate (``ipc_control.design.nonlinear_attraction``; about a
minute or two), writes it into the gain file as ``region_of_attraction`` (with the boundary
check below), and starts ``--runs`` nonlinear runs on its boundary and as many on the boundary
of the linear certificate (``design.attraction``), printing how many do not recover. Exit 0
when the certificate holds and no run from its boundary fails; 1 otherwise; 2 for bad input.
"""
from __future__ import annotations

import argparse
import os
import sys

from ipc_control.design.gain_file import read_gain_file, set_metadata
from ipc_control.design.nonlinear_attraction import certify_nonlinear, verify_document
from ipc_control.study.attraction_check import (
    boundary_check, CHECK_LOOP, CHECK_RUNS, CHECK_SECONDS, CHECK_SEED, linear_certificate)
from ipc_lmi.arguments import positive_int
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.task_map import dask_client
from ipc_sim.plant.core import LIMIT_TOLERANCE
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT


def main(argv: list[str] | None = None) -> int:
    """Certify, write and check."""
    parser = argparse.ArgumentParser(prog='attraction', description=__doc__.split('\n\n')[0])
    parser.add_argument('--gain-file', required=True)
    parser.add_argument('--physical-params', default=None)
    parser.add_argument('--runs', type=positive_int, default=CHECK_RUNS,
                        help=f'boundary runs per certificate (default {CHECK_RUNS})')
    parser.add_argument('--no-write', action='store_true', help='do not change the gain file')
    parser.add_argument('--workers', type=positive_int, default=os.cpu_count() or 1,
                        help='local processes for the boundary runs (default: every core)')
    parser.add_argument('--scheduler', default=None,
                        help='Dask scheduler address for the boundary runs, tcp://HOST:PORT')
    args = parser.parse_args(argv)

    def body() -> int:
        gain = read_gain_file(args.gain_file).K
        params = load_physical_params(args.physical_params
                                      or default_config_dir() / 'physical.yaml')
        loop = CHECK_LOOP
        x_max = min(loop.x_limit, DEFAULT_TRAVEL_LIMIT - LIMIT_TOLERANCE)
        region = certify_nonlinear(params, gain, loop.v_max, loop.control_rate_hz,
                                   loop.theta_limit, x_max, progress=print)
        document = region.document()
        residual = verify_document(params, gain, document, loop.v_max, loop.control_rate_hz)
        print(f'nonlinear certificate: tilt from rest {region.tilt:.3f} rad, theta_max '
              f'{region.theta_max:.3f}, thetadot_max {region.thetadot_max:g}, rho '
              f'{region.contraction:.6f}; stored figures re-checked: worst LMI {residual:.2e}')
        checks = {}
        client = dask_client(args.scheduler) if args.scheduler else None
        where = {'workers': args.workers, 'client': client}
        try:
            for integrator in ('euler', 'rk4'):
                checks[integrator] = boundary_check(
                    gain, params, region.P, region.level, args.runs, loop, CHECK_SECONDS,
                    seed=CHECK_SEED, integrator=integrator, contraction=region.contraction,
                    **where)
            linear_tilt, linear_p = linear_certificate(gain, loop)
            linear = boundary_check(gain, params, linear_p, 1.0, args.runs, loop,
                                    CHECK_SECONDS, seed=CHECK_SEED, integrator='rk4', **where)
        finally:
            if client is not None:
                client.close()
        for name, check in (*checks.items(), ('linear certificate, rk4', linear)):
            print(f'{name}: {check.failures} of {check.runs} boundary runs do not recover '
                  f'(fell {check.fell}, latched {check.latched})'
                  + ('' if check.worst_ratio is None else
                     f'; max V(z_k) / (rho^k V(z_0)) = {check.worst_ratio:.6f}'))
        document['boundary_check'] = {
            'runs': args.runs, 'seconds': CHECK_SECONDS, 'seed': CHECK_SEED,
            'failures': {name: check.failures for name, check in checks.items()},
            'max_lyapunov_ratio': {name: check.worst_ratio for name, check in checks.items()},
            'linear_certificate': {'tilt_from_rest': round(linear_tilt, 4),
                                   'model': 'linear (paper A, B) sampled loop',
                                   'failures_on_nonlinear': linear.failures}}
        if not args.no_write:
            set_metadata(args.gain_file, 'region_of_attraction', document)
            print(f'wrote region_of_attraction into {args.gain_file}')
        held = residual >= 0.0 and all(c.failures == 0 for c in checks.values())
        return EXIT_DONE if held else EXIT_FAILED

    return run_command('attraction', body)


if __name__ == '__main__':
    sys.exit(main())
