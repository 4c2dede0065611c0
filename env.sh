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
# What a sourced Jazzy install sets (its setup.bash): `ros2 doctor` and tools that ask which
# distribution they run on read these. A value of your own stays.
export ROS_DISTRO="${ROS_DISTRO:-jazzy}" ROS_VERSION="${ROS_VERSION:-2}"
export ROS_PYTHON_VERSION="${ROS_PYTHON_VERSION:-3}"
# No DDS discovery traffic leaves the machine unless the user asks for it.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Loopback UDP for user data, not shared memory (config/fastdds.xml says why); a profile
# of your own stays in force. The nodes set the same default themselves.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_ipc_root/install/ipc_lmi/share/ipc_lmi/config/fastdds.xml}"
# The ROS wheels install their ament index (share/ament_index: sensor_msgs, rclpy, ...) into
# the venv's prefix: with it on AMENT_PREFIX_PATH, after the overlay, a real ros2 CLI finds
# every package (`ros2 interface show sensor_msgs/msg/JointState`, `ros2 pkg list`).
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac
# The ros2 CLI is not on PyPI: without a real ros2 on PATH, a stand-in covers what the README
# asks for (run, param, service call of Trigger services, topic pub/echo --once) with the
# first lines Jazzy prints, and names what is available for anything else.
if ! command -v ros2 >/dev/null 2>&1; then
    ros2() { python -m ipc_control.cli.ros2 "$@"; }
fi
# The matrices here are tiny (4x4, 5x5): BLAS threads only add contention on a busy machine.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export IPC_LMI_ROOT="$_ipc_root"
unset _ipc_root
