"""The package's import graph (an AST scan of fallsweep/): data flows one way.

Every import of a fallsweep module counts, at module level or inside a function, so a
function-level import cannot hide a cycle.  Each module has a layer (LAYERS, from the pure
core at the bottom to the command line at the top, the README's Layout); a module may import
its own layer or lower ones, never a higher one, and the graph has no cycle."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "fallsweep"

#: layer of each module or package prefix (the longest matching prefix decides), bottom up:
#: core (laws, body, codes) -> inputs (config, space) -> engine -> shells -> pictures -> CLI
LAYERS = {
    "fallsweep._jaxenv": 0, "fallsweep.errors": 0, "fallsweep.physics.status": 0,
    "fallsweep.body": 0, "fallsweep.posture": 0, "fallsweep.injury": 0,
    "fallsweep.native": 1, "fallsweep.physics": 1,
    "fallsweep.space": 2, "fallsweep.config": 2,
    "fallsweep.results": 3, "fallsweep.scenario": 3,
    "fallsweep.backends": 4, "fallsweep.engine": 4,
    "fallsweep.scaleout": 5,
    "fallsweep.sweep": 6, "fallsweep.inverse": 6, "fallsweep.validation": 6,
    "fallsweep.viz": 7,
    "fallsweep.report": 8, "fallsweep.demo": 8,
    "fallsweep.cli": 9, "fallsweep": 9,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """fallsweep modules imported anywhere in ``path`` (``from fallsweep import x`` resolves to
    the module ``fallsweep.x`` when there is one)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("fallsweep")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("fallsweep"):
                continue
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            out |= subs or {mod}
    return {m for m in out if m != name}


def _layer(mod: str) -> int:
    best = max((p for p in LAYERS if mod == p or mod.startswith(p + ".")), key=len)
    return LAYERS[best]


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    known = set(mods)
    return {m: {i for i in _imports(p, m, known) if i in known or i.split(".")[0] == "fallsweep"}
            for m, p in mods.items()}


def test_every_module_has_a_layer(graph):
    for m in graph:
        assert m == "fallsweep" or any(m == p or m.startswith(p + ".") for p in LAYERS
                                       if p != "fallsweep"), f"{m}: add it to LAYERS"


def test_no_import_runs_against_the_data_flow(graph):
    bad = [f"{m} (layer {_layer(m)}) imports {i} (layer {_layer(i)})"
           for m, deps in graph.items() for i in sorted(deps)
           if m != "fallsweep" and _layer(i) > _layer(m)]
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_cycle(graph):
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d not in graph:
                continue
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state and m != "fallsweep":
            visit(m)


def test_the_scan_sees_function_level_imports(tmp_path):
    """The check can fail: a function-level import is an edge like any other."""
    p = tmp_path / "mod.py"
    p.write_text("def f():\n    from fallsweep.cli import main\n    return main\n")
    assert _imports(p, "fallsweep.body.x", {"fallsweep.cli"}) == {"fallsweep.cli"}
    assert _layer("fallsweep.cli") > _layer("fallsweep.body.x")


#: where a backend's name may be compared: the backends themselves and the physics under them
_BACKEND_HOMES = ("fallsweep.backends", "fallsweep.physics", "fallsweep.native")


def _names_compared(node) -> set[str]:
    """String constants an ``ast.Compare`` compares with (directly or in a tuple/list/set)."""
    out = set()
    for side in [node.left, *node.comparators]:
        items = side.elts if isinstance(side, (ast.Tuple, ast.List, ast.Set)) else [side]
        out |= {i.value for i in items if isinstance(i, ast.Constant) and isinstance(i.value, str)}
    return out


def test_no_backend_string_tests_outside_the_backends():
    """The backend is an object with one protocol (fallsweep.backends, issue 33): no module
    outside it compares a backend's name to ask which one it is."""
    from fallsweep.backends import BACKEND_NAMES
    bad = []
    for name, path in _modules().items():
        if name.startswith(_BACKEND_HOMES):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Compare) and _names_compared(node) & set(BACKEND_NAMES):
                bad.append(f"{name}:{node.lineno}")
    assert not bad, bad
