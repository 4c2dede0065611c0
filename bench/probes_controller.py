"""
Reliability rows for issue 21 items 3-6 (the controller's inputs): ``probes()``.

Items 3, 5 and 6 need the graph and real processes: ``test/test_foreign_inputs.py`` runs them
(plant, controller, a ``rogue_gain`` process that leaves 10 ms after its gain, plausible states
at 1 kHz from before the controller starts and at 4.4 kHz, 1e6-entry gains at 5 Hz) and records
its measurements here. Item 4 (forged stamps, jumps, duplicate joints) is the parser's and runs
in-process, as does the bounded refusal log of item 6.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import PROBE_LOG_ENV
from ipc_control.design.gain_check import check_gain
from ipc_control.design.model import linearise, PAPER_K
from ipc_control.loop.control_law import GainHolder
from ipc_control.loop.controller_core import ControllerCore
from ipc_control.loop.safety import (
    derive_state_bounds, JointStateParser, SafetyLimits, SafetyMonitor)
from ipc_control.loop.sources import SourceVerdict, WRITER_BOUND
from ipc_lmi.contract import CART_JOINT, JOINT_NAMES, PENDULUM_JOINT
from ipc_lmi.physical import default_config_dir, load_physical_params

ROOT = Path(__file__).resolve().parent.parent
PROCESS_TESTS = ROOT / 'test' / 'test_foreign_inputs.py'
PERIOD = 0.005
HUGE = 1_000_000
HUGE_OFFERS = 25   # 5 s at 5 Hz


class _Lines:
    """A logger that keeps what it is given (to measure the log)."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, message: str, **kwargs: Any) -> None:
        self.lines.append(message)

    warning = error = info


def _stamp_probes() -> Any:
    """Item 4: forged stamps, a jump stamped ahead, duplicate joints, into the parser."""
    from bench.reliability import ProbeRow
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    names, now = list(JOINT_NAMES), 100.0
    forged = [(names, [0.0, 0.3], stamp) for stamp in (
        0.0, -1.0, now - 5.0, now - 0.2, 1e9, now + 0.0031, now + PERIOD / 2, now)]
    forged += [(names, [0.0, 0.45], now + k * PERIOD) for k in (3, 6, 10)]   # 15-50 ms ahead
    forged.append(([CART_JOINT, PENDULUM_JOINT, PENDULUM_JOINT], [0.0, 0.3, 0.0], now + PERIOD))
    accepted = 0
    causes: dict[str, int] = {}
    for got_names, position, stamp in forged:
        parser = JointStateParser(derive_state_bounds(params), PERIOD, max_ahead=1.0)
        parser.parse(names, [0.0, 0.0], [0.0, 0.0], now)
        accepted += parser.parse(got_names, position, [0.0] * len(got_names), stamp) is not None
        causes[parser.last_drop_cause] = causes.get(parser.last_drop_cause, 0) + 1
    return ProbeRow('forged stamps, jumps ahead, duplicate joints (parser)', len(forged),
                    accepted, 0, notes=['dropped by cause: ' + ', '.join(
                        f'{cause} {count}' for cause, count in sorted(causes.items()))])


def _log_probe() -> Any:
    """Item 6 in-process: 1e6-entry gains offered 25 times; log lines, bytes, time each."""
    from bench.reliability import ProbeRow
    a, b = linearise(load_physical_params(default_config_dir() / 'physical.yaml'))
    log = _Lines()
    core = ControllerCore(
        holder=GainHolder(PAPER_K, source='probe'),
        monitor=SafetyMonitor(SafetyLimits(0.5, 1.0, 0.01), latch_stale=False),
        parser=JointStateParser(), check_gain=lambda gain: check_gain(gain, a, b),
        mode='loop_thread', x_ref=0.0, v_max=10.0, watchdog_timeout=1.0,
        gain_source='gain_service', loop_now=time.monotonic, log=log)
    huge = [0.5] * HUGE
    began = time.perf_counter()
    for _ in range(HUGE_OFFERS):
        core.offer_gain(huge, None, lambda: SourceVerdict((), False),
                        lambda: (WRITER_BOUND, '/gain_service'), 0.0)
    each_ms = (time.perf_counter() - began) / HUGE_OFFERS * 1e3
    size = sum(len(line) for line in log.lines)
    return ProbeRow(f'1e6-entry gains, {HUGE_OFFERS} offers (controller core)', HUGE_OFFERS,
                    core.gains_accepted, 0, notes=[
                        f'{len(log.lines)} log line(s), {size} bytes; {each_ms:.3f} ms per '
                        'refusal'])


def _process_rows() -> list[Any]:
    """Items 3, 5, 6 on processes (test/test_foreign_inputs.py); one row per recorded probe."""
    from bench.reliability import ProbeRow
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / 'probes.jsonl'
        done = subprocess.run(
            [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(PROCESS_TESTS)],
            cwd=ROOT, env={**os.environ, PROBE_LOG_ENV: str(log)}, capture_output=True,
            text=True, timeout=600)
        found = [json.loads(line) for line in log.read_text().splitlines()] if (
            log.exists()) else []
    summary = (done.stdout.strip().splitlines() or ['no output'])[-1]
    rows = []
    for item in found:
        name, fault = item['probe'], item.get('fault')
        if name.startswith('rogue gain'):
            rows.append(ProbeRow(name, item['tried'], item['foreign_commands'], 0,
                                 balanced=f'fault {fault}', notes=[
                                     f"{item['arrived']} of {item['tried']} gains arrived, "
                                     f"{item['applied']} applied, {item['foreign_commands']} "
                                     f"of {item['commands']} commands answered them"]))
        elif name.startswith('other writers'):
            dropped = {k: v for k, v in item['dropped'].items() if v != '0'}
            rows.append(ProbeRow(
                f"plausible states at {item['early_hz']} Hz (before start) and "
                f"{item['fast_hz']} Hz, forged stamps", item['sent'], item['answered'], 0,
                balanced=f'fault {fault}', notes=[
                    f"{item['answered']} of {item['commands']} commands answered them; "
                    f'dropped {dropped}']))
        elif name.startswith('huge gains'):
            rows.append(ProbeRow(name, item['tried'], 0, 0, balanced=f'fault {fault}', notes=[
                f"log +{item['log_bytes']} bytes in {item['log_lines']} line(s); "
                f"{item['states_per_s']} states/s taken ({item['plant_states_per_s']}/s "
                'reached the probe)']))
    if done.returncode != 0 or len(rows) < 3:
        rows.append(ProbeRow('controller input processes (test_foreign_inputs.py)', 1,
                             'test failed', 0, notes=[summary]))
    return rows


def probes() -> list[Any]:
    """Return the rows of issue 21 items 3-6."""
    return [_stamp_probes(), _log_probe(), *_process_rows()]


if __name__ == '__main__':
    for row in probes():
        print(row)
