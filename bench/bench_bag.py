"""
Benchmark: write a synthetic one-hour 200 Hz run through the recorder's writer, analyse it.

``python -m bench.bench_bag [--minutes 60] [--storage mcap|sqlite3]``

The run has joint_states and motor_voltage at 200 Hz (720k each per hour), a gain change every
minute (60 segments) and /diagnostics at 1 Hz. It is written with ``BagRecorder`` exactly as
``record`` writes (flush every 0.5 s of run time), then ``analyze`` runs on it in a child
process, whose wall time and peak resident memory (ru_maxrss) are the analysis figures.
Targets (issue 5): analysis of the one-hour bag < 30 s and < 1 GB. A full hour saves
bench/results/bag.json (bag_sqlite3.json for sqlite3).
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any

from bench.common import RESULTS, save_json
from ipc_control.bag.writer import BagRecorder, FLUSH_PERIOD_S
from ipc_control.design.model import PAPER_K
from ipc_lmi.arguments import positive_int
from ipc_lmi.contract import (
    DIAG_X_REF, DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE, FLOAT64_ARRAY_TYPE, FLOAT64_TYPE,
    GAIN_TOPIC, JOINT_NAMES, JOINT_STATE_TYPE, JOINT_STATES_TOPIC, MOTOR_VOLTAGE_TOPIC,
    resolved_name)
import numpy as np
from rosbags.typesys import get_typestore, Stores

RATE_HZ = 200.0
NS_PER_S = 1_000_000_000
EPOCH_NS = 1_700_000_000 * NS_PER_S
STATE_DELAY_NS = 300_000
COMMAND_DELAY_NS = 800_000
TARGET_S = 30.0
TARGET_BYTES = 1 << 30
FULL_RUN_MINUTES = 60
GAIN_SCALES = (1.0, 1.2)
THETA0 = 0.1
DECAY = 2.0
OMEGA = 3.5

JOINTS = resolved_name(JOINT_STATES_TOPIC)
VOLTAGE = resolved_name(MOTOR_VOLTAGE_TOPIC)
GAIN = resolved_name(GAIN_TOPIC)

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def joint_state(stamp_ns: int, x: float, theta: float) -> bytes:
    msg = T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=stamp_ns // NS_PER_S,
                                                   nanosec=stamp_ns % NS_PER_S),
            frame_id=''),
        name=list(JOINT_NAMES), position=np.array([x, theta]),
        velocity=np.array([0.0, 0.0]), effort=np.array([0.0, 0.0]))
    return bytes(TS.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def float64(value: float) -> bytes:
    return bytes(TS.serialize_cdr(T['std_msgs/msg/Float64'](data=value), 'std_msgs/msg/Float64'))


def gain(k: np.ndarray) -> bytes:
    layout = T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    return bytes(TS.serialize_cdr(T['std_msgs/msg/Float64MultiArray'](layout=layout, data=k),
                                  'std_msgs/msg/Float64MultiArray'))


def diagnostics(stamp_ns: int) -> bytes:
    status = T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name='controller', message='ok', hardware_id='bench',
        values=[T['diagnostic_msgs/msg/KeyValue'](key=DIAG_X_REF, value='0.0')])
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=stamp_ns // NS_PER_S, nanosec=0),
            frame_id=''),
        status=[status])
    return bytes(TS.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))


def write_bag(path: Path, storage: str, minutes: int) -> dict[str, Any]:
    """Write the synthetic run; return messages, write time (only the recorder's calls), size."""
    recorder = BagRecorder(path, storage, {'recorder': 'bench.bench_bag'})
    recorder.create()
    for topic, msgtype in ((JOINTS, JOINT_STATE_TYPE), (VOLTAGE, FLOAT64_TYPE),
                           (GAIN, FLOAT64_ARRAY_TYPE), (DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE)):
        recorder.add_topic(topic, msgtype, [])
    per_flush = int(FLUSH_PERIOD_S * RATE_HZ)
    write_s = 0.0
    k = 0
    base_gain = np.asarray(PAPER_K, float)
    for minute in range(minutes):
        batch: list[tuple[str, int, bytes]] = []
        k_gain = base_gain * GAIN_SCALES[minute % len(GAIN_SCALES)]
        for i in range(int(60 * RATE_HZ)):
            stamp = k * NS_PER_S // int(RATE_HZ)
            t = i / RATE_HZ
            theta = THETA0 * math.exp(-DECAY * t) * math.cos(OMEGA * t)
            recv = EPOCH_NS + stamp
            if i == 0:
                batch.append((GAIN, recv + STATE_DELAY_NS // 2, gain(k_gain)))
            batch.append((JOINTS, recv + STATE_DELAY_NS, joint_state(stamp, 0.0, theta)))
            batch.append((VOLTAGE, recv + COMMAND_DELAY_NS,
                          float64(float(k_gain[2] * theta))))
            if i % int(RATE_HZ) == 0:
                batch.append((DIAGNOSTICS_TOPIC, recv + COMMAND_DELAY_NS + 1, diagnostics(stamp)))
            k += 1
            if k % per_flush == 0:
                start = time.perf_counter()
                for topic, ts, raw in batch:
                    recorder.write(topic, ts, raw)
                recorder.flush()
                write_s += time.perf_counter() - start
                batch = []
    start = time.perf_counter()
    recorder.close()
    write_s += time.perf_counter() - start
    size = sum(p.stat().st_size for p in path.iterdir())
    return {'messages': sum(recorder.counts.values()), 'counts': recorder.counts,
            'write_s': write_s, 'bag_bytes': size}


def analyse(path: Path, out: Path) -> dict[str, float]:
    """Run ``analyze`` in a child process; return its wall time and peak memory."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    result = subprocess.run([sys.executable, '-m', 'ipc_control.cli.analyze', str(path),
                             '--out', str(out), '--no-progress'],
                            capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if result.returncode != 0:
        raise SystemExit(f'analyze failed: {result.stderr.strip()}')
    report = json.loads((out / 'report.json').read_text())
    return {'analysis_s': wall, 'peak_rss_bytes': max(peak_kib, before) * 1024,
            'segments': len(report['segments'])}


def main() -> None:
    """Write, analyse, print and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--minutes', type=positive_int, default=60)
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    parser.add_argument('--keep', type=Path, help='keep the bag and report in this folder')
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix='bench_bag_'))
    try:
        written = write_bag(work / 'run', args.storage, args.minutes)
        analysed = analyse(work / 'run', work / 'report')
        if args.keep:
            shutil.copytree(work, args.keep, dirs_exist_ok=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    n = written['messages']
    figures = {
        'storage': args.storage, 'minutes': args.minutes, 'rate_hz': RATE_HZ,
        'messages': n, 'counts': written['counts'], 'bag_mb': written['bag_bytes'] / 1e6,
        'write_s': written['write_s'], 'write_msgs_per_s': n / written['write_s'],
        'analysis_s': analysed['analysis_s'], 'analysis_msgs_per_s': n / analysed['analysis_s'],
        'analysis_peak_rss_mb': analysed['peak_rss_bytes'] / 1e6,
        'segments': analysed['segments'],
        'target_analysis_s': TARGET_S, 'target_memory_mb': TARGET_BYTES / 1e6,
        'meets_time_target': analysed['analysis_s'] < TARGET_S,
        'meets_memory_target': analysed['peak_rss_bytes'] < TARGET_BYTES,
        'machine': {'cpus': os.cpu_count(), 'loadavg_1min': os.getloadavg()[0],
                    'python': platform.python_version()},
        'command': f'python -m bench.bench_bag --minutes {args.minutes} '
                   f'--storage {args.storage}',
        'note': 'analysis_s is the wall time of the analyze executable (start-up, reading, '
                'metrics, plots and reports); peak memory is its ru_maxrss',
    }
    print(f'bag: {n} messages ({args.minutes} min, {args.storage}, '
          f'{figures["bag_mb"]:.1f} MB)')
    print(f'write: {figures["write_msgs_per_s"]:,.0f} msgs/s ({written["write_s"]:.1f} s)')
    print(f'analysis: {figures["analysis_s"]:.1f} s ({figures["analysis_msgs_per_s"]:,.0f} '
          f'msgs/s), peak memory {figures["analysis_peak_rss_mb"]:.0f} MB, '
          f'{figures["segments"]} segments; targets < {TARGET_S:g} s: '
          f'{figures["meets_time_target"]}, < 1 GB: {figures["meets_memory_target"]}')
    if args.minutes == FULL_RUN_MINUTES:
        name = 'bag.json' if args.storage == 'mcap' else f'bag_{args.storage}.json'
        RESULTS.mkdir(exist_ok=True)
        save_json(RESULTS / name, figures)


if __name__ == '__main__':
    main()
