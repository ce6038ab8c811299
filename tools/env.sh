# Source this file (bash) to get the BTC toolchain: the .venv with the ROS 2 Jazzy wheels, the
# colcon defaults of the workspace, and (when built) the workspace overlay.
#   source tools/env.sh
_btc_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export BTC_ROOT="$_btc_root"
export VIRTUAL_ENV="$_btc_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# The ROS wheels install their share/ and lib/ into the venv prefix: that is the underlay.
case ":${AMENT_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}";; esac
case ":${CMAKE_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}";; esac
export COLCON_DEFAULTS_FILE="$_btc_root/ros2_ws/colcon/defaults.yaml"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Generated message libraries carry no RPATH: the overlay's setup.bash puts them on LD_LIBRARY_PATH.
if [ -f "$_btc_root/ros2_ws/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  . "$_btc_root/ros2_ws/install/setup.bash"
fi
unset _btc_root
