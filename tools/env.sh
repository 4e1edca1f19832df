# Sourced (bash): the environment of the workspace, as sourcing a ROS install's setup.bash would
# give it: the venv (ROS 2 Kilted wheels) as the underlay, ros2_ws/install as the overlay.
_isac_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_isac_venv="${ISAC_VENV:-$_isac_root/.venv}"
export VIRTUAL_ENV="$_isac_venv"
export PATH="$_isac_venv/bin:$PATH"
export AMENT_PREFIX_PATH="$_isac_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$_isac_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# The wheels keep their shared libraries in site-packages/ros_*.libs and venv/lib.
_isac_libs="$_isac_venv/lib"
for _d in "$_isac_venv"/lib/python3.11/site-packages/ros_*.libs; do
  [ -d "$_d" ] && _isac_libs="$_isac_libs:$_d"
done
export LD_LIBRARY_PATH="$_isac_libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1   # libraries are on the path already: no re-exec
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export PYTHONUNBUFFERED=1
export RCUTILS_COLORIZED_OUTPUT="${RCUTILS_COLORIZED_OUTPUT:-0}"
if [ -f "$_isac_root/ros2_ws/install/local_setup.bash" ]; then
  case $- in *u*) _isac_u=1; set +u ;; *) _isac_u=0 ;; esac   # colcon's scripts read unset variables
  # shellcheck disable=SC1091
  COLCON_CURRENT_PREFIX="$_isac_root/ros2_ws/install" . "$_isac_root/ros2_ws/install/local_setup.bash"
  [ "$_isac_u" = 1 ] && set -u
  unset _isac_u
fi
unset _isac_root _isac_venv _isac_libs _d
