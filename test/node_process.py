"""The process helpers of the tests: the package's own (ipc_control.demo.processes)."""
from ipc_control.demo.processes import (  # noqa: F401
    executable, NodeProcess, ros_env, run_executable, wait_until)
