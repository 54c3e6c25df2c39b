#!/usr/bin/env bash
# Build the dmg_msgs interface package into the venv prefix, so that
# `.venv/bin/python -c "from dmg_msgs.srv import PlanInHand"` works with no environment set.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv"
py="$venv/bin/python"

# The ros-jazzy message wheels export CMake targets that name the include folders of the machine
# that built them; point them at this interpreter's (idempotent: only the foreign paths match).
py_inc="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_inc="$("$py" -c 'import numpy; print(numpy.get_include())')"
{ grep -rlE '/opt/python/cp311-cp311/(include/python3.11|lib/python3.11/site-packages/numpy/_core/include)' \
    "$venv/share" --include='*.cmake' 2>/dev/null || true; } \
  | xargs -r sed -i \
      -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" \
      -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g"

build="$root/ros2_ws/build/dmg_msgs"
mkdir -p "$build"
export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" PATH="$venv/bin:$PATH"
cmake -S "$root/ros2_ws/src/dmg_msgs" -B "$build" \
  -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF \
  -DCMAKE_BUILD_TYPE=Release > "$build.log" 2>&1 || { tail -40 "$build.log"; exit 1; }
cmake --build "$build" -j 2 >> "$build.log" 2>&1 || { tail -40 "$build.log"; exit 1; }
cmake --install "$build" >> "$build.log" 2>&1 || { tail -40 "$build.log"; exit 1; }
"$py" -c "from dmg_msgs.srv import PlanInHand; from dmg_msgs.action import ExecutePlan" \
  || { echo "dmg_msgs built but does not import"; exit 1; }
echo "dmg_msgs built into $venv"
