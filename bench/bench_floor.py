"""
Benchmark: the machine's floor for one control cycle, without ROS, in C and in Python.

``python -m bench.bench_floor [--cycles 2000]``

One loop at 200 Hz, as the controller's loop thread: sleep to an absolute monotonic deadline,
take every datagram waiting on a loopback UDP socket (a "state" that a second thread sends
every 5 ms), send one 16-byte datagram (a "command"). It prints the CPU time of the loop thread
per cycle, in Python (``socket``) and, where a C compiler is found, in C (``bench/floor_loop.c``,
compiled into a temporary folder). The controller's loop thread does this and also the rcl
take, its checks, the law and Fast DDS's publish (docs/controller.md, "Where a cycle's CPU
goes"); the difference is what ROS and Python add on this machine. Saves
``runs/bench_floor.json`` (ignored by git), or ``--output``: ``make bench`` runs it next to the
plant's and the controller's benchmarks and puts its figures in the README table, so the CPU
figures of a run can be read against this host's floor in the same run (the host's vCPUs run
up to 2x slower per cycle in some hours than in others).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import socket
import subprocess
import tempfile
import threading
import time

from bench.common import save_json
from ipc_lmi.arguments import positive_int

PERIOD_S = 0.005
STATE_BYTES, COMMAND_BYTES = 120, 16
OUT = Path('runs') / 'bench_floor.json'
C_SOURCE = Path(__file__).resolve().parent / 'floor_loop.c'


def _bound_socket() -> socket.socket:
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(('127.0.0.1', 0))
    return udp


def _drain(udp: socket.socket) -> int:
    taken = 0
    try:
        while True:
            udp.recv(256, socket.MSG_DONTWAIT)
            taken += 1
    except BlockingIOError:
        return taken


def python_loop(cycles: int) -> dict[str, float]:
    """Run the loop in Python; return its CPU per cycle (us) and the states it took."""
    loop, plant = _bound_socket(), _bound_socket()
    stop = threading.Event()

    def send_states() -> None:
        deadline = time.monotonic()
        while not stop.is_set():
            deadline += PERIOD_S
            time.sleep(max(0.0, deadline - time.monotonic()))
            plant.sendto(b'x' * STATE_BYTES, loop.getsockname())
            _drain(plant)

    sender = threading.Thread(target=send_states, daemon=True)
    sender.start()
    taken, deadline, start = 0, time.monotonic(), time.thread_time_ns()
    for _ in range(cycles):
        deadline += PERIOD_S
        time.sleep(max(0.0, deadline - time.monotonic()))
        taken += _drain(loop)
        loop.sendto(b'v' * COMMAND_BYTES, plant.getsockname())
    cpu_us = (time.thread_time_ns() - start) / cycles / 1e3
    stop.set()
    sender.join()
    return {'cpu_per_cycle_us': cpu_us, 'states_taken': taken}


def c_loop(cycles: int) -> dict[str, object] | None:
    """Compile and run the loop in C; None when no C compiler is found."""
    compiler = shutil.which('cc') or shutil.which('gcc')
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory() as folder:
        binary = Path(folder) / 'floor_loop'
        subprocess.run([compiler, '-O2', '-pthread', f'-DCYCLES={cycles}', '-o', str(binary),
                        str(C_SOURCE)], check=True)
        printed = subprocess.run([str(binary)], check=True, capture_output=True,
                                 text=True).stdout.strip()
    return {'printed': printed, 'cpu_per_cycle_us': float(printed.split()[2])}


def main() -> None:
    """Run both loops, print and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--cycles', type=positive_int, default=2000)
    parser.add_argument('--output', type=Path, default=OUT,
                        help=f'where the figures go (default {OUT}; make bench: bench/results/)')
    args = parser.parse_args()
    cycles = args.cycles
    result = {'benchmark': 'floor', 'command': f'python -m bench.bench_floor --cycles {cycles}',
              'cycles': cycles, 'load_average_1min': os.getloadavg()[0],
              'python': python_loop(cycles), 'c': c_loop(cycles)}
    print(f"Python loop: {result['python']['cpu_per_cycle_us']:.1f} us CPU per cycle")
    print(result['c']['printed'] if result['c'] else 'C loop: no C compiler found')
    save_json(args.output, result)


if __name__ == '__main__':
    main()
