#!/usr/bin/env bash
# Install ROS 1 (Debian bookworm's own packages: rospy, roscore, tf2_ros, the message packages) for the ROS 1 node
# (runtime/ros/ros1_node.py) and its test (tests/test_ros1_node.py). Idempotent: nothing is installed when all
# packages are already there. Without root or apt-get it does nothing (one line, exit 0): the node's test then skips.
# The packages are for the system python3 (/usr/lib/python3/dist-packages); runtime.ros.import_ros1() appends that
# folder to .venv's sys.path in the node's process only.
set -euo pipefail

PKGS=(python3-rospy python3-rosgraph python3-rosmaster python3-roslaunch python3-tf2-ros
      python3-sensor-msgs python3-geometry-msgs python3-visualization-msgs python3-std-msgs)

if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1 || ! command -v dpkg-query >/dev/null 2>&1; then
  echo "[setup_ros1] skipped: needs root and apt-get (ROS 1 node tests will skip)"
  exit 0
fi

missing=()
for p in "${PKGS[@]}"; do
  if [ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null)" != "install ok installed" ]; then
    missing+=("$p")
  fi
done
if [ "${#missing[@]}" -eq 0 ] && command -v roscore >/dev/null 2>&1; then
  echo "[setup_ros1] ok: ROS 1 packages already installed"
  exit 0
fi

echo "[setup_ros1] installing ${missing[*]:-roscore}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null
apt-get install -y -qq --no-install-recommends "${PKGS[@]}" >/dev/null
if ! command -v roscore >/dev/null 2>&1; then
  echo "[setup_ros1] failed: no roscore after the install" >&2
  exit 1
fi
echo "[setup_ros1] ok: $(command -v roscore)"
