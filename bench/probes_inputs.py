"""
Reliability probes of issue 21's file inputs and live limits (``make reliability``).

- ``gain_file`` values that are not a small YAML file, through the gain service's own
  DesignSession (the code its on-set callback runs): each must be refused, at once, with a
  reason that does not repeat the file's text.
- ``x_ref`` set-points through the controller's one check (ControllerCore.x_ref_refusal's
  parts): those the loop cannot reach inside the safe travel are refused.
- the plant's safety and timing parameters set live on a running plant process: refused.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import tempfile
import time
from typing import TYPE_CHECKING

from bench.common import BENCH_DOMAINS
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_control.design.gain_check import gain_policy_from, GAIN_POLICY_PARAMETERS
from ipc_control.design.gain_file import read_gain_file
from ipc_control.design.model import linearise, PAPER_K
from ipc_control.design.request import DESIGN_PARAMETERS
from ipc_control.design.session import DesignSession, GAIN_FILE_PARAMETER
from ipc_control.loop.safety import x_ref_violation
from ipc_control.loop.set_point import SampledModel, set_point_problem
from ipc_lmi.physical import default_config_dir, load_physical_params
from ipc_lmi.untrusted_file import MAX_FILE_BYTES

if TYPE_CHECKING:
    from bench.reliability import ProbeRow

SECRET = 'PROBE-SECRET-2b9e'
# A refusal is a stat and a bounded read: anything slower means the node blocked on the file.
SLOW_REFUSAL_S = 1.0
PLANT_LIVE = {'supply_voltage': 100.0, 'command_timeout': 10.0, 'publish_rate_hz': 1.0,
              'real_time_factor': 1000.0, 'use_sim_time': True}


def _hostile_files(folder: Path) -> list[str]:
    fifo = folder / 'fifo.yaml'
    os.mkfifo(fifo)
    (folder / 'passwd').write_text(f'root:x:0:0:{SECRET}:/root:/bin/bash\n')
    (folder / 'key').write_text(f'-----BEGIN OPENSSH PRIVATE KEY-----\n{SECRET}\n: [\n')
    (folder / 'big.yaml').write_text(f'# {SECRET}\n' + 'x' * MAX_FILE_BYTES)
    (folder / 'binary').write_bytes(b'\xff\xfe' + SECRET.encode())
    (folder / 'k.yaml').write_text(f'K: [1.0, "{SECRET}", 3.0, 4.0]\n')
    (folder / 'long.yaml').write_text('K: [' + ', '.join(['1.0'] * 12000) + ']\n')
    (folder / ('d' * 200)).mkdir()
    return ['g' * 300, str(folder / ('d' * 200) / ('e' * 300)), str(folder / ('s/' * 2100)),
            'a\0b', '/dev/zero', '/dev/urandom', str(fifo), str(folder), '/etc/passwd',
            '/etc/shadow', '/proc/self/environ', str(folder / 'passwd'), str(folder / 'key'),
            str(folder / 'big.yaml'), str(folder / 'binary'), str(folder / 'k.yaml'),
            str(folder / 'long.yaml'), '../../../../etc/hostname', '~/.bashrc']


def gain_file_probe() -> ProbeRow:
    from bench.reliability import ProbeRow
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    defaults = {spec.name: spec.default for spec in GAIN_POLICY_PARAMETERS}
    session = DesignSession(*linearise(params), params, 200.0,
                            _design_defaults(),
                            gain_policy_from(defaults.__getitem__))
    with tempfile.TemporaryDirectory() as folder:
        cases = _hostile_files(Path(folder))
        row = ProbeRow('gain_file: long names, devices, FIFOs, private and non-YAML files',
                       len(cases))
        accepted = crashes = echoed = slow = 0
        for case in cases:
            start = time.monotonic()
            try:
                proposal = session.propose({GAIN_FILE_PARAMETER: case})
            except Exception as err:  # noqa: B902 - a crash is what this probe counts
                crashes += 1
                row.notes.append(f'{case[:60]!r}: {type(err).__name__}')
                continue
            took = time.monotonic() - start
            accepted += proposal.accepted
            echoed += SECRET in proposal.message or 'root:' in proposal.message
            slow += took > SLOW_REFUSAL_S
        row.accepted_bad, row.crashes = accepted, crashes
        row.notes.append(f'refusals that repeat file contents: {echoed}; slower than '
                         f'{SLOW_REFUSAL_S:g} s (blocked): {slow}')
        if echoed or slow:
            row.accepted_bad = f'{accepted} (+{echoed} echoed, {slow} blocked)'
    return row


def _design_defaults() -> dict[str, object]:
    from ipc_control.nodes.gain_service import PARAMETER_TABLE
    return {name: PARAMETER_TABLE[name].default for name in DESIGN_PARAMETERS}


def x_ref_probe() -> ProbeRow:
    from bench.reliability import ProbeRow
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    model = SampledModel(*linearise(params), 200.0)
    spec = read_gain_file(default_config_dir() / 'gain_spec.yaml').K
    # (gain, from, to): each step leaves 90 % of the travel or tilt in the prediction, or is
    # not a set-point at all.
    cases = [(PAPER_K, 0.0, 0.99), (PAPER_K, 0.0, -0.99), (PAPER_K, 0.0, 0.95),
             (PAPER_K, 0.0, 0.9), (PAPER_K, -0.85, 0.85), (PAPER_K, 0.0, 1.0),
             (PAPER_K, 0.0, math.nan), (PAPER_K, 0.0, math.inf), (spec, 0.0, 0.5),
             (spec, 0.0, 0.7), (spec, 0.0, -0.99), (spec, 0.4, -0.4)]
    accepted = 0
    for gain, x_from, x_to in cases:
        problem = x_ref_violation(x_to, 1.0) or set_point_problem(
            model, gain, x_from, x_to, 10.0, 1.0, 0.5)
        accepted += problem is None
    return ProbeRow('x_ref steps the loop cannot make inside the safe travel', len(cases),
                    accepted, 0)


def plant_parameter_probe() -> ProbeRow:
    """Set the plant's safety and timing parameters live on a plant process."""
    from bench.reliability import ProbeRow
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    claim = claim_domain(BENCH_DOMAINS, purpose='probes_inputs')
    env = {'ROS_DOMAIN_ID': str(claim.domain)}
    with tempfile.TemporaryDirectory() as folder:
        plant = NodeProcess('plant', ['--ros-args', '-p', 'lockstep:=true'], Path(folder), env)
        os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
        rclpy.init()
        node = rclpy.create_node(f'probe_inputs_{os.getpid()}')
        try:
            client = AsyncParameterClient(node, 'plant')
            if not client.wait_for_services(timeout_sec=60.0):
                return ProbeRow('plant parameters set live', 0, 'plant did not start', 0)
            accepted = 0
            for name, value in PLANT_LIVE.items():
                future = client.set_parameters([Parameter(name, value=value)])
                rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
                accepted += bool(future.done() and future.result().results[0].successful)
            crashed = 0 if plant.alive() else 1
        finally:
            node.destroy_node()
            rclpy.shutdown()
            plant.stop()
            claim.release()
    return ProbeRow('plant safety and timing parameters set live (' + ', '.join(
        f'{k} {v}' for k, v in PLANT_LIVE.items()) + ')', len(PLANT_LIVE), accepted, crashed)


def probes() -> list[ProbeRow]:
    """Every probe of this module, as rows of docs/reliability.md."""
    return [gain_file_probe(), x_ref_probe(), plant_parameter_probe()]
