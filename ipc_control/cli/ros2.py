"""
The ``ros2`` stand-in of ``env.sh``: the verbs a user reaches for first, without ros2cli.

The ``ros2`` command line is not on PyPI; ``env.sh`` defines a shell function ``ros2`` that
runs this module when no real ``ros2`` is on the PATH. Where it implements a verb it prints
and exits as Jazzy's ros2cli does (test/test_ros2_fidelity.py compares it with the real
CLI's recorded output):

* ``ros2 run ipc_lmi EXE [ARGS]``: the package's executables (this process becomes the node);
* ``ros2 node list``;
* ``ros2 param set|get|list|describe|dump|load``: ``ipc_control/cli/param.py``;
* ``ros2 service call SERVICE std_srvs/srv/Trigger``: e.g. ``/plant/reset``;
* ``ros2 topic list|echo|hz|pub``: ``ipc_control/cli/ros2_topic.py``.

Anything else is answered with one line saying what is available. ``ros2 launch`` is not
here (launch is not on PyPI either): README, "One command", says what replaces it.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
from typing import Sequence

from ipc_control.cli.ros2_graph import (
    cli_node, discover, node_names, SPIN_TIME_S, StandInError)
from ipc_lmi.arguments import positive_float
from ipc_lmi.exit_status import EXIT_DONE, EXIT_FAILED, run_command

PACKAGE = 'ipc_lmi'
AVAILABLE = ('ros2 stand-in (env.sh; the ros2 CLI is not installed): available are '
             '`ros2 run ipc_lmi EXE`, `ros2 node list`, '
             '`ros2 param set|get|list|describe|dump|load`, '
             '`ros2 service call SERVICE std_srvs/srv/Trigger`, '
             '`ros2 topic list|echo|hz|pub`')
NO_LAUNCH = ('ros2 stand-in (env.sh): no `ros2 launch` here (launch and launch_ros are not on '
             'PyPI); start the nodes one per shell as the README says ("Running it by hand"), '
             'or run `make demo`')
TRIGGER_TYPES = ('std_srvs/srv/Trigger', 'std_srvs/Trigger')
WAIT_S = 10.0            # wall s to wait for a service's answer


def _executables() -> tuple[Path, list[str]]:
    from ament_index_python.packages import get_package_prefix
    folder = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and os.access(p, os.X_OK))
    return folder, names


def run(argv: Sequence[str]) -> int:
    """``ros2 run PACKAGE EXE [ARGS]``: replace this process with the executable."""
    if len(argv) < 2:
        raise StandInError('usage: ros2 run ipc_lmi EXE [ARGS]')
    package, name, *args = argv
    if package != PACKAGE:
        raise StandInError(f"Package '{package}' not found (this stand-in runs {PACKAGE} only)")
    folder, names = _executables()
    if name not in names:
        # ros2run's one line, then what there is.
        raise StandInError(f'No executable found\n({PACKAGE} has: {", ".join(names)})')
    path = folder / name
    os.execv(str(path), [str(path), *args])
    return EXIT_FAILED  # not reached: execv replaces the process or raises OSError


def node_list(argv: Sequence[str]) -> int:
    """``ros2 node list [-a] [-c]``: the full names, sorted."""
    parser = argparse.ArgumentParser(prog='ros2 node list')
    parser.add_argument('-a', '--all', action='store_true', help='Display all nodes even '
                        'hidden ones')
    parser.add_argument('-c', '--count-nodes', action='store_true')
    parser.add_argument('--spin-time', type=positive_float, default=SPIN_TIME_S)
    args = parser.parse_args(list(argv))
    with cli_node() as node:
        discover(node, args.spin_time)
        names = sorted(n.full_name for n in node_names(node)) if not args.all else sorted(
            namespace.rstrip('/') + '/' + name
            for name, namespace in node.get_node_names_and_namespaces())
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) != len(names):
            print('WARNING: Be aware that there are nodes in the graph that share an exact '
                  'name, which can have unintended side effects.', file=sys.stderr)
        print(*names, sep='\n')
    return EXIT_DONE


def service_call(argv: Sequence[str]) -> int:
    """``ros2 service call SERVICE std_srvs/srv/Trigger``: print request and response."""
    if len(argv) < 2 or argv[1] not in TRIGGER_TYPES:
        raise StandInError('this stand-in calls std_srvs/srv/Trigger services only, e.g. '
                           '`ros2 service call /plant/reset std_srvs/srv/Trigger`')
    from ipc_control.cli.ros2_graph import spin
    from std_srvs.srv import Trigger
    with cli_node() as node:
        client = node.create_client(Trigger, argv[0])
        if not client.service_is_ready():
            print('waiting for service to become available...', flush=True)
            if not client.wait_for_service(timeout_sec=WAIT_S):
                raise StandInError(f'service {argv[0]} not available after {WAIT_S:g} s')
        request = Trigger.Request()
        print(f'requester: making request: {request!r}\n')
        future = client.call_async(request)
        if not spin(node, future.done, WAIT_S) or future.result() is None:
            raise StandInError(f'service {argv[0]} did not answer')
        print(f'response:\n{future.result()!r}\n')
        return EXIT_DONE


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``ros2 COMMAND ...``; exit 1 with one line for anything unavailable."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command, rest = (argv[0], argv[1:]) if argv else ('', [])

    def body() -> int:
        if command == 'run':
            return run(rest)
        if command == 'param':
            from ipc_control.cli.param import main as param_main
            return param_main(rest, ros2cli=True)
        if command == 'service' and rest[:1] == ['call']:
            return service_call(rest[1:])
        if command == 'node' and rest[:1] == ['list']:
            return node_list(rest[1:])
        if command == 'topic' and rest[:1] and rest[0] in ('list', 'echo', 'hz', 'pub'):
            from ipc_control.cli.ros2_topic import topic_command as topic_main
            return topic_main(rest)
        if command == 'launch':
            raise StandInError(NO_LAUNCH)
        raise StandInError(AVAILABLE)
    return run_command('ros2', body, verbatim=True)


if __name__ == '__main__':
    sys.exit(main())
