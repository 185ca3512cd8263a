# Enter the Robbit environment:  source ros2_ws/activate.sh   (bash or zsh, from any directory)
# After it, Python sees rclpy and robbit_msgs, `ros2 run`-style executables resolve through the
# ament index, and the robbit-* console scripts are on PATH. `make setup` creates what it needs.
if [ -n "${BASH_VERSION:-}" ]; then
  _robbit_ws="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
elif [ -n "${ZSH_VERSION:-}" ]; then
  # shellcheck disable=SC2296
  _robbit_ws="$(cd "$(dirname "${(%):-%x}")" && pwd)"
else
  echo "robbit: source ros2_ws/activate.sh from bash or zsh" >&2
  return 1 2>/dev/null || exit 1
fi
_robbit_root="$(dirname "$_robbit_ws")"
if [ ! -f "$_robbit_root/.venv/bin/activate" ] || [ ! -f "$_robbit_ws/install/setup.sh" ]; then
  echo "robbit: environment not built; run 'make setup' in $_robbit_root" >&2
  unset _robbit_ws _robbit_root
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
. "$_robbit_root/.venv/bin/activate"
# The venv is the ROS underlay (the wheels install share/ and lib/ there).
case ":${AMENT_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *)
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}";; esac
case ":${CMAKE_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *)
  export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}";; esac
# The overlay: robbit packages (PYTHONPATH, AMENT_PREFIX_PATH, LD_LIBRARY_PATH for robbit_msgs).
COLCON_CURRENT_PREFIX="$_robbit_ws/install"
# shellcheck disable=SC1091
. "$_robbit_ws/install/local_setup.sh"
unset COLCON_CURRENT_PREFIX
case ":$PATH:" in *":$_robbit_ws/install/robbit_bin:"*) ;; *)
  export PATH="$_robbit_ws/install/robbit_bin:$PATH";; esac
# Discovery stays on this host; ROS_LOCALHOST_ONLY would override the range in Jazzy.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset ROS_LOCALHOST_ONLY
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROBBIT_ROOT="$_robbit_root"
unset _robbit_ws _robbit_root
