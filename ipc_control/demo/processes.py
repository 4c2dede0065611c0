"""
Start the package's executables as processes, the way `ros2 run` would, and end them by PID.

Used by the demo, the benchmarks and the tests. Every child gets ``ROS_DOMAIN_ID`` of the
caller and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so no discovery traffic leaves the
machine. A run claims its own domain with ``claim_domain`` (a lock file per domain keeps two
runs on one machine apart).
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Callable, IO, Sequence

from ament_index_python.packages import get_package_prefix
from ipc_lmi.dds import use_project_profile
from ipc_lmi.errors import ProcessError

PACKAGE = 'ipc_lmi'
LOCK_DIR = Path('/tmp')


def executable(name: str) -> Path:
    """Return `<prefix>/lib/ipc_lmi/<name>`, found through the ament index like `ros2 run`."""
    return Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE / name


def ros_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of a child process: the caller's domain, discovery kept on this machine."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    use_project_profile(env)
    env.update(extra or {})
    return env


class DomainClaim:
    """A ROS domain id held for this process's lifetime through an flock'ed file."""

    def __init__(self, domain: int, handle: IO[str]) -> None:
        self.domain = domain
        self._handle = handle

    def release(self) -> None:
        self._handle.close()


def claim_domain(candidates: range, purpose: str = 'run') -> DomainClaim:
    """Claim the first free domain of ``candidates``, starting at a PID-dependent offset."""
    start = os.getpid() % len(candidates)
    for offset in range(len(candidates)):
        domain = candidates[(start + offset) % len(candidates)]
        handle = (LOCK_DIR / f'ipc_lmi_domain_{domain}.lock').open('w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        handle.write(f'{purpose} {os.getpid()}\n')
        handle.flush()
        return DomainClaim(domain, handle)
    raise ProcessError(f'no free ROS domain in {candidates.start}..{candidates.stop - 1}')


class NodeProcess:
    """One executable of the package running as its own process, with its log file."""

    def __init__(self, name: str, args: Sequence[str], log_dir: Path,
                 env: dict[str, str] | None = None) -> None:
        self.name = name
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f'{name}-{time.monotonic_ns()}.log'
        self._log = self.log_path.open('wb')
        self.popen = subprocess.Popen(
            [str(executable(name)), *args], stdout=self._log, stderr=subprocess.STDOUT,
            env=ros_env(env), start_new_session=True)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._log.closed:    # also readable after stop()
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """Wait until the log contains ``text``; False on timeout or if the process ended."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output():
                return True
            if not self.alive():
                return text in self.output()
            time.sleep(0.05)
        return False

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` to this process only (by PID), wait, then SIGKILL; return its code."""
        if self.alive():
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout=timeout)
        self._log.close()
        return self.popen.returncode

    def kill(self) -> None:
        """SIGKILL, as a crash would."""
        self.stop(signal.SIGKILL)


def run_executable(name: str, args: Sequence[str], timeout: float = 120.0,
                   env: dict[str, str] | None = None,
                   cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run a command-line executable of the package to completion and capture its output."""
    return subprocess.run([str(executable(name)), *args], capture_output=True, text=True,
                          timeout=timeout, env=ros_env(env), cwd=cwd)


def wait_until(predicate: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` seconds pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()
