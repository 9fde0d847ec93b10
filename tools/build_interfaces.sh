#!/usr/bin/env bash
# Build the ROS interface packages in interfaces/ (tf2_msgs: no Jazzy wheel has it) with
# the rosidl generators from the Jazzy wheels, and install them into the venv, so that
# `from tf2_msgs.msg import TFMessage` works in it with no sourcing (like rclpy itself).
#
#   tools/build_interfaces.sh VENV
#
# `make setup` runs this after pip. Needs a C/C++ compiler, CMake and the Python headers
# (Debian: build-essential cmake python3-dev). Build trees: VENV/build/interfaces/<package>
# (incremental when run again; gone with the venv), logs: build.log in each.
set -euo pipefail

[ $# -eq 1 ] || { echo "usage: $0 VENV" >&2; exit 2; }
VENV=$(realpath "$1")
PY=$VENV/bin/python
INTERFACES=$(cd "$(dirname "$0")/../interfaces" && pwd)

fail() { echo "build_interfaces: $*" >&2; exit 1; }
for tool in cmake cc c++; do
  command -v "$tool" > /dev/null || fail "no '$tool' (Debian: apt install build-essential cmake python3-dev)"
done
PY_INCLUDE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NUMPY_INCLUDE=$("$PY" -c 'import numpy; print(numpy.get_include())')
[ -f "$PY_INCLUDE/Python.h" ] || fail "no $PY_INCLUDE/Python.h (Debian: apt install python3-dev)"

# The wheels' exported CMake targets of their Python type support
# (share/*/cmake/export_*__rosidl_generator_pyExport.cmake) name the include directories
# of the machine that built the wheels (/opt/python/cp311-cp311/...), and CMake refuses
# an imported target whose include directory does not exist: point them at ours.
{ grep -rlZ --include='*.cmake' '/opt/python/' "$VENV/share" || true; } | xargs -0 -r sed -i -E \
  -e "s#/opt/python/[^/\";]+/include/python3\.[0-9]+#$PY_INCLUDE#g" \
  -e "s#/opt/python/[^\";]+/site-packages/numpy/_core/include#$NUMPY_INCLUDE#g"
! grep -rn --include='*.cmake' '/opt/python/' "$VENV/share" >&2 || fail "paths left unrepaired (above)"

# One plain CMake build per package, installed into the venv prefix (lib/, include/,
# share/, lib/python3.X/site-packages/). Packages are built in name order: one that
# depends on another here must sort after it. AMENT_CMAKE_ENVIRONMENT_GENERATION also
# writes ament's prefix-level setup.bash / local_setup.* into the venv, as /opt/ros/jazzy
# has them (the wheels already ship each package's share/<pkg>/local_setup.*): the venv
# is then an underlay colcon can chain (no "doesn't contain any 'local_setup.*' files").
for source in "$INTERFACES"/*/; do
  name=$(basename "$source")
  build=$VENV/build/interfaces/$name
  mkdir -p "$build"
  echo "build_interfaces: $name -> $VENV (log: $build/build.log)"
  if ! {
    cmake -S "$source" -B "$build" -DCMAKE_INSTALL_PREFIX="$VENV" -DCMAKE_PREFIX_PATH="$VENV" \
      -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF -DAMENT_CMAKE_ENVIRONMENT_GENERATION=ON &&
      cmake --build "$build" --parallel "$(nproc)" &&
      cmake --install "$build"
  } > "$build/build.log" 2>&1; then
    tail -n 40 "$build/build.log" >&2
    fail "building $name failed (whole log: $build/build.log)"
  fi
  for kind in msg srv action; do  # what the package defines must import
    if [ -d "$source/$kind" ]; then
      "$PY" -c "import $name.$kind" || fail "$name was built but $name.$kind does not import"
    fi
  done
done
