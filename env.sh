# Source me from bash: `source env.sh` puts this shell into the ipc_lmi environment
# (the venv with the pinned ROS 2 Jazzy wheels, then the colcon install overlay).
# Run `make test` or `make demo` once first: they create the venv and the build.
_ipc_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -f "$_ipc_root/.venv/bin/activate" ] || [ ! -f "$_ipc_root/install/setup.bash" ]; then
    echo "env.sh: no venv or build under $_ipc_root; run 'make build' there first" >&2
    unset _ipc_root
    return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_ipc_root/.venv/bin/activate"
# colcon's setup script reads unset variables: lift `set -u` around it if the caller has it.
case $- in *u*) _ipc_nounset=1; set +u ;; *) _ipc_nounset= ;; esac
# shellcheck disable=SC1091
source "$_ipc_root/install/setup.bash"
[ -n "$_ipc_nounset" ] && set -u
unset _ipc_nounset
# No DDS discovery traffic leaves the machine unless the user asks for it.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# `ros2 run ipc_lmi X` and `ros2 param ...` without the ros2 CLI (it is not on PyPI): a small
# stand-in that runs our executables and our `param` tool. A real ros2 on PATH wins.
if ! command -v ros2 >/dev/null 2>&1; then
    ros2() {
        local prefix
        prefix="$(python -c 'from ament_index_python.packages import get_package_prefix as g; print(g("ipc_lmi"))')" || return 1
        case "$1 $2" in
            "run ipc_lmi") local exe="$3"; shift 3; "$prefix/lib/ipc_lmi/$exe" "$@" ;;
            "param "*) shift; "$prefix/lib/ipc_lmi/param" "$@" ;;
            *) echo "ros2 stand-in (env.sh): only 'ros2 run ipc_lmi EXE' and 'ros2 param set|get|list' are available here" >&2; return 2 ;;
        esac
    }
fi
# The matrices here are tiny (4x4, 5x5): BLAS threads only add contention on a busy machine.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export IPC_LMI_ROOT="$_ipc_root"
unset _ipc_root
