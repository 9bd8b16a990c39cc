"""The robot's runtime must import without torch and open3d, and must not import datasets/ or models/."""
from __future__ import annotations

from _isolation import block_prelude

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Runs in a fresh interpreter: a meta-path hook makes `import torch` / `import open3d` raise, then every module
# under runtime/ is imported.
_CHILD = block_prelude() + r"""
import importlib, pkgutil
import runtime
names = ["runtime"] + [m.name for m in pkgutil.walk_packages(runtime.__path__, "runtime.")]
for name in names:
    importlib.import_module(name)
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "open3d", "datasets", "models"))
assert not leaked, leaked
print("IMPORTED", len(names))
"""


def test_runtime_imports_without_torch_and_open3d() -> None:
    proc = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    n = int(proc.stdout.split("IMPORTED")[1])
    assert n == len(list((ROOT / "runtime").rglob("*.py")))  # every module (a package counts by its __init__)


def test_the_block_really_blocks() -> None:
    """Guard against a hook that silently does nothing: importing torch under it must fail."""
    child = _CHILD.split("import runtime")[0] + "import torch\n"
    proc = subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "blocked in this test" in proc.stderr


def test_runtime_sources_never_import_training_packages() -> None:
    """Static check too: no import of torch, open3d, datasets or models anywhere in runtime/, not even inside a
    function."""
    offenders = []
    for path in (ROOT / "runtime").rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            forbidden = {"torch", "open3d", "models", "datasets"}
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            else:
                continue
            offenders += [f"{path.relative_to(ROOT)}:{node.lineno} {m}" for m in mods if m.split(".")[0] in forbidden]
    assert not offenders, offenders
