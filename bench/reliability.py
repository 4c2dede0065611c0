"""
The reliability report: ``python -m bench.reliability`` (``make reliability``).

Runs the bad-input probes in this process (design inputs, states, gains: each tried value is
either refused with a reason, accepted, or crashes) and the fault probes on processes
(``test/test_faults.py``: a stopped plant, a fall and its recovery, a lossy and delayed state
path through the relay), then rewrites ``docs/reliability.md`` from the results.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
import json
import math
import os
from pathlib import Path
import random
import subprocess
import sys
import tempfile
from typing import Any, Callable

from bench import probes_bags, probes_controller, probes_inputs
from bench.common import PROBE_LOG_ENV
from ipc_control.design.gain_check import check_gain
from ipc_control.design.lmi import LmiDesigner
from ipc_control.design.model import linearise
from ipc_control.design.request import DESIGN_PARAMETERS, DesignRequest
from ipc_control.loop.safety import derive_state_bounds, JointStateParser
from ipc_lmi.contract import JOINT_NAMES
from ipc_lmi.errors import IpcLmiError
from ipc_lmi.physical import default_config_dir, load_physical_params

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / 'docs' / 'reliability.md'
FAULT_TESTS = ROOT / 'test' / 'test_faults.py'
FAULT_TIMEOUT_S = 900.0
RANDOM_STATES = 8000     # as many malformed states as the attack
PERIOD = 0.005           # s, the plant's state period
DEFAULTS = {
    'q': [100.0, 1.0, 2000.0, 1.0], 'q_full': [], 'r': 1.0, 'x0': [0.0, 0.0, 0.1, 0.0],
    'decay_rate': 0.0, 'v_max_bound': 0.0, 'robust_cart_mass': [], 'robust_rod_mass': [],
    'robust_rod_half_length': [], 'robust_motor_alpha': [], 'robust_motor_beta': [],
}
BAD_DESIGN_INPUTS: list[dict[str, Any]] = [
    {'robust_rod_mass': [0.5, 1e160]}, {'robust_rod_mass': [0.5, 1e300]},
    {'robust_rod_half_length': [0.5, 1e300]}, {'robust_rod_half_length': [1e-300, 1.0]},
    {'robust_rod_mass': [1e-300, 1.0]}, {'robust_cart_mass': [1e-300, 1.0]},
    {'robust_motor_alpha': [0.0, 1.0]}, {'robust_motor_beta': [1.2, 0.8]},
    {'x0': [0.0, 0.0, 1e300, 0.0]}, {'x0': [0.0, 0.0, 1e154, 0.0]},
    {'x0': [1e-300, 0.0, 0.0, 0.0]}, {'x0': [0.0, 0.0, 0.0, 0.0]}, {'x0': [0.0, 0.0, 2.0, 0.0]},
    {'q': [math.nan, 1.0, 1.0, 1.0]}, {'q': [-1.0, 1.0, 1.0, 1.0]}, {'q': [1e300, 1.0, 1.0, 1.0]},
    {'q': [1, 1, 1, 1]}, {'q': [0.0, 0.0, 0.0, 0.0]}, {'q_full': ''}, {'q_full': [0.0] * 16},
    {'q_full': [1.0] * 15}, {'r': 0.0}, {'r': math.inf}, {'r': 1e300}, {'r': 'x'},
    {'decay_rate': -1.0}, {'decay_rate': math.nan}, {'v_max_bound': -1.0},
]
BAD_GAINS: list[Any] = [
    [0.0, 0.0, 0.0, 0.0], [0.0003, 16.5, 64.4, 9.2], [math.nan, 1.0, 1.0, 1.0],
    [math.inf, 1.0, 1.0, 1.0], [1e6, 0.0, 0.0, 0.0], [1.0, 2.0], [1.0] * 5, ['a', 'b', 'c', 'd'],
    [-10.0, -16.5, -64.4, -9.2], [10.0, 16.5, 1e300, 9.2],
]


@dataclass
class ProbeRow:
    """One line of the table."""

    probe: str
    tried: int
    accepted_bad: int | str = 0
    crashes: int | str = 0
    zero_volt: str = '-'
    data_lost: str = '-'
    delivered: str = '-'
    balanced: str = '-'
    notes: list[str] = field(default_factory=list)


def _tally(name: str, cases: list[Any], attempt: Callable[[Any], object]) -> ProbeRow:
    row = ProbeRow(name, len(cases))
    accepted_bad = crashes = 0
    for case in cases:
        try:
            attempt(case)
        except IpcLmiError:
            continue
        except Exception as err:  # noqa: B902 - a crash is what this probe counts
            crashes += 1
            row.notes.append(f'{case!r}: {type(err).__name__}: {err}')
            continue
        accepted_bad += 1
        row.notes.append(f'accepted {case!r}')
    row.accepted_bad, row.crashes = accepted_bad, crashes
    return row


def design_probes() -> list[ProbeRow]:
    """Bad design parameters through DesignRequest, and the issue's offline call."""
    rows = [_tally('design parameters (gain service)', BAD_DESIGN_INPUTS,
                   lambda changes: DesignRequest.from_parameters({**DEFAULTS, **changes}))]
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    a, b = linearise(params)
    designer = LmiDesigner(a, b)
    offline = [[0.0, 0.0, 1e154, 0.0], [0.0, 0.0, 1e300, 0.0], [1e-300, 0.0, 0.0, 0.0]]
    rows.append(_tally('LmiDesigner.solve x0 (offline)', offline,
                       lambda x0: designer.solve([100.0, 1.0, 2000.0, 1.0], 1.0, x0)))
    assert set(DEFAULTS) == set(DESIGN_PARAMETERS)
    return rows


def state_probes() -> list[ProbeRow]:
    """Malformed, non-finite, implausible, duplicated states into the controller's parser."""
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    bounds = derive_state_bounds(params)
    names = list(JOINT_NAMES)
    cases = [
        ([JOINT_NAMES[0]], [0.0], [0.0], 1), (names, [0.0], [0.0, 0.0], 1),
        (names, [math.nan, 0.0], [0.0, 0.0], 1), (names, [0.0, 0.0], [0.0, math.inf], 1),
        (names, [0.0, 0.0], [0.0, 1e300], 1), (names, [0.0, 0.45], [0.0, 0.0], 1),
        (names, [0.0, 0.0], [30.0, 0.0], 1), (names, [0.0, 0.0], [0.0, 0.0], 0),
        (names, [0.0, 0.0], [0.0, 0.0], -1),
    ]

    def attempt(case: tuple) -> None:
        parser = JointStateParser(bounds)
        parser.parse(names, [0.0, 0.0], [0.0, 0.0], 1.0)
        got_names, position, velocity, step = case
        if parser.parse(got_names, position, velocity, 1.0 + step * PERIOD) is None:
            raise IpcLmiError(parser.last_drop_reason)

    rows = [_tally('bad states (one each)', cases, attempt)]
    generator = random.Random(14)
    parser = JointStateParser(bounds)
    parser.parse(names, [0.0, 0.0], [0.0, 0.0], 1.0)
    accepted = 0
    for k in range(RANDOM_STATES):
        state = [generator.choice((-1.0, 1.0)) * 10.0 ** generator.uniform(-1.0, 300.0)
                 for _ in range(4)]
        got = parser.parse(names, [state[0], state[2]], [state[1], state[3]],
                           1.0 + (k + 1) * PERIOD)
        accepted += got is not None
    rows.append(ProbeRow(f'random states, magnitudes 0.1 to 1e300 ({RANDOM_STATES})',
                         RANDOM_STATES, accepted, 0, notes=[f'dropped {parser.drops.total}']))
    return rows


def gain_probes() -> list[ProbeRow]:
    """Gains a rogue or careless publisher could offer, through the controller's check."""
    params = load_physical_params(default_config_dir() / 'physical.yaml')
    a, b = linearise(params)
    return [_tally('gains on the gain topic (values)', BAD_GAINS,
                   lambda gain: check_gain(gain, a, b, 200.0))]


def fault_probes() -> tuple[list[ProbeRow], int, str]:
    """Run test/test_faults.py on processes; return its rows, exit status and summary line."""
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / 'probes.jsonl'
        env = {**os.environ, PROBE_LOG_ENV: str(log)}
        done = subprocess.run(
            [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(FAULT_TESTS)],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=FAULT_TIMEOUT_S)
        lines = log.read_text().splitlines() if log.exists() else []
    rows = []
    for line in lines:
        item = json.loads(line)
        row = ProbeRow(item['probe'], item['tried'])
        if 'zero_volt_ms' in item:
            row.zero_volt = ', '.join(f'{t:g}' for t in item['zero_volt_ms']) + ' ms'
            row.balanced = 'yes (no latch)' if item['fault'] == 'none' else item['fault']
        if 'recovered' in item:
            row.balanced = f'{item["recovered"]} of {item["tried"]} recovered'
        if 'rate_hz' in item:
            row.probe += f' ({item["rate_hz"]} msg/s)'
            row.accepted_bad = 0 if item['dropped'] else 'unknown'
            row.balanced = (f'yes, peak tilt {item["tilt"]:.3f} rad' if item['balanced']
                            else f'no ({item["fault"]}, tilt {item["tilt"]:.3f} rad)')
        if 'dropped_as_foreign' in item:
            # Best effort: a rogue message not counted was lost on the way, or used.
            unseen = item['tried'] - item['dropped_as_foreign']
            row.accepted_bad = 0 if unseen <= 0 else (
                f'at most {unseen} (the rest dropped as from another publisher)')
            row.balanced = 'yes (no fault)' if item['fault'] == 'none' else item['fault']
        if 'delivered' in item:
            row.delivered = f'{item["delivered"]:.1%}'
            row.data_lost = f'{1.0 - item["delivered"]:.1%} of states'
            row.balanced = (f'yes, peak tilt {item["tilt"]:.3f} rad' if item['balanced']
                            else f'no ({item["fault"]}, tilt {item["tilt"]:.3f} rad)')
        rows.append(row)
    summary = (done.stdout.strip().splitlines() or ['no output'])[-1]
    return rows, done.returncode, summary


def render(rows: list[ProbeRow], fault_status: int, fault_summary: str) -> str:
    """Return the Markdown of docs/reliability.md."""
    stamp = datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    table = ['| probe | inputs tried | accepted bad values | crashes | time to 0 V (after the '
             'last state) | data lost | states delivered (of those sent) | balanced |',
             '|---|---|---|---|---|---|---|---|']
    for row in rows:
        table.append(f'| {row.probe} | {row.tried} | {row.accepted_bad} | {row.crashes} | '
                     f'{row.zero_volt} | {row.data_lost} | {row.delivered} | {row.balanced} |')
    notes = [f'- {row.probe}: {note}' for row in rows for note in row.notes[:5]]
    return '\n'.join([
        '# Reliability: fault and bad-input probes',
        '',
        f'Generated by `make reliability` (`python -m bench.reliability`) on {stamp}; do not '
        'edit by hand. The fault probes are `test/test_faults.py` on real processes '
        f'(exit status {fault_status}: `{fault_summary}`).',
        '',
        *table,
        '',
        *(['Notes:', '', *notes, ''] if notes else []),
        STATIC_TEXT,
    ])


STATIC_TEXT = """## What the probes check, and the design behind it

**Bad inputs.** Design parameters are checked for physical plausibility before any arithmetic
(`ipc_control/design/request.py`, `lmi_inputs.py`): robust factors within [0.1, 10], x0 within
`|x| <= 10 m, |xdot| <= 10 m/s, |theta| <= pi/2, |thetadot| <= 50 rad/s`, Q entries and R within
1e-12..1e12, every corner of a robust box within the plausible physical parameters. The
designer refuses any result whose gamma, P or K is not finite. Gains need a margin: slowest
pole at most -0.1 1/s and sampled spectral radius at most 0.9999 (`min_decay_rate`,
`max_spectral_radius` on the controller).

**File inputs and live limits** (issue 21, `bench/probes_inputs.py`). A file named by a
parameter (`gain_file`) is untrusted (`ipc_lmi/untrusted_file.py`): only a regular file of at
most 64 kB is opened, without blocking (a FIFO or device is refused by its type, a too-long
name by the OS's own error), and a refusal names the problem, never the file's text (a YAML
error by line and column only). Any exception in a parameter callback is answered as a
refusal at the service boundary (`ParameterServices`), logged in one bounded line
(`ipc_lmi/bounded_log.py`). A set-point step is refused when the step predicted with the gain
in force would take the cart beyond 90 % of `x_limit` or the rod beyond 90 % of
`theta_limit` (`ipc_control/loop/set_point.py`). The plant's `supply_voltage`,
`command_timeout`, `publish_rate_hz` and `real_time_factor`, and every node's `use_sim_time`,
are start-up only; `docs/security.md` lists every live parameter.

**Plausible states** (`ipc_control/loop/safety.py`, `derive_state_bounds`). With the drive at
the 12 V supply and a push of up to 30 N (a 30 N push already topples the robot), the largest
force on the cart is `F = alpha 12 V + 30 N`; the speed is at most the terminal speed
`F / beta`; the rod's rate at most its free fall from upright to inverted, `sqrt(3 g / l)`,
plus `3 dv / (4 l)` for a cart speed change of twice that speed; the cart's acceleration at most
all forces (drive, push, back-EMF at top speed, the rod's centripetal pull `m l w^2`) on the
cart alone; the rod's at most gravity, the push and that cart acceleration through the pivot,
over `J`. Each bound is doubled. For the shipped robot: speed 12.5 m/s, rod rate 81 rad/s, cart
acceleration 884 m/s^2, rod acceleration 2863 rad/s^2. A velocity may change by at most its
acceleration bound times the stamp step, a position must match the trapezoid of its velocities
to within `a h^2 / 4`, and stamps must come as the plant makes them: after the last good
(used) state, by a whole number of plant periods (`1 / rate_hz`), at most `watchdog_timeout`
plant seconds ahead; a stamp of 0, negative, seconds back or 1e9 s is dropped and moves nothing
(time going back is never a restart: only after `watchdog_timeout` without a state does the
next one start afresh). A state more than 2 periods after the last good one is used only once
the next state confirms it, so the dynamics bound stays tight: a jump from 0 to 0.45 rad is
0.45 rad from the trapezoid against 0.018 rad allowed in 5 ms and 0.072 rad in 10 ms; stamped
30 ms ahead (where `a h^2 / 4` allows 0.64 rad) it waits for a confirmation that never comes.
A joint named twice is dropped (`states_dropped_duplicate_joint`). Each cause has its own
counter, `states_dropped_<cause>` (`STATE_DROP_CAUSES` in `ipc_lmi/contract.py`).

**Fail-safe timing.** `stale_timeout` is 10 ms (two periods at 200 Hz): with no valid state
for that long the controller commands 0 V. It is checked each cycle and, on the executor,
every `stale_timeout / 3` on the wall clock (a loop cycle alone would add a period; with
`use_sim_time` a stopped plant stops `/clock` and the control timer with it). A stale state
does not latch on the wall clock; the watchdog latches after `watchdog_timeout` (1 s) without
states, and with `use_sim_time` a plant that ran on 0.1 s (`stale_latch_timeout`) without a
valid state latches. In lockstep a stopped plant stops the physics with it, and the controller
sends nothing unsolicited.

**State QoS.** The timed controller subscribes to `joint_states` best effort, depth 64
(`CONTROLLER_STATE_QOS`): a lost state is never resent late, and a flood of bad messages
cannot push the last good one out before it is taken (19 ms of a 3.4 kHz flood); every
message costs one parse and a few comparisons. Lockstep keeps reliable, depth 1: every state
is answered. The recorder must record every message: reliable, depth 1000 (the recorder is
not changed here).

**Recovery after a fall** (issue 10): `reset` the plant, then `rearm` the controller:

    ros2 service call /plant/reset std_srvs/srv/Trigger
    ros2 service call /controller/rearm std_srvs/srv/Trigger

A latched controller sends 5 commands of 0 V and then nothing (the plant holds 0 V by its
zero-order hold and its own command timeout); its wall-clock fail-safe is silent while
latched. So a reset plant holds the robot at `initial_state` (with `wait_for_command`, the
shipped default) until the first command of the re-armed controller, whatever `initial_state`
is, as long as it is inside the controller's limits (otherwise `rearm` says which limit).
The first state after the reset is dropped as a jump; the next is used.

**Who sent it** (`ipc_lmi/ros/gid_subscription.py`, `ipc_control/loop/sources.py`): each
state and gain comes with its writer's GID (rcl's `rmw_message_info_t`, which Jazzy's rclpy
does not pass on); it is used only if the ROS graph lists that GID under `state_source_node`
(states) or `gain_source_node` (gains) in the controller's namespace when the message is
judged. Other writers' states are dropped (`states_dropped_foreign_publisher`,
`_unidentified_publisher`) however plausible or fast; a gain whose writer is not named the
gain service within 1 s is refused, so one that published and left is never applied. Within
the bound writer the message numbers still form one series (`states_dropped_other_publisher`);
see `docs/security.md`.

**Bounded logging**: a refused gain, request or dropped state is logged in one line of at most
240 characters naming its size and cause (never its entries), at most once per cause every
5 s (`ipc_lmi/bounded_log.py`).

**Soak** (`python -m pytest -m soak test/test_soak.py`, 10 min of random SIGSTOP/SIGCONT and
kills of plant, controller and gain service): a node that stops answering is reported with
every thread's stack (`kill -USR1`). What looked like a wedged plant (issue 14 item 10: it
published but did not answer `reset`) was a lost service response: the plant had reset, and
rmw_fastrtps logged `failed to send response (timeout): client will not receive response`.
A server sends a response only to a client whose response reader it has discovered, and waits
100 ms for that; a client created just before the call, on a loaded machine, is not always
discovered in time. The plant's executor was waiting normally. Callers keep one client per
service and call again when no response comes (reset and rearm are safe to repeat); the real
`ros2 service call` creates a new client each time and can wait forever in the same case.
"""


def main() -> int:
    """Run every probe, write docs/reliability.md; exit 1 if a probe accepted or crashed."""
    rows = (design_probes() + state_probes() + gain_probes() + probes_inputs.probes()
            + probes_bags.probes() + probes_controller.probes())
    fault_rows, status, summary = fault_probes()
    rows += fault_rows
    REPORT.write_text(render(rows, status, summary) + '\n')
    print(REPORT.read_text())
    bad = [row for row in rows if row.crashes or (row.accepted_bad and 'random' not in row.probe)]
    return 1 if bad or status != 0 else 0


if __name__ == '__main__':
    sys.exit(main())
