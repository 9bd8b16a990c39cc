"""The import graph, parsed from the source (every ``import`` statement, ``TYPE_CHECKING`` and function-level ones
included): no loop between modules, and no upward import from the lower floors — ``runtime/`` imports no other
package of the project, ``datasets/`` only ``runtime``. (``models/`` still reads its parameters from
``configs.schema`` dataclasses: not a floor this test holds yet.)"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("runtime", "datasets", "models", "configs", "training", "evaluation", "deploy")
#: What each floor may import from the project (besides itself).
ALLOWED = {"runtime": set(), "datasets": {"runtime"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, name: str) -> set[str]:
    """Project modules imported by ``path`` (``from a.b import c`` -> ``a.b.c`` when that is a module, else
    ``a.b``; relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return {m for m in out if m.split(".")[0] in PACKAGES}


def graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    g = {}
    for name, path in files.items():
        deps = {m for m in _imports(path, name) if m in files and m != name}
        g[name] = deps
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_no_import_loops() -> None:
    cycles = _cycles(graph())
    assert not cycles, f"import loops: {cycles}"


def test_no_upward_imports_from_the_lower_floors() -> None:
    bad = []
    for mod, deps in graph().items():
        floor = mod.split(".")[0]
        if floor not in ALLOWED:
            continue
        for d in deps:
            top = d.split(".")[0]
            if top != floor and top not in ALLOWED[floor]:
                bad.append(f"{mod} -> {d}")
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))


def test_the_graph_is_parsed() -> None:
    g = graph()
    assert "runtime.tracker.tracks" in g["runtime.tracker"] or "runtime.tracker.tracks" in set().union(*g.values())
    assert "runtime.boxes" in g["datasets.augment"]
    assert "datasets.augment_config" in g["datasets.gt_database"]
