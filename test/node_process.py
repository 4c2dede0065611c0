"""The process helpers of the tests: the package's own (ipc_control.processes)."""
from ipc_control.processes import (  # noqa: F401
    executable, NodeProcess, ros_env, run_executable, wait_until)
