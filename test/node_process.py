"""
Start the package's executables as separate processes, the way `ros2 run` would, and end them.

Every process gets the test run's own ROS_DOMAIN_ID and LOCALHOST discovery, writes its output
to a log file, and is ended by its PID (SIGINT, then SIGKILL) even when a test fails.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Callable, Sequence

from ament_index_python.packages import get_package_prefix


def executable(name: str) -> Path:
    """Return `<prefix>/lib/ipc_lmi/<name>`, found through the ament index like `ros2 run`."""
    return Path(get_package_prefix('ipc_lmi')) / 'lib' / 'ipc_lmi' / name


def ros_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of a child process: this run's domain, discovery kept on this machine."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra or {})
    return env


class NodeProcess:
    """One executable of the package running as its own process, with its log."""

    def __init__(self, name: str, args: Sequence[str], log_dir: Path,
                 env: dict[str, str] | None = None) -> None:
        self.name = name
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
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output():
                return True
            if not self.alive():
                return text in self.output()
            time.sleep(0.05)
        return False

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send `sig` to this process only (by PID), wait, then SIGKILL; return the exit code."""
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
    """Poll `predicate` until it holds or `timeout` seconds pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()
