"""
Stopped readers against the lockstep loop: stop the recorder again and again, watch the plant.

Starts ``record``, ``controller`` (lockstep, command_info on) and ``plant`` (lockstep) as
processes, then stops the recorder ``--stops`` times for ``--stop-seconds`` each (SIGSTOP, then
SIGCONT and a pause) and reads the plant time that passed during each stop from
``joint_states``. A stop during which less than two states went by is a **freeze**: a writer
waited for the stopped reader (docs/recording.md, "Transport"). At the end every process is
stopped and the bag is checked for gaps (``analyze``'s rules). ``--profile none`` runs the
same with an empty Fast DDS profile (rmw_fastrtps' shared memory), for comparison; by default
the project's ``config/fastdds.xml``. Saves ``bench/results/stall[_none].json``.

    python -m bench.bench_stall --stops 200 --stop-seconds 0.25
    python -m bench.bench_stall --stops 200 --stop-seconds 0.25 --profile none
"""
from __future__ import annotations

import argparse
from dataclasses import asdict
import os
from pathlib import Path
import signal
import tempfile
import time

from bench.common import BENCH_DOMAINS, RESULTS, save_json
from ipc_control.analysis.report import analyse
from ipc_control.bag.reader import read_bag
from ipc_control.demo.processes import claim_domain, NodeProcess
from ipc_lmi.arguments import positive_float, positive_int
from ipc_lmi.contract import JOINT_STATES_TOPIC
from ipc_lmi.dds import PROFILE_VARIABLE
from ipc_lmi.ros.runner import init_ros
from ipc_lmi.ros.wire import RECORD_STREAM_QOS
import numpy as np
import rclpy
from sensor_msgs.msg import JointState

EMPTY_PROFILE = ('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
                 '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
# Plant time a stop must see pass to count as no freeze: two states.
FREEZE_BELOW_S = 0.01
PAUSE_S = 0.3          # wall s between stops
DRAIN_S = 3.0          # wall s after the last stop, for repairs to reach the recorder


def main() -> int:
    """Run the stops and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--stops', type=positive_int, default=100)
    parser.add_argument('--stop-seconds', type=positive_float, default=0.25)
    parser.add_argument('--profile', choices=['project', 'none'], default='project')
    parser.add_argument('--output', type=Path, default=None)
    args = parser.parse_args()
    output = args.output or RESULTS / ('stall.json' if args.profile == 'project'
                                       else 'stall_none.json')
    claim = claim_domain(BENCH_DOMAINS, purpose='bench_stall')
    os.environ['ROS_DOMAIN_ID'] = str(claim.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory(prefix='bench_stall_') as folder:
        logs = Path(folder)
        if args.profile == 'none':
            empty = logs / 'empty_profile.xml'
            empty.write_text(EMPTY_PROFILE)
            os.environ[PROFILE_VARIABLE] = str(empty)
        init_ros()
        try:
            advances_s, recording = run_stops(logs, args.stops, args.stop_seconds)
        finally:
            rclpy.try_shutdown()
            claim.release()
    advances = np.asarray(advances_s)
    freezes = int(np.sum(advances < FREEZE_BELOW_S))
    summary = {
        'benchmark': 'stall',
        'command': (f'python -m bench.bench_stall --stops {args.stops} --stop-seconds '
                    f'{args.stop_seconds:g} --profile {args.profile}'),
        'load_average_before': os.getloadavg(),
        'profile': args.profile,
        'stops': args.stops,
        'freezes': freezes,
        'plant_s_per_stop': {'min': float(advances.min()), 'median': float(np.median(advances)),
                             'max': float(advances.max())},
        'recording': recording,
    }
    print(f'{args.profile} profile: {freezes} freezes in {args.stops} stops of '
          f'{args.stop_seconds:g} s; plant time per stop min {advances.min():.3f} s, median '
          f'{np.median(advances):.3f} s; bag: {recording["samples"]}, '
          f'{recording["missing"]} samples missing')
    save_json(output, summary)
    return 0


def run_stops(logs: Path, stops: int, stop_s: float) -> tuple[list[float], dict]:
    """Start the three processes, stop the recorder ``stops`` times; return advances, bag."""
    node = rclpy.create_node('bench_stall')
    latest: list[float] = []

    def on_state(msg: JointState) -> None:
        latest.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        del latest[:-1]

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.02)

    node.create_subscription(JointState, JOINT_STATES_TOPIC, on_state, RECORD_STREAM_QOS)
    started = []
    advances = []
    try:
        record = NodeProcess('record', ['--output', str(logs / 'bag')], logs)
        started.append(record)
        if not record.wait_for_output('record: recording', 60.0):
            raise SystemExit(f'record did not start: {record.output()}')
        started.append(NodeProcess('controller', [
            '--ros-args', '-p', 'lockstep:=true', '-p', 'publish_command_info:=true'], logs))
        spin_for(3.0)
        started.append(NodeProcess('plant', [
            '--ros-args', '-p', 'lockstep:=true', '-p', 'initial_state:=[0.0, 0.0, 0.05, 0.0]'],
            logs))
        while not latest or latest[0] < 1.0:
            spin_for(0.1)
        for _ in range(stops):
            before = latest[0]
            os.kill(record.pid, signal.SIGSTOP)
            try:
                spin_for(stop_s)
                advances.append(latest[0] - before)
            finally:
                os.kill(record.pid, signal.SIGCONT)
            spin_for(PAUSE_S)
        spin_for(DRAIN_S)
    finally:
        for process in reversed(started):
            process.stop()
        node.destroy_node()
    check = analyse(read_bag(logs / 'bag', progress=False)).recording
    after_start = [gap for gap in check.gaps if gap.end_s > 0.0]
    recording = {'samples': {c.stream: c.samples for c in check.streams},
                 'missing': sum(gap.missing for gap in after_start),
                 'gaps': [asdict(gap) for gap in after_start[:10]]}
    return advances, recording


if __name__ == '__main__':
    raise SystemExit(main())
