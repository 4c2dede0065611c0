"""
The process helpers of the tests: the package's own (ipc_control.demo.processes).

Also the one way to spin a test's own node until something holds: ``spin_until`` of
``ipc_lmi.ros.runner``, the same the tools and benchmarks use.
"""
from __future__ import annotations

from ipc_control.demo.processes import (  # noqa: F401
    executable, NodeProcess, ros_env, run_executable, wait_until)
from ipc_lmi.ros.runner import spin_until  # noqa: F401
