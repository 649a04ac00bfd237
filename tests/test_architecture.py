"""The import direction of DESIGN.md, checked on the source: simulator ← monitor.dsp ← models ← monitor.

Every import statement counts, including those inside functions: a lazy import against the direction is
still a dependency against it. The test also fails on any import cycle between our modules.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("simulator", "monitor", "models")


def layer(module: str) -> int:
    """Rank in the import direction; a module may import only modules of its rank or below."""
    if module.split(".")[0] == "simulator":
        return 0
    if module == "monitor.dsp" or module.startswith("monitor.dsp."):
        return 1
    if module.split(".")[0] == "models":
        return 2
    if module == "monitor":  # the package's own __init__ is kept import-free
        return 1
    return 3


def our_modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [prefix] + [f"{prefix}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            # Resolve to the deepest module of ours that the name refers to.
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                out.add(name)
    return out


def graph() -> dict[str, set[str]]:
    mods = our_modules()
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def test_packages_found():
    g = graph()
    assert {"simulator", "monitor", "models", "monitor.dsp", "monitor.cli"} <= set(g)


def test_no_import_against_the_direction():
    bad = [
        f"{m} (layer {layer(m)}) imports {d} (layer {layer(d)})"
        for m, deps in graph().items()
        for d in deps
        if layer(d) > layer(m)
    ]
    assert not bad, "imports against DESIGN.md's direction:\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    g = graph()
    # A package's __init__ importing its own submodules is not a cycle of design; drop parent->child edges.
    edges = {m: {d for d in deps if not d.startswith(m + ".")} for m, deps in g.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_checker_detects_a_violation(tmp_path):
    """The checker itself must be able to fail: a simulator module importing monitor is flagged."""
    assert layer("monitor.gateway.daemon") > layer("models") > layer("monitor.dsp.envelope") > layer("simulator.rig")
    src = tmp_path / "x.py"
    src.write_text("from monitor.gateway.daemon import run\nimport models.rsm\n")
    found = imports_of("simulator.x", src, {"monitor.gateway.daemon", "models.rsm", "simulator.x"})
    assert found == {"monitor.gateway.daemon", "models.rsm"}


def third_party_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out - set(PACKAGES)


def test_simulator_uses_only_numerical_libraries():
    """DESIGN.md: the simulator is numpy/scipy/numba (pydantic for its validated parameter types)."""
    import sys

    allowed = {"numpy", "scipy", "numba", "pydantic"} | set(sys.stdlib_module_names)
    bad = {f"{p.relative_to(ROOT)}: {sorted(third_party_imports(p) - allowed)}"
           for p in (ROOT / "simulator").rglob("*.py") if third_party_imports(p) - allowed}
    assert not bad, "\n".join(sorted(bad))
