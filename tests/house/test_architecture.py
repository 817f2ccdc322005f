"""The house's shape, checked from the imports (read as text by ``ast``, nothing is run).

* the core (``bbw_sim.trial`` and ``bbw_sim.models``) is pure: it imports none of the
  bus, the display, the log writers, the scheduler, the time bases or the CLI, nor python-can
  or pygame; the session's protocol, scoring and simulated subject are as pure;
* no import cycles anywhere in the package, counting imports inside functions too;
* arrows point down: cli -> bench -> study -> session runner, replay -> timebase -> trial ->
  models -> config; the edges (rig, rt, io, display, analysis) are imported by the layers above
  the core (and the plant, in rig), never by the core.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "bbw_sim"
ROOT = "bbw_sim"

#: What each part may import from the package (besides itself and the leaf modules below).
#: (bbw_sim.kernel marks model functions for numba; it imports nothing of the package.)
LEAVES = {"bbw_sim", "bbw_sim.errors", "bbw_sim.phases", "bbw_sim.kernel"}
CORE = {"config", "models", "trial"}
EDGES = {"rig", "rt", "io", "display", "analysis", "console"}
ALLOWED = {
    "config": {"config"},
    "models": {"config", "models"},
    "trial": {"config", "models", "trial"},
    "io": {"io"},
    "rt": {"rt"},
    "analysis": {"analysis", "io", "models"},
    "display": {"display", "config", "models", "rt"},
    "rig": {"rig", "config", "trial", "models", "rt", "io"},
    "console": set(),
    "kernel": set(),
    # the session's protocol, scoring and simulated subject: as pure as the core
    "session": {"session"} | CORE,
    # the two time bases of the core
    "timebase": {"timebase"} | CORE | EDGES,
    # the verbs' machinery, each above the time bases
    "session.runner": {"session", "timebase"} | CORE | EDGES,
    "replay": {"replay", "timebase"} | CORE | EDGES,
    "study": {"study", "session", "session.runner", "timebase"} | CORE | EDGES,
    "bench": {"bench", "study", "session", "session.runner", "timebase"} | CORE | EDGES,
    "cli": {"cli", "bench", "study", "session", "session.runner", "replay", "timebase"} | CORE | EDGES,
    "__main__": {"cli"},
}
#: Third-party packages the pure core must never import (the bus and the screen).
EDGE_LIBRARIES = {"can", "pygame", "cantools"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def _resolve(mod: str, path: Path, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(mod: str) -> set[str]:
    """Every module ``mod`` imports (package-internal names resolved to modules), anywhere in it."""
    path = MODULES[mod]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(mod, path, node)
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in MODULES else target)
    return out


def internal(names: set[str]) -> set[str]:
    return {n for n in names if n == ROOT or n.startswith(ROOT + ".")}


#: Sub-packages that are a layer of their own, above the rest of their package.
SUBPARTS = ("session.runner",)


def part_of(mod: str) -> str:
    parts = mod.split(".")
    for sub in SUBPARTS:
        if ".".join(parts[1:]).startswith(sub):
            return sub
    return parts[1] if len(parts) > 1 else ""


GRAPH = {m: internal(imports_of(m)) - {m} for m in MODULES}


def test_the_package_is_read_whole():
    assert {
        "bbw_sim.trial.core",
        "bbw_sim.timebase.live.loop",
        "bbw_sim.rig.protocol.layout",
        "bbw_sim.cli",
        "bbw_sim.session.runner",
        "bbw_sim.study.runner",
    } <= set(MODULES)


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if part_of(m) in ("trial", "models", "session")))
def test_the_core_is_pure(mod):
    imported = imports_of(mod)
    edges = {n for n in internal(imported) if n not in LEAVES and part_of(n) not in CORE | {"session"}}
    libs = {n.split(".")[0] for n in imported} & EDGE_LIBRARIES
    assert not edges and not libs, f"{mod} imports {sorted(edges | libs)}: the core must stay pure"


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if m not in LEAVES))
def test_arrows_point_down(mod):
    part = part_of(mod)
    allowed = ALLOWED[part] | {part}
    bad = sorted(n for n in GRAPH[mod] if n not in LEAVES and part_of(n) not in allowed)
    assert not bad, f"{mod} ({part}) imports {bad}; {part} may import only {sorted(allowed)}"


def test_no_import_cycles():
    """Tarjan's strongly connected components over the package's import graph: all of size one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH.get(v, ()):
            if w not in GRAPH:
                continue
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

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


CLI_VERBS = sorted(p for p in (PACKAGE / "cli").glob("*.py") if not p.name.startswith("_"))


def test_the_cli_verbs_are_read():
    assert {p.stem for p in CLI_VERBS} >= {"trial", "session", "study", "replay", "init"}


@pytest.mark.parametrize("path", CLI_VERBS, ids=[p.stem for p in CLI_VERBS])
def test_each_cli_verb_calls_one_module(path):
    """A verb's ``run`` (bbw_sim/cli/<verb>.py) imports its work from exactly one module besides config, trial
    and console (the modules of the cli package itself are not work)."""
    mod = module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    (fn,) = (n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "run")
    targets = {_resolve(mod, path, n) for n in ast.walk(fn) if isinstance(n, ast.ImportFrom)}
    work = {
        t
        for t in targets
        if t not in ("bbw_sim", "bbw_sim.trial", "bbw_sim.console", "bbw_sim.config") and part_of(t) != "cli"
    }
    assert len(work) <= 1, f"{mod}.run calls into {sorted(work)}"


def test_the_log_row_is_the_csv_header():
    from bbw_sim.trial import COLUMNS, UNITS, LogRow

    assert COLUMNS == LogRow._fields and tuple(UNITS) == COLUMNS


FILE_CALLS = {"open", "read_text", "read_bytes", "write_text", "write_bytes", "safe_load", "load_config"}


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if part_of(m) in ("trial", "models")))
def test_the_core_reads_no_file(mod):
    """The core receives a loaded SimConfig: config files are read in bbw_sim.config, never in the core."""
    calls = set()
    for node in ast.walk(ast.parse(MODULES[mod].read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            if name in FILE_CALLS:
                calls.add(name)
    assert not calls, f"{mod} calls {sorted(calls)}: the core must not read or write files"
