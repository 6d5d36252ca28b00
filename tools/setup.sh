#!/usr/bin/env bash
# Sets up VIRDAS-ROS from nothing: .venv/, pinned wheels, the virdas_msgs interface
# package built with cmake into the venv, and the project itself (editable).
# Idempotent: each step is skipped when a stamp shows its inputs are unchanged.
set -euo pipefail

repo_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv_dir="${VIRDAS_VENV:-$repo_dir/.venv}"
build_dir="$repo_dir/build/msg_defs"
python_for_venv="${PYTHON:-python3}"
started_s=$(date +%s)

say() { printf '[setup] %s\n' "$*"; }
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }
stamp_ok() { [[ -f "$venv_dir/.stamp-$1" && "$(cat "$venv_dir/.stamp-$1")" == "$2" ]]; }
write_stamp() { printf '%s' "$2" >"$venv_dir/.stamp-$1"; }

# 1. Virtual environment (CPython 3.11 to 3.13: the ROS wheels exist for 3.10 to 3.13, the
#    Open CASCADE wheel of the STEP import, cadquery-ocp-novtk, for 3.11 and later).
if [[ ! -x "$venv_dir/bin/python" ]]; then
  version=$("$python_for_venv" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  case "$version" in
    3.11|3.12|3.13) ;;
    *) echo "[setup] error: $python_for_venv is Python $version; the ROS Jazzy and Open CASCADE wheels need 3.11 to 3.13 (set PYTHON=...)" >&2; exit 1 ;;
  esac
  say "creating $venv_dir with Python $version"
  "$python_for_venv" -m venv "$venv_dir"
fi
venv_python="$venv_dir/bin/python"
# The ROS wheels' bootstrapper re-executes python once with LD_LIBRARY_PATH set; a
# guard variable inherited from a parent python would skip that, so drop it here.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

# 2. Pinned wheels.
requirements_hash=$(hash_of "$repo_dir/requirements.txt" "$repo_dir/requirements-build.txt")
if ! stamp_ok requirements "$requirements_hash"; then
  say "installing pinned wheels (first time: about a minute)"
  "$venv_python" -m pip install --quiet --disable-pip-version-check \
    -r "$repo_dir/requirements.txt" -r "$repo_dir/requirements-build.txt"
  write_stamp requirements "$requirements_hash"
  rm -f "$venv_dir/.stamp-msgs"  # a new rosidl needs a rebuild
fi

# 3. The wheels were built in a manylinux image; some exported CMake targets name its
#    Python include dir and numpy include dir. Point them at this venv's.
py_include=$("$venv_python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
site_packages=$("$venv_python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
py_tag=$("$venv_python" -c 'import sys; print("cp%d%d" % sys.version_info[:2])')
py_minor=$("$venv_python" -c 'import sys; print("python%d.%d" % sys.version_info[:2])')
manylinux_prefix="/opt/python/$py_tag-$py_tag"
if grep -rlq --include='*.cmake' "$manylinux_prefix" "$venv_dir/share" 2>/dev/null; then
  say "rewriting manylinux paths in the venv's CMake exports"
  grep -rl --include='*.cmake' "$manylinux_prefix" "$venv_dir/share" | while read -r cmake_file; do
    sed -i \
      -e "s#$manylinux_prefix/lib/$py_minor/site-packages#$site_packages#g" \
      -e "s#$manylinux_prefix/include/$py_minor#$py_include#g" \
      "$cmake_file"
  done
fi

# 4. The interface package, built with plain cmake (no colcon) into the venv.
ld_path="$venv_dir/lib"
for libs in "$site_packages"/ros_*.libs "$site_packages"/*.libs; do
  [[ -d "$libs" ]] && ld_path="$ld_path:$libs"
done
msgs_hash=$(hash_of "$repo_dir"/msg_defs/virdas_msgs/CMakeLists.txt "$repo_dir"/msg_defs/virdas_msgs/package.xml "$repo_dir"/msg_defs/virdas_msgs/msg/*.msg "$repo_dir"/msg_defs/virdas_msgs/srv/*.srv)
if ! stamp_ok msgs "$msgs_hash" || ! "$venv_python" -c 'import virdas_msgs.msg, virdas_msgs.srv' 2>/dev/null; then
  say "building the virdas_msgs interface package"
  rm -rf "$build_dir"
  mkdir -p "$build_dir"
  (
    cd "$build_dir"
    export AMENT_PREFIX_PATH="$venv_dir" LD_LIBRARY_PATH="$ld_path${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    export PATH="$venv_dir/bin:$PATH"
    cmake "$repo_dir/msg_defs/virdas_msgs" \
      -DCMAKE_PREFIX_PATH="$venv_dir" -DCMAKE_INSTALL_PREFIX="$venv_dir" \
      -DPython3_EXECUTABLE="$venv_python" -DBUILD_TESTING=OFF >"$build_dir/cmake.log" 2>&1 \
      || { echo "[setup] error: cmake configure of msg_defs failed; see $build_dir/cmake.log" >&2; tail -20 "$build_dir/cmake.log" >&2; exit 1; }
    make -j"$(nproc)" install >"$build_dir/make.log" 2>&1 \
      || { echo "[setup] error: build of msg_defs failed; see $build_dir/make.log" >&2; tail -20 "$build_dir/make.log" >&2; exit 1; }
  )
  "$venv_python" -c 'from virdas_msgs.msg import JointSpecArray' \
    || { echo "[setup] error: virdas_msgs built but does not import" >&2; exit 1; }
  write_stamp msgs "$msgs_hash"
fi

# 5. The project itself, editable, without touching the pinned dependencies.
project_hash=$(hash_of "$repo_dir/setup.py" "$repo_dir/package.xml")
if ! stamp_ok project "$project_hash" || ! "$venv_python" -c 'import virdas_ros' 2>/dev/null; then
  say "installing virdas_ros (editable)"
  "$venv_python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e "$repo_dir"
  write_stamp project "$project_hash"
fi

# 6. The physics' joint-projection kernel, compiled once (numba keeps the machine code beside
#    virdas_ros/physics/projection_kernel.py, or in its user cache): without this the first
#    physics node to step a joint stalls about 15 s compiling it. Loading it again takes 1 s.
say "compiling the joint-projection, state, state-call and follower kernels (first time: about 40 s)"
"$venv_python" -m virdas_ros.physics.projection_kernel \
  || { echo "[setup] error: the numba projection kernel (virdas_ros/physics/projection_kernel.py) did not compile" >&2; exit 1; }
"$venv_python" -m virdas_ros.physics.state_kernel \
  || { echo "[setup] error: the numba state kernel (virdas_ros/physics/state_kernel.py) did not compile" >&2; exit 1; }
"$venv_python" -m virdas_ros.physics.bullet_direct && "$venv_python" -m virdas_ros.physics.step_kernel \
  || { echo "[setup] error: the numba state calls (virdas_ros/physics/bullet_direct.py) did not compile" >&2; exit 1; }
"$venv_python" -c 'from virdas_ros.core.stiffness import follower_kernel; follower_kernel.warm_up()' \
  || { echo "[setup] error: the numba follower kernel (virdas_ros/core/stiffness/follower_kernel.py) did not compile" >&2; exit 1; }
"$venv_python" -c 'import virdas_ros.ros.gil_free_exit' \
  || { echo "[setup] error: the nodes' native exit timer (virdas_ros/ros/gil_free_exit.py) did not compile" >&2; exit 1; }

# 7. Headless Chromium for the web view's browser tests (test/view): Debian's package, installed
#    only where it is missing and this runs as root; elsewhere those tests skip and say why.
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if [[ "$(id -u)" == "0" ]] && command -v apt-get >/dev/null 2>&1; then
    say "installing Debian's chromium for the browser tests (about a minute)"
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } >"$venv_dir/chromium-install.log" 2>&1; then
      say "warning: chromium did not install (see $venv_dir/chromium-install.log); the browser tests will skip"
    fi
  else
    say "no chromium and not root: the browser tests (test/view) will skip; apt-get install chromium to run them"
  fi
fi

say "ready in $(( $(date +%s) - started_s )) s: $venv_dir ($(du -sh "$venv_dir" | cut -f1))"
