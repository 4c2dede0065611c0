"""
Beyond the paper, per gain: the spec table, the certificates, the region of attraction.

Which loop each certificate covers is recorded beside it; the region of attraction is both
certified under saturation and measured.

Pure computation for ``study.reproduction``: every cell of the specification table is measured
on the nonlinear pybullet robot with the spec's loop (``study.spec_verify``: 200 Hz, zero-order
hold, one sample of delay, saturation at the supply); the measured largest recoverable tilt is
bisected with the controller's safety limit lifted (the rail's end and the rod's rest stop
remain), so that it shows the gain's own region of attraction.
"""
from __future__ import annotations

import functools
import os
from typing import Any, Mapping

from ipc_control.design.attraction import ATTRACTION_LOOP, certified_tilt
from ipc_control.design.config import load_design_config
from ipc_control.design.discrete import certify_sampled
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import PAPER_A, PAPER_B, PAPER_Q, PAPER_R
from ipc_control.design.spec import measure_lines, parse_spec, spec_search, Specification
from ipc_control.study.spec_verify import describe_loop, robot_verifier, spec_loop
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.physical import default_config_dir, PhysicalParams
from ipc_sim.closed_loop import ClosedLoopSimulator, LoopSettings
from ipc_sim.plant.core import LIMIT_TOLERANCE
from ipc_sim.robot_description import DEFAULT_TRAVEL_LIMIT
import numpy as np

SPEC_CONFIG = 'design_spec.yaml'
# The controller's safety limit lifted for the measured region of attraction: only the plant's
# own stops (rod at rest on its stop, cart at the end of the rail) end a run.
LIFTED_THETA_LIMIT_RAD = 10.0
LIFTED_X_LIMIT_M = 10.0
# The measured region of attraction runs the loop the certified one speaks about.
CERTIFIED_DELAY_SAMPLES = 1
# The shipped gain files whose nonlinear region of attraction the report shows, for the gain
# they hold (K written to 10 significant digits: the same gain within this).
CERTIFIED_GAIN_FILES = ('gain.yaml', 'gain_spec.yaml')
SAME_GAIN_RELATIVE = 1.0e-9


def paper_spec() -> tuple[Specification, Any]:
    """Return the shipped specification (config/design_spec.yaml) and its design config."""
    config = load_design_config(default_config_dir() / SPEC_CONFIG)
    return parse_spec(config.spec, config.source), config


def spec_gain(params: PhysicalParams) -> tuple[np.ndarray, dict[str, Any]]:
    """Run the spec design of config/design_spec.yaml; return K and what it met."""
    spec, config = paper_spec()
    # Each candidate opens its own robot (in whichever worker process runs it).
    verifier = functools.partial(robot_verifier, params, spec, config.rate_hz)
    outcome = spec_search(spec, config.a, config.b, config.q, config.r, verifier,
                          config.rate_hz, workers=os.cpu_count() or 1)
    if outcome.chosen is None:
        raise IpcLmiError(f'spec design: {outcome.explanation}')
    region, result = outcome.chosen.region, outcome.chosen.result
    if result is None:  # a chosen candidate is a certified one
        raise IpcLmiError(f'spec design: region {region.label()} has no certified gain')
    return result.K, {'met': outcome.met, 'region': region.label(),
                      'explanation': outcome.explanation}


def lifted_loop(loop: LoopSettings) -> LoopSettings:
    """Return ``loop`` with the safety limits lifted and the certificates' one-sample delay."""
    return LoopSettings(loop.control_rate_hz, loop.physics_rate_hz, loop.supply_voltage,
                        loop.v_max, LIFTED_THETA_LIMIT_RAD, LIFTED_X_LIMIT_M,
                        CERTIFIED_DELAY_SAMPLES)


def beyond(gains: Mapping[str, np.ndarray], continuous: Mapping[str, Any],
           params: PhysicalParams, loop: LoopSettings, duration_s: float, upper_rad: float,
           tolerance_rad: float, progress: Any) -> dict[str, Any]:
    """Return the spec table, certificates and regions of attraction of every gain."""
    spec, config = paper_spec()
    verified_on = describe_loop(spec_loop(spec, config.rate_hz))
    table, certificates, attraction = {}, {}, {}
    x0 = spec.test_states()[0]
    with robot_verifier(params, spec, config.rate_hz) as verify, \
            ClosedLoopSimulator(params, lifted_loop(loop)) as lifted:
        for name in progress(gains, desc='spec table, certificates, attraction',
                             total=len(gains)):
            gain = gains[name]
            table[name] = [line.as_dict() for line in measure_lines(spec, *verify(gain))]
            certificates[name] = _certificates(gain, continuous.get(name), x0, config.rate_hz)
            attraction[name] = _attraction(gain, lifted, loop, duration_s, upper_rad,
                                           tolerance_rad, config.rate_hz)
    return {'spec': {'source': f'config/{SPEC_CONFIG}', 'verified_on': verified_on,
                     'supply_voltage': spec.supply_voltage, 'table': table},
            'certificates': certificates, 'attraction': attraction}


def _certificates(gain: np.ndarray, continuous: Any, x0: np.ndarray,
                  rate_hz: float) -> list[dict[str, Any]]:
    certs = []
    if continuous is not None:
        certs.append(continuous)
    try:
        sampled = certify_sampled(PAPER_A, PAPER_B, gain, PAPER_Q, float(PAPER_R[0, 0]), x0,
                                  rate_hz)
    except IpcLmiError as err:
        certs.append({'loop': 'sampled loop with delay', 'what': f'no certificate: {err}'})
        return certs
    certs.append({
        'loop': sampled.loop,
        'what': f'J <= gamma from the {x0[2]:g} rad tilt; decay |z| <= rho per step; |u| <= '
                'peak from every start in an invariant ellipsoid through it',
        'gamma': sampled.gamma, 'spectral_radius': sampled.spectral_radius,
        'peak_input_v': sampled.peak_input})
    return certs


def _attraction(gain: np.ndarray, lifted: ClosedLoopSimulator, loop: LoopSettings,
                duration_s: float, upper_rad: float, tolerance_rad: float,
                rate_hz: float) -> dict[str, Any]:
    try:
        certified = certified_tilt(PAPER_A, PAPER_B, gain, loop.v_max, rate_hz)
    except IpcLmiError:
        certified = None
    measured = lifted.largest_recoverable_tilt(gain, duration_s, upper_rad, tolerance_rad)
    return {'certified_rad': certified,
            'certified_on': ATTRACTION_LOOP.format(rate=rate_hz, u_max=loop.v_max),
            'certified_limit': 'saturation (Hu-Lin polytope), linear model',
            'measured_rad': measured,
            'measured_on': describe_loop(lifted_loop(loop)) + ' (safety limit lifted)',
            'measured_limit': _measured_limit(gain, lifted, measured, duration_s, upper_rad,
                                              tolerance_rad),
            'nonlinear': stored_region(gain)}


def _measured_limit(gain: np.ndarray, lifted: ClosedLoopSimulator, measured: float,
                    duration_s: float, upper_rad: float, tolerance_rad: float) -> str:
    """Name what ends the run one bisection step beyond the measured tilt."""
    if measured >= upper_rad:
        return 'the bisection range (recovers at its top)'
    run = lifted.run(gain, [0.0, 0.0, measured + tolerance_rad, 0.0], duration_s)
    if run.fell:
        at_rail = abs(run.states[-1, 0]) >= DEFAULT_TRAVEL_LIMIT - LIMIT_TOLERANCE
        return 'the rail (the cart reaches its stop)' if at_rail else 'balance (the rod falls)'
    return 'balance (not settled within the run)'


def stored_region(gain: np.ndarray) -> dict[str, Any] | None:
    """Return the shipped gain file's nonlinear certificate of this gain (same K), if any."""
    for name in CERTIFIED_GAIN_FILES:
        try:
            stored = read_gain_file(default_config_dir() / name)
        except IpcLmiError:
            continue
        region = stored.metadata.get('region_of_attraction')
        same = np.max(np.abs(stored.K - gain) / np.abs(stored.K)) <= SAME_GAIN_RELATIVE
        if same and isinstance(region, dict):
            check = region.get('boundary_check', {})
            return {'file': f'config/{name}', 'certified_rad': region['tilt_from_rest'],
                    'theta_max': region['theta_max'], 'thetadot_max': region['thetadot_max'],
                    'contraction': region['contraction_per_sample'],
                    'limited_by': region['limited_by'], 'boundary_runs': check.get('runs'),
                    'boundary_failures': max(check.get('failures', {}).values(), default=None),
                    'linear_failures': check.get('linear_certificate', {}).get(
                        'failures_on_nonlinear')}
    return None
