#!/usr/bin/env bash
# Create or refresh .venv/ with everything the project needs, from nothing.
# Facts of the target machine: `pip install torch==2.13.0` picks a CPU build lying on disk (a bare `torch`
# would pull a multi-GB CUDA build), and `import open3d` needs the Debian package libusb-1.0-0.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "[setup] installing libusb-1.0-0 (needed by open3d)"
  if [ "$(id -u)" = "0" ]; then
    (apt-get update -qq && apt-get install -y -qq libusb-1.0-0 libgomp1) >/dev/null
  else
    sudo apt-get update -qq && sudo apt-get install -y -qq libusb-1.0-0 libgomp1
  fi
fi

# ROS 1 from Debian for the robot node's test against a real roscore (tests/test_ros1_node.py skips without it).
bash scripts/setup_ros1.sh || echo "[setup] ROS 1 not installed: the roscore test in tests/test_ros1_node.py will skip"

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "$TORCH_SPEC"
.venv/bin/python -m pip install -q -e ".[dev]"
# Reference HOTA for the metric tests; --no-deps keeps its opencv-python from replacing opencv-python-headless.
.venv/bin/python -m pip install -q --no-deps "trackeval==1.3.0"
.venv/bin/python -c "import torch, open3d, onnxruntime, cv2, hydra, trackeval; print('[setup] ok: torch', torch.__version__, 'open3d', open3d.__version__)"
