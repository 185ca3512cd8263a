#!/usr/bin/env bash
# Build ros2_ws with colcon inside .venv (the venv is the ROS prefix). Called by `make setup`
# when a package source changed since the last successful build.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv"
ws="$root/ros2_ws"
die() { echo "error: $*" >&2; exit 1; }

command -v cmake >/dev/null 2>&1 \
  || die "cmake not found on PATH: robbit_msgs needs it (Debian: apt-get install cmake)"
cc="${CC:-cc}"; cxx="${CXX:-c++}"
command -v "$cc" >/dev/null 2>&1 || die "no C compiler ('$cc') on PATH: install one (Debian: apt-get install gcc)"
command -v "$cxx" >/dev/null 2>&1 || die "no C++ compiler ('$cxx') on PATH: install one (Debian: apt-get install g++)"
[ -x "$venv/bin/colcon" ] || die "no colcon in $venv: run 'make setup' (it creates the environment)"

# The venv is the underlay: CMake finds the wheels' packages there, ament finds their share/.
export PATH="$venv/bin:$PATH" CMAKE_PREFIX_PATH="$venv" AMENT_PREFIX_PATH="$venv"
export VIRTUAL_ENV="$venv" PYTHONDONTWRITEBYTECODE=1
cd "$ws"
# One build at a time (several shells may run make setup at once).
exec 9>"$ws/.build.lock"
flock 9
echo "build: colcon build in $ws"
if ! colcon build --symlink-install --event-handlers console_direct- summary+ \
    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$venv/bin/python" \
    >"$ws/build.log" 2>&1; then
  failed="$(grep -oE 'Failed +<<< [a-z_]+' "$ws/build.log" | awk '{print $3}' | head -n1)"
  die "colcon build failed${failed:+ in $failed}: see $ws/log/latest_build/${failed:-}${failed:+/stdout_stderr.log} (summary in $ws/build.log)"
fi
grep -E '^Summary' "$ws/build.log" || true

# robbit-* commands on PATH without putting every node name there: one directory of links,
# robbit-<executable> (underscores as hyphens) -> lib/<package>/<executable>, that
# ros2_ws/activate.sh prepends to PATH.  setup.py installs each executable once, into
# lib/<package>/ only, so `ros2 pkg executables` lists each node once.
bin="$ws/install/robbit_bin"
rm -rf "$bin" && mkdir -p "$bin"
for exe in "$ws"/install/robbit_*/lib/robbit_*/*; do
  [ -f "$exe" ] && [ -x "$exe" ] || continue
  name="$(basename "$exe")"
  ln -s "$exe" "$bin/robbit-${name//_/-}"
done
touch "$ws/install/.robbit-built"
