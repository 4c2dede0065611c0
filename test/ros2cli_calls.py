"""
The ``ros2`` calls whose output the stand-in (``ipc_control/cli/ros2.py``) must match.

The real Jazzy CLI's answers to them are recorded once, by hand, and kept as test data
(``test/data/ros2cli_real.json``); ``test/test_ros2_fidelity.py`` makes the same calls through
the stand-in and compares. To record them again, in a throwaway clone with the real CLI
(``../shared/tools/real-ros2cli``; ``type ros2`` names ``.venv/bin/ros2`` after ``source
env.sh``), with a ROS domain of your own::

    ROS_DOMAIN_ID=203 python test/ros2cli_calls.py test/data/ros2cli_real.json

Only what legitimately varies is normalised before the comparison: numbers (values, stamps,
rates) and, for listings, which further entries a newer node may add (``subset``).
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from ipc_control.demo.processes import NodeProcess, ros_env, wait_until

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data' / 'ros2cli_real.json'
WORK = Path('runs') / 'ros2cli_calls'   # relative to ROOT: ignored by git
START_TIMEOUT = 60.0     # wall s for the nodes to come up on a loaded machine
CALL_TIMEOUT = 60.0      # wall s for one call
PUSH = 'geometry_msgs/msg/Wrench "{force: {x: 0.5}}"'


@dataclass(frozen=True)
class Call:
    """One command line, how long it runs (None: to its end) and how it is compared."""

    key: str
    command: str
    compare: str = 'same'          # 'same', 'subset' (listings) or 'head:N' (first N lines)
    interrupt_after: float | None = None   # wall s, then SIGINT (a verb that runs until then)
    # Added when the stand-in runs it: listings discover the graph this long, as the real CLI's
    # daemon had it (with no daemon, a loaded machine announces nodes over seconds).
    stand_in_args: str = ''


CALLS = (
    Call('node_list', 'ros2 node list', 'subset', stand_in_args=' --spin-time 4'),
    Call('topic_list', 'ros2 topic list', 'subset', stand_in_args=' --spin-time 4'),
    Call('topic_list_types', 'ros2 topic list -t', 'subset', stand_in_args=' --spin-time 4'),
    Call('param_get_double_array', 'ros2 param get /gain_service q'),
    Call('param_get_double', 'ros2 param get /gain_service r'),
    Call('param_get_bool', 'ros2 param get /plant lockstep'),
    Call('param_get_string', 'ros2 param get /controller gain_source_node'),
    Call('param_get_integer', 'ros2 param get /controller stats_window'),
    Call('param_get_hide_type', 'ros2 param get --hide-type /gain_service q'),
    Call('param_get_undeclared', 'ros2 param get /gain_service nosuch'),
    Call('param_get_no_node', 'ros2 param get /no_such_node q'),
    Call('param_set_equal', 'ros2 param set /controller x_ref 0.0'),
    Call('param_set_refused', 'ros2 param set /gain_service r 0.0'),
    Call('param_set_read_only', 'ros2 param set /controller v_max 5.0'),
    Call('param_list_node', 'ros2 param list /gain_service', 'subset'),
    Call('param_list_types', 'ros2 param list /gain_service --param-type', 'subset'),
    Call('param_list_all', 'ros2 param list', 'subset', stand_in_args=' --spin-time 4'),
    Call('param_list_no_node', 'ros2 param list /no_such_node'),
    Call('param_describe', 'ros2 param describe /gain_service rate_hz r'),
    Call('param_dump', 'ros2 param dump /controller', 'subset'),
    Call('param_load', 'ros2 param load /controller test/data/ros2cli_load.yaml'),
    Call('topic_echo_once', 'ros2 topic echo --once /joint_states'),
    Call('topic_echo_field', 'ros2 topic echo --once /joint_states --field name'),
    Call('topic_echo_field_array', 'ros2 topic echo --once /joint_states --field position'),
    Call('topic_echo_field_scalar',
         'ros2 topic echo --once /joint_states --field header.stamp.sec'),
    # The latched gain comes once. Twice the stand-in printed nothing (4 s, then 12 s): it had
    # seen the controller's /gain reader before the gain service's writer and subscribed
    # volatile; it now waits for a publisher (test_ros2_standin's latched-echo test).
    Call('topic_echo_latched', 'ros2 topic echo /gain', interrupt_after=12.0),
    Call('topic_hz', 'ros2 topic hz /joint_states', 'head:2', interrupt_after=10.0),
    Call('topic_pub_once', f'ros2 topic pub --once /disturbance {PUSH}'),
    Call('topic_pub_wait', f'ros2 topic pub --once -w 1 /disturbance {PUSH}'),
    Call('topic_pub_timeout',
         f'ros2 topic pub --once -w 5 --max-wait-time-secs 0.5 /disturbance {PUSH}'),
    Call('service_call', 'ros2 service call /plant/reset std_srvs/srv/Trigger'),
    Call('run_missing', 'ros2 run ipc_lmi nosuch', 'head:1'),
)

# Lines printed or not by how fast discovery went (the real CLI's and the stand-in's alike).
TIMING_LINES = re.compile(r'^(Waiting for at least # matching subscription\(s\)\.\.\.|'
                          r'waiting for service to become available\.\.\.)$')
NUMBER = re.compile(r'(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\d.])')


def normalise(text: str) -> list[str]:
    """Lines of ``text`` with every number replaced by ``#`` (values, stamps and rates vary)."""
    return [NUMBER.sub('#', line) for line in text.splitlines()]


def _settled(call: Call, result: dict[str, object], stream: str) -> list[str]:
    lines = normalise(str(result[stream]))
    if result['rc'] == 0:   # a wait that ended well may or may not have said so
        lines = [line for line in lines if not TIMING_LINES.match(line)]
    return lines


def differences(call: Call, real: dict[str, object], stand_in: dict[str, object]) -> list[str]:
    """Return what the stand-in's result differs in from the real CLI's (empty: they agree)."""
    found = []
    if real['rc'] != stand_in['rc']:
        found.append(f"exit status {stand_in['rc']} (real: {real['rc']})")
    for stream in ('stdout', 'stderr'):
        want, got = _settled(call, real, stream), _settled(call, stand_in, stream)
        if call.compare.startswith('head:'):
            lines = int(call.compare.split(':')[1])
            want, got = want[:lines], got[:lines]
        if call.compare == 'subset':
            missing = [line for line in want if line not in got]
            if missing or want[:1] != got[:1]:
                found.append(f'{stream}: lacks {missing} or first line {got[:1]} != {want[:1]}')
        elif want != got:
            found.append(f'{stream}: {got} (real: {want})')
    return found


def run_call(call: Call, env: dict[str, str], extra: str = '') -> dict[str, object]:
    """Run one call through bash after ``source env.sh``, as a user types it."""
    script = f'source ./env.sh >/dev/null && {call.command}{extra}'
    proc = subprocess.Popen(['bash', '-c', script], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        if call.interrupt_after is not None:
            time.sleep(call.interrupt_after)
            os.killpg(proc.pid, signal.SIGINT)   # Ctrl-C reaches the whole job, as in a shell
        out, err = proc.communicate(timeout=CALL_TIMEOUT)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return {'command': call.command, 'rc': proc.returncode, 'stdout': out, 'stderr': err}


def bring_up(log_dir: Path) -> list[NodeProcess]:
    """Start the robot: gain service, real-time plant (tilted) and controller."""
    config = ROOT / 'config'
    policy = ['--params-file', str(config / 'gain_policy.yaml')]
    processes = [
        NodeProcess('gain_service', ['--ros-args', *policy, '--params-file',
                                     str(config / 'gain_service.yaml'), '-p', "persist_file:=''"],
                    log_dir),
        NodeProcess('plant', ['--ros-args', '--params-file', str(config / 'plant.yaml'),
                              '-p', 'initial_state:=[0.0, 0.0, 0.05, 0.0]'], log_dir),
        NodeProcess('controller', ['--ros-args', *policy, '--params-file',
                                   str(config / 'controller.yaml')], log_dir)]
    ready = {'gain_service': 'initial design', 'plant': 'plant ready',
             'controller': 'applied gain version 1'}
    for process in processes:
        if not process.wait_for_output(ready[process.name], START_TIMEOUT):
            stop(processes)
            raise RuntimeError(f'{process.name} did not start: {process.output()[-2000:]}')
    return processes


def stop(processes: list[NodeProcess]) -> None:
    for process in processes:
        process.stop()


def record(calls: tuple[Call, ...], log_dir: Path,
           stand_in: bool = False) -> dict[str, dict[str, object]]:
    """Bring the robot up, make every call in order, stop the robot; return the results."""
    (ROOT / WORK).mkdir(parents=True, exist_ok=True)
    processes = bring_up(log_dir)
    try:
        env = ros_env()
        wait_until(lambda: False, 2.0)   # let the loop run before the first call
        return {call.key: run_call(call, env, call.stand_in_args if stand_in else '')
                for call in calls}
    finally:
        stop(processes)


if __name__ == '__main__':
    if len(sys.argv) < 2:
        sys.exit('usage: python test/ros2cli_calls.py OUT.json [KEY ...]  (with the real ros2 '
                 'on PATH; KEYs: record only these calls, keep the others of OUT.json)')
    out, keys = Path(sys.argv[1]), set(sys.argv[2:])
    results = json.loads(out.read_text()) if keys and out.exists() else {}
    results.update(record(tuple(c for c in CALLS if not keys or c.key in keys),
                          ROOT / WORK / 'logs'))
    out.write_text(json.dumps(results, indent=1, sort_keys=True) + '\n')
    print(f'{len(results)} calls in {out}')
