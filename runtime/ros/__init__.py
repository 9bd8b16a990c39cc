"""ROS bindings of the runtime: the ROS 1 node (:mod:`runtime.ros.ros1_node`) and the rospy-free message
conversions (:mod:`runtime.ros.convert`).

Nothing here imports rospy at import time: the runtime must import on machines without ROS
(``tests/test_runtime_isolation.py``). :func:`import_ros1` loads rospy and the message packages on demand. Debian
installs them (``scripts/setup_ros1.sh``) for the system interpreter in ``/usr/lib/python3/dist-packages``; when
rospy is not importable as it is (a ROS-sourced shell puts it on ``PYTHONPATH``), that folder (or the folders in
``$ROS1_PYTHONPATH``, ``:``-separated) is **appended** to ``sys.path``, after the virtual environment's own
folders, so the venv's numpy and friends keep precedence. Only the node's process does this.
"""
from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import SimpleNamespace

__all__ = ["DEFAULT_ROS1_PATHS", "Ros1Unavailable", "ros1_paths", "ros1_available", "import_ros1"]

#: Where Debian's ``python3-rospy`` & co. put their modules (pure Python; ``tf2_py`` is a CPython 3.11 extension).
DEFAULT_ROS1_PATHS = ("/usr/lib/python3/dist-packages",)
#: The modules the node needs, by the name :func:`import_ros1` gives them.
_MODULES = {"rospy": "rospy", "tf2_ros": "tf2_ros", "sensor_msgs": "sensor_msgs.msg",
            "geometry_msgs": "geometry_msgs.msg", "visualization_msgs": "visualization_msgs.msg",
            "std_msgs": "std_msgs.msg"}
_INSTALL_HINT = "install ROS 1 with scripts/setup_ros1.sh (Debian bookworm: apt-get install python3-rospy ...)"


class Ros1Unavailable(ImportError):
    """rospy or one of the message packages cannot be imported; the message says what to install."""


def ros1_paths() -> list[str]:
    """The folders searched for rospy when it is not importable as it is (``$ROS1_PYTHONPATH`` or Debian's)."""
    env = os.environ.get("ROS1_PYTHONPATH", "")
    return [p for p in env.split(os.pathsep) if p] or list(DEFAULT_ROS1_PATHS)


def ros1_available() -> bool:
    """Whether :func:`import_ros1` can find rospy, tf2_ros and the message packages (imports nothing and leaves
    ``sys.path`` alone)."""
    folders = [Path(p) for p in sys.path if p] + [Path(p) for p in ros1_paths()]
    needed = ("rospy", "tf2_ros", "sensor_msgs", "geometry_msgs", "visualization_msgs", "std_msgs")
    return all(any((f / name / "__init__.py").is_file() for f in folders) for name in needed)


def import_ros1() -> SimpleNamespace:
    """Import rospy, tf2_ros and the ``*.msg`` modules of sensor_msgs, geometry_msgs, visualization_msgs and
    std_msgs; returns them as attributes of one namespace (``ros.rospy``, ``ros.sensor_msgs.PointCloud2`` ...).

    Raises:
        Ros1Unavailable: one of them is missing, naming it and how to install it.
    """
    try:
        importlib.import_module("rospy")
    except ImportError:
        for p in ros1_paths():
            if p not in sys.path:
                sys.path.append(p)  # after the venv's folders: its packages keep precedence
    mods = {}
    for key, name in _MODULES.items():
        try:
            mods[key] = importlib.import_module(name)
        except ImportError as exc:
            raise Ros1Unavailable(f"cannot import {name} ({exc}); searched sys.path and {ros1_paths()}: "
                                  f"{_INSTALL_HINT}") from exc
    return SimpleNamespace(**mods)
