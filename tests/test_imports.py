"""The import graph: dependencies run one way (docs/DESIGN: core -> data -> models/losses ->
train -> eval -> export / sim; the runtime imports only core), with no cycles between
modules."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "distill"


def _module_of(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_of(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(name: str) -> str | None:
    """The project module an import names (a package's __init__ for a package), or None."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str) -> dict[str, int]:
    """Project modules imported anywhere in ``module`` (lazy imports too) -> first line."""
    tree = ast.parse(MODULES[module].read_text())
    out: dict[str, int] = {}
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        for n in names:
            if n.split(".")[0] == "distill":
                target = _resolve(n)
                if target and target != module:
                    out.setdefault(target, node.lineno)
    return out


# optional imports the design allows: the runtime's torch backend rebuilds a student
RUNTIME_OPTIONAL = {("distill.runtime.backend", "distill.models.checkpoint")}


def test_runtime_modules_import_only_core():
    bad = []
    for m in MODULES:
        if not m.startswith("distill.runtime"):
            continue
        for target, line in imports_of(m).items():
            ok = target == "distill" or target.startswith(("distill.core", "distill.runtime"))
            if not ok and (m, target) not in RUNTIME_OPTIONAL:
                bad.append(f"{MODULES[m].relative_to(ROOT.parent)}:{line} imports {target}")
    assert not bad, "\n".join(bad)


# the data flow (DESIGN): a package imports only packages of a lower rank (or itself). The
# runtime stands beside the pipeline on core alone; the config helpers know its settings.
RANK = {"distill": 0, "core": 0, "log": 1, "runtime": 2, "config": 3, "data": 4,
        "models": 4, "losses": 4, "teachers": 5, "train": 6, "eval": 7, "export": 8,
        "sim": 8, "cli": 9, "__main__": 10}


def _package(module: str) -> str:
    return module.split(".")[1] if "." in module else "distill"


def test_packages_import_only_earlier_stages():
    """Nothing imports "upwards": train does not import eval, eval not export (the
    ablation, which trains and evaluates phases, lives in eval)."""
    assert set(RANK) >= {_package(m) for m in MODULES}
    bad = []
    for m in MODULES:
        a = _package(m)
        for target, line in imports_of(m).items():
            b = _package(target)
            if b != a and RANK[b] >= RANK[a] and (m, target) not in RUNTIME_OPTIONAL:
                bad.append(f"{MODULES[m].relative_to(ROOT.parent)}:{line} imports {target}")
    assert not bad, "\n".join(bad)


def test_core_imports_no_other_package():
    for m in MODULES:
        if m.startswith("distill.core"):
            assert all(t == "distill" or t.startswith("distill.core")
                       for t in imports_of(m)), m


def test_no_import_cycles_between_modules():
    graph = {m: set(imports_of(m)) - {"distill"} for m in MODULES}
    # a package's __init__ re-exporting its own modules is not a cycle of the data flow
    for m, deps in graph.items():
        graph[m] = {d for d in deps if not (m.startswith(d + ".") or d.startswith(m + "."))}
    sys.setrecursionlimit(10000)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:   # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_checker_sees_imports_inside_functions():
    """A lazy import is still a dependency: the torch backend's import of the checkpoint
    loader sits inside a method, and the checker finds it."""
    assert "distill.models.checkpoint" in imports_of("distill.runtime.backend")
    assert "distill.runtime.ros_messages" in imports_of("distill.runtime.ros_node")
