"""The architecture, checked on the source.

1. The import direction of DESIGN.md: simulator ← monitor.dsp ← models ← the rest of monitor, and no cycle.
2. The rooms of monitor/ (README "Architecture"; each room's ``__init__`` says what lives there and what it may
   import): every module belongs to a room, and a room imports only the rooms `MAY_IMPORT` lets it.
3. Every import of ours names a module that exists and a name that module defines (a module moved to another
   room leaves no import behind).

Every import statement counts, including those inside functions: a lazy import against the direction is
still a dependency against it.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("simulator", "monitor", "models")


# --- 1. The import direction of DESIGN.md ---------------------------------------------------------------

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
    assert (layer("monitor.gateway.daemon") > layer("models") > layer("monitor.dsp.envelope")
            > layer("simulator.rig"))
    src = tmp_path / "x.py"
    src.write_text("from monitor.gateway.daemon import run\nimport models.rsm\n")
    found = imports_of("simulator.x", src, {"monitor.gateway.daemon", "models.rsm", "simulator.x"})
    assert found == {"monitor.gateway.daemon", "models.rsm"}


# --- 2. The rooms of monitor/ -------------------------------------------------------------------------------

#: The room of a module, by the longest of these prefixes that names it or a package above it. The package
#: `monitor` itself (its ``__init__``: no imports of ours, importable by every room) is a room of its own,
#: and a module at monitor/'s top level other than keys and wire is in none.
ROOMS = {
    "simulator": "simulator",
    "models": "models",
    "monitor.keys": "vocabulary",  # zenoh key expressions      } shared by io, transports, condition and
    "monitor.wire": "vocabulary",  # the raw-block wire format  } the gateway, at the top of the package
    "monitor.dsp": "dsp",
    "monitor.condition": "condition",
    "monitor.analysis": "analysis",
    "monitor.io": "io",
    "monitor.transports": "transports",
    "monitor.gateway": "gateway",
    "monitor.report": "report",
    "monitor.cli": "cli",
    "monitor.benchmarks": "benchmarks",
    "monitor.samples": "samples",
}

_EVERY_ROOM = frozenset(ROOMS.values()) | {"monitor"}

#: Which rooms a room may import, besides itself, `simulator` and the package `monitor`. The same rules are
#: written in each room's ``__init__`` docstring; a change here is a change of architecture: change both.
MAY_IMPORT = {
    "simulator": set(),
    "monitor": set(),
    "dsp": set(),
    "models": {"dsp"},
    "vocabulary": {"dsp"},
    "condition": {"dsp", "vocabulary"},
    "analysis": {"dsp", "models", "condition"},
    "io": {"dsp", "vocabulary"},
    "transports": {"vocabulary", "io"},
    "gateway": {"dsp", "vocabulary", "condition", "analysis", "io", "transports"},
    "report": {"dsp", "vocabulary", "condition", "analysis", "io"},
    "samples": set(),
    "cli": _EVERY_ROOM,
    "benchmarks": _EVERY_ROOM,
}
ALWAYS = {"simulator", "monitor"}


def room(module: str) -> str | None:
    """The room of ``module``: that of the longest prefix in `ROOMS` naming it or a package above it."""
    if module == "monitor":
        return "monitor"
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in ROOMS:
            return ROOMS[".".join(parts[:n])]
    return None


def crossings(g: dict[str, set[str]]) -> list[str]:
    """Each import of ``g`` from one room into another that `MAY_IMPORT` does not allow."""
    return sorted(
        f"{m} ({room(m)}) imports {d} ({room(d)})"
        for m, deps in g.items()
        for d in deps
        if room(d) != room(m) and room(d) not in ALWAYS and room(d) not in MAY_IMPORT.get(room(m), set())
    )


def test_every_module_belongs_to_a_room():
    """A module outside every room (a new file at monitor/'s top level, say) fails until a room takes it."""
    homeless = sorted(m for m in our_modules() if room(m) is None)
    assert not homeless, "modules in no room of ROOMS (README 'Architecture'):\n" + "\n".join(homeless)
    assert set(MAY_IMPORT) == _EVERY_ROOM


def test_monitor_top_level_holds_only_the_vocabulary():
    """Issue 17: at most 4 modules at monitor/'s top level; today keys and wire, beside __init__."""
    top = sorted(p.name for p in (ROOT / "monitor").glob("*.py"))
    assert top == ["__init__.py", "keys.py", "wire.py"], f"monitor/ holds {top}: a new module belongs in a room"


def test_every_subpackage_says_what_it_holds_and_may_import():
    """Each package of monitor/ has an ``__init__`` whose docstring names its modules' role and its imports."""
    bad = []
    for init in sorted((ROOT / "monitor").rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        if "import" not in doc.lower() or len(doc.split()) < 20:
            bad.append(str(init.relative_to(ROOT)))
    assert not bad, ("packages whose __init__ docstring does not say what lives there and what it imports:\n"
                     + "\n".join(bad))


def test_rooms_import_only_what_they_may():
    bad = crossings(graph())
    assert not bad, "imports across a forbidden boundary (MAY_IMPORT; each room's __init__):\n" + "\n".join(bad)


def test_room_checker_detects_a_crossing(tmp_path):
    """The room check itself must be able to fail: the analysis importing the gateway, a reader importing
    the daemon, a transport importing the analysis, anything importing the cli are flagged; allowed imports are
    not."""
    known = {"monitor.gateway.daemon", "monitor.gateway.config", "monitor.analysis.diagnosis", "monitor.cli",
             "monitor.io.readers", "monitor.io.recording", "monitor.transports.base", "monitor.keys", "monitor"}
    src = tmp_path / "x.py"
    src.write_text("def f():\n    from monitor.gateway.daemon import Daemon\n    from monitor import keys\n")
    g = {
        "monitor.analysis.x": imports_of("monitor.analysis.x", src, known),
        "monitor.io.readers": {"monitor.gateway.daemon", "monitor.io.recording", "monitor.keys"},
        "monitor.transports.base": {"monitor.analysis.diagnosis", "monitor.io.recording"},
        "monitor.gateway.config": {"monitor.cli", "monitor.transports.base"},
    }
    assert crossings(g) == [
        "monitor.analysis.x (analysis) imports monitor.gateway.daemon (gateway)",
        "monitor.analysis.x (analysis) imports monitor.keys (vocabulary)",
        "monitor.gateway.config (gateway) imports monitor.cli (cli)",
        "monitor.io.readers (io) imports monitor.gateway.daemon (gateway)",
        "monitor.transports.base (transports) imports monitor.analysis.diagnosis (analysis)",
    ]


def test_rooms_export_their_names():
    """A room's ``__init__`` exports its modules' names (scikit-learn's way), each from the module it names,
    and imports none of them until asked (``import monitor.io.readers`` does not import the recorder)."""
    import importlib

    for pkg in ("monitor.analysis", "monitor.condition", "monitor.io", "monitor.gateway", "monitor.report"):
        mod = importlib.import_module(pkg)
        assert mod.__all__ == [n for names in mod.EXPORTS.values() for n in names]
        assert len(set(mod.__all__)) == len(mod.__all__), pkg
        for module, names in mod.EXPORTS.items():
            defining = importlib.import_module(f"{pkg}.{module}")
            for name in names:
                assert getattr(mod, name) is getattr(defining, name), f"{pkg}.{name}"
        assert set(mod.__all__) <= set(dir(mod))
        try:
            mod.no_such_name  # noqa: B018
        except AttributeError:
            pass
        else:
            raise AssertionError(f"{pkg} answers a name it does not export")


# --- 3. Every import of ours resolves -----------------------------------------------------------------------

def top_level_names(path: Path) -> tuple[set[str], bool]:
    """Names bound at the top level of a module (under ``if``/``try`` too), and whether it has a module-level
    ``__getattr__`` that may answer any other name (a package with `EXPORTS` answers only those)."""
    body = ast.parse(path.read_text(), filename=str(path)).body
    names: set[str] = set()
    exports: set[str] | None = None
    pending = list(body)
    while pending:
        node = pending.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(x.id for t in targets for x in ast.walk(t) if isinstance(x, ast.Name))
            if any(isinstance(t, ast.Name) and t.id == "EXPORTS" for t in targets):
                exports = {n for ns in ast.literal_eval(node.value).values() for n in ns}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            pending += node.body + getattr(node, "orelse", []) + getattr(node, "finalbody", [])
            pending += [n for h in getattr(node, "handlers", []) for n in h.body]
    if exports is not None:
        return names | exports, False
    return names, "__getattr__" in names


def unresolved_imports(path: Path, mods: dict[str, Path], cache: dict) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [f"import {a.name}: no such module" for a in node.names
                    if a.name.split(".")[0] in PACKAGES and a.name not in mods]
        elif isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] in PACKAGES:
            if node.module not in mods:
                out.append(f"from {node.module} import ...: no such module")
                continue
            if node.module not in cache:
                cache[node.module] = top_level_names(mods[node.module])
            names, anything = cache[node.module]
            out += [f"from {node.module} import {a.name}: not defined there" for a in node.names
                    if not (anything or a.name == "*" or a.name in names or f"{node.module}.{a.name}" in mods)]
    return out


def test_every_import_of_ours_resolves():
    """Statically, so that an import inside a function that no test reaches is checked too: in our packages,
    the tests, deploy/ and docs/ scripts."""
    mods = our_modules()
    files = list(mods.values()) + [p for d in ("tests", "deploy", "docs") for p in (ROOT / d).rglob("*.py")]
    cache: dict = {}
    bad = [f"{p.relative_to(ROOT)}: {msg}" for p in files for msg in unresolved_imports(p, mods, cache)]
    assert not bad, "imports naming no module or name of ours:\n" + "\n".join(sorted(bad))


def test_resolution_checker_detects_a_stale_import(tmp_path):
    src = tmp_path / "x.py"
    src.write_text("def f():\n    from monitor.diagnosis import Diagnosis\n    import monitor.daemon\n"
                   "    from monitor.analysis.diagnosis import Diagnosis, NoSuchThing\n"
                   "    from monitor.analysis import diagnosis, analyse_window, nothing_exported\n")
    assert unresolved_imports(src, our_modules(), {}) == [
        "from monitor.diagnosis import ...: no such module",
        "import monitor.daemon: no such module",
        "from monitor.analysis.diagnosis import NoSuchThing: not defined there",
        "from monitor.analysis import nothing_exported: not defined there",
    ]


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
