"""
The exit status of every command and node, in one table, and the one runner of the commands.

Every command line (``design``, ``analyze``, ``report``, ``identify``, ``param``, the ``ros2``
stand-in) returns through ``run_command``, so the same kind of outcome has the same status
everywhere; nodes end through ``ipc_lmi.ros.runner.run_node`` with the same constants (a node
stopped by SIGINT or SIGTERM has done its job: 0). docs/architecture.md prints the table.
"""
from __future__ import annotations

import os
import sys
from typing import Callable

from ipc_lmi.errors import BagError, ConfigError, DesignInputError, IpcLmiError, SignalError

EXIT_DONE = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a command Ctrl-C ended

EXIT_CODES: dict[int, str] = {
    EXIT_DONE: 'done (a node: ended by SIGINT, SIGTERM or a shutdown)',
    EXIT_FAILED: 'refused or failed: an infeasible design, a check that failed, a refused '
                 'parameter, a node that could not start or run',
    EXIT_USAGE: 'usage or bad input: wrong arguments (argparse), a config, gain file or bag '
                'that cannot be read or is out of range',
    EXIT_INTERRUPTED: 'interrupted (Ctrl-C) before the command finished; nothing half-written',
}

# The errors that mean the input cannot be used (EXIT_USAGE); every other IpcLmiError is a
# refusal or a failure of the work itself (EXIT_FAILED).
BAD_INPUT_ERRORS: tuple[type[IpcLmiError], ...] = (
    ConfigError, DesignInputError, BagError, SignalError)


def run_command(prog: str, body: Callable[[], int], note: str = '',
                verbatim: bool = False) -> int:
    """
    Run a command's ``body`` and map what ends it to the table's exit status.

    ``body`` returns its own status (EXIT_DONE, or EXIT_FAILED for a check that failed). An
    expected error is one line on stderr, ``PROG: bad input: ...`` or ``PROG: failed: ...``,
    never a traceback; Ctrl-C is ``PROG: interrupted``; a closed stdout (``| head``) is not an
    error (what was asked is done). ``note`` ends each of those lines (e.g. 'nothing written');
    ``verbatim`` prints an error's own text alone (the ``ros2`` stand-in and ``param`` print
    what the real ``ros2`` CLI prints, e.g. 'Node not found'). Anything else is a bug and keeps
    its traceback.
    """
    suffix = f' ({note})' if note else ''

    def line(kind: str, err: Exception) -> str:
        return str(err) if verbatim else f'{prog}: {kind}: {err}{suffix}'
    try:
        return body()
    except BAD_INPUT_ERRORS as err:
        print(line('bad input', err), file=sys.stderr)
        return EXIT_USAGE
    except IpcLmiError as err:
        print(line('failed', err), file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        if not verbatim:
            print(f'{prog}: interrupted{suffix}', file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader stopped (e.g. head): send the rest of the output nowhere, quietly.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_DONE
