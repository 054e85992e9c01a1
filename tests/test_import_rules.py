"""The dependency rule of the design card, checked by parsing every import (function-level
imports included): the allowed edges between the top-level packages, no module import cycle, and
no I/O in the pure packages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"schemas", "planners", "simulator", "services"}
ALLOWED_OURS = {
    "schemas": {"schemas"},
    "simulator": {"schemas", "simulator"},
    "planners": {"schemas", "simulator", "planners"},
    "services": OURS,
}
"""Which of our packages each may import: a strict order schemas < simulator < planners <
services (the vehicle models and their onboard control below the mission planning that flies
them; everything with I/O on top). No package imports one above it."""
# Modules that would let pure code touch the bus, files, MAVSDK, MCAP, the clock or the terminal.
IMPURE = {
    "zenoh",
    "mavsdk",
    "mcap",
    "mcap_ros2",
    "time",
    "datetime",
    "socket",
    "asyncio",
    "subprocess",
    "pathlib",
    "tqdm",
    "shutil",
    "tempfile",
    "threading",
    "multiprocessing",
    "matplotlib",
    "pymavlink",
    "signal",
    "sys",
    "os",
    "io",
    "logging",
}


def imports_of(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name.split(".")[0], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module.split(".")[0], node.lineno))
    return found


def package_files(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("pkg", sorted(OURS))
def test_layer_imports_only_what_the_rule_allows(pkg: str) -> None:
    files = package_files(pkg)
    assert files, f"{pkg}/ has no modules"
    bad = []
    for f in files:
        for mod, line in imports_of(f):
            if mod in OURS and mod not in ALLOWED_OURS[pkg]:
                bad.append(f"{f.relative_to(ROOT)}:{line} imports {mod}")
            if pkg in {"schemas", "planners", "simulator"} and mod in IMPURE:
                bad.append(f"{f.relative_to(ROOT)}:{line} imports {mod} (I/O, clock or terminal)")
            if pkg == "schemas" and mod in {"numpy", "casadi", "scipy", "pymap3d"}:
                bad.append(f"{f.relative_to(ROOT)}:{line}: schemas must stay a plain contract")
    assert not bad, "\n".join(bad)


def test_pure_layers_do_not_open_files_or_print() -> None:
    bad = []
    for pkg in ("schemas", "planners", "simulator"):
        for f in package_files(pkg):
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                if (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Name)
                    and node.func.id in {"open", "print", "input"}
                ):
                    bad.append(f"{f.relative_to(ROOT)}:{node.lineno} calls {node.func.id}()")
    assert not bad, "\n".join(bad)


def module_graph() -> dict[str, set[str]]:
    """Our modules and the modules of ours each imports (``from a.b import c`` names the module
    a.b.c where one exists, else a.b; importing a.b.c runs a and a.b first, so both count, but
    not a module's own enclosing packages)."""
    mods: dict[str, Path] = {}
    for pkg in sorted(OURS):
        for f in package_files(pkg):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = f
    graph: dict[str, set[str]] = {}
    for name, f in mods.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    targets.add(sub if sub in mods else node.module)
        deps: set[str] = set()
        for t in targets:
            parts = t.split(".")
            for i in range(1, len(parts) + 1):
                p = ".".join(parts[:i])
                if p in mods and p != name and not name.startswith(p + "."):
                    deps.add(p)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_itself_through_a_cycle() -> None:
    found = cycles(module_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    bad = tmp_path / "x.py"
    bad.write_text("import zenoh\nfrom services.bus import keys\n")
    mods = {m for m, _ in imports_of(bad)}
    assert mods == {"zenoh", "services"}
