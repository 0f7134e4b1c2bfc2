"""The package's floors: every module imports only from its own floor or the floors below it,
no two modules import each other (directly or round a circle), and no module passes 500 lines.

Imports are read with `ast` from the source, so lazy imports inside functions and imports under
`TYPE_CHECKING` count like any other. The order is the README's layout table.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "frtools"

FLOORS: list[tuple[str, tuple[str, ...]]] = [
    ("core", ("frtools", "frtools.constants", "frtools.errors", "frtools.seeding",
              "frtools.features", "frtools.console", "frtools.executor", "frtools.paths",
              "frtools.config", "frtools.core")),
    ("logs", ("frtools.logs",)),
    ("models", ("frtools.models",)),
    ("planner", ("frtools.planner",)),
    ("sim", ("frtools.sim",)),
    ("robot", ("frtools.robot",)),
    ("dataset", ("frtools.dataset",)),
    ("train", ("frtools.train",)),
    ("evaluate", ("frtools.evaluate",)),
    ("cli", ("frtools.cli", "frtools.__main__")),
]
"""Floors from the bottom up, each with the module prefixes it holds (longest prefix wins)."""
PEERS = {frozenset({"sim", "robot"})}
"""Floors that share a level: neither may import the other."""
MAX_LINES = 500


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def floor_of(module: str) -> int:
    best, level = -1, -1
    for i, (_name, prefixes) in enumerate(FLOORS):
        for prefix in prefixes:
            # The bare package name holds only the package itself, so that a new top-level
            # module must be given its floor here (and in the README) to pass.
            inside = module.startswith(prefix + ".") and prefix != "frtools"
            if (module == prefix or inside) and len(prefix) > best:
                best, level = len(prefix), i
    assert level >= 0, f"{module}: on no floor of FLOORS (add it to the README's table too)"
    return level


def imports(path: Path, module: str, known: dict[str, Path]) -> set[str]:
    """The frtools modules that `module` imports (a `from pkg import name` of a submodule
    counts as importing the submodule)."""
    found: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "frtools"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "frtools":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in known else target)
    return {m for m in found if m != module}


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: {i for i in imports(p, m, known) if i in known} for m, p in known.items()}


def test_every_module_imports_only_its_floor_or_below() -> None:
    wrong = []
    for module, targets in graph().items():
        here = floor_of(module)
        for target in targets:
            there = floor_of(target)
            peers = frozenset({FLOORS[here][0], FLOORS[there][0]}) in PEERS
            if there > here or (peers and there != here):
                wrong.append(f"{module} ({FLOORS[here][0]}) imports {target} "
                             f"({FLOORS[there][0]})")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_module_import_cycle() -> None:
    g = graph()
    # Package __init__ files re-export their modules: an edge from a package to its own
    # submodule is that re-export, not a dependency of the package's code on itself.
    edges = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in g.items()}
    state: dict[str, int] = defaultdict(int)   # 0 new, 1 on the stack, 2 done
    stack: list[str] = []
    cycles: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(edges.get(m, ())):
            if state[t] == 1:
                cycles.append(" -> ".join([*stack[stack.index(t):], t]))
            elif state[t] == 0:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if state[m] == 0:
            visit(m)
    assert not cycles, "\n".join(cycles)


def test_no_module_over_500_lines() -> None:
    long = {m: n for m, p in modules().items()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_the_checker_sees_lazy_relative_and_type_checking_imports(tmp_path: Path) -> None:
    source = ("from __future__ import annotations\nfrom typing import TYPE_CHECKING\n"
              "from . import geometry\nif TYPE_CHECKING:\n    from frtools.train.loop import x\n"
              "def f():\n    import frtools.evaluate.report\n")
    path = PACKAGE / "sim" / "probe.py"
    known = {**modules(), "frtools.sim.probe": path}
    (tmp_path / "probe.py").write_text(source)
    found = imports(tmp_path / "probe.py", "frtools.sim.probe", known)
    assert {"frtools.train.loop", "frtools.evaluate.report"} <= found
    assert any(m.startswith("frtools.sim") for m in found)
    assert floor_of("frtools.train.loop") > floor_of("frtools.sim.probe")


def test_no_project_file_points_at_the_steering_contract() -> None:
    """A fresh clone has no shared design notes: the formats are documented in docs/format.md,
    and nothing may point elsewhere for them."""
    root = PACKAGE.parent
    name = "DESIGN" + ".md"
    hits = [str(p.relative_to(root)) for folder in ("frtools", "docs", "pipelines", "schemas",
                                                    "benchmarks", "tests", "datasets")
            for p in (root / folder).rglob("*") if p.is_file() and p.suffix in
            {".py", ".md", ".toml", ".msg", ".sh", ".txt"} and name in p.read_text()]
    hits += [n for n in ("README.md", "Makefile", "pyproject.toml") if name in
             (root / n).read_text()]
    assert not hits, hits
    assert "docs/format.md" in (root / "README.md").read_text()
