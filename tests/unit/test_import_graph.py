"""The import graph of the whole repository: no cycle, no import running up a layer.

Every import counts: at module level, inside functions (lazy imports), under
``TYPE_CHECKING``, and ``importlib.import_module`` calls (a literal name is an edge; a name
made from a literal prefix, ``f"gyrostab.{name}"`` or ``f".{name}"``, is an edge to every
module the prefix can reach; any other computed name must be listed in
:data:`COMPUTED_IMPORTS` with the modules it can load).

Layers, each importing only itself and the layers below it::

    bench  ->  build_fmus  ->  fmus.builder  ->  fmus (the FMU adapter, the C shim)  ->  gyrostab
    cosim.cli  ->  cosim.studies  ->  cosim (the master)  ->  gyrostab

with one crossing: the command line finds or builds the project's system through the
builder (``cosim.cli.default_system`` -> ``fmus.builder``); the master never imports it.
"""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: Layer -> the layers its modules may import.
ALLOWED = {
    "gyrostab": {"gyrostab"},
    "cosim": {"cosim", "gyrostab"},
    "cosim.studies": {"cosim.studies", "cosim", "gyrostab"},
    "cosim.cli": {"cosim.cli", "cosim.studies", "cosim", "gyrostab", "fmus.builder"},
    "fmus": {"fmus", "gyrostab"},
    "fmus.builder": {"fmus.builder", "fmus", "gyrostab"},
    "build_fmus": {"build_fmus", "fmus.builder", "fmus", "gyrostab"},
    "bench": {"bench", "build_fmus", "fmus.builder", "fmus", "cosim.cli", "cosim.studies",
              "cosim", "gyrostab"},
}
#: The one module of the command line that reaches the builder.
BUILDER_GATE = "cosim.cli.default_system"
#: import_module calls with a computed name: module -> (the modules it can load, why).
COMPUTED_IMPORTS = {
    "fmus.builder.settings": (
        {"Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller"},
        "slave_class(name) loads the FMU script fmus/<name>.py of one of the six FMUS",
    ),
}


def _modules() -> dict[str, tuple[pathlib.Path, str, str]]:
    """``{module name: (file, package its relative imports start from, layer)}``."""
    found: dict[str, tuple[pathlib.Path, str, str]] = {}

    def package_tree(top: str, folder: pathlib.Path) -> None:
        for f in sorted(folder.rglob("*.py")):
            parts = [*top.split("."), *f.relative_to(folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
                package = ".".join(parts)
            else:
                package = ".".join(parts[:-1])
            found[".".join(parts)] = (f, package, "")

    package_tree("gyrostab", ROOT / "src" / "gyrostab")
    package_tree("cosim", ROOT / "cosim")
    package_tree("fmus.builder", ROOT / "fmus" / "builder")
    package_tree("fmus.shim", ROOT / "fmus" / "shim")
    for f in sorted((ROOT / "fmus").glob("*.py")):  # the adapter, top-level inside an FMU
        found[f.stem] = (f, "", "fmus")
    found["build_fmus"] = (ROOT / "build_fmus.py", "", "build_fmus")
    for f in sorted((ROOT / "bench").rglob("*.py")):  # scripts; bench_* import each other
        name = f.stem if f.parent.name == "bench" else f"bench.{f.parent.name}.{f.stem}"
        found[name] = (f, "", "bench")
    return {name: (f, package, layer or _layer(name)) for name, (f, package, layer)
            in found.items()}


def _layer(name: str) -> str:
    for prefix in ("cosim.cli", "cosim.studies", "fmus.builder", "fmus.shim"):
        if name == prefix or name.startswith(prefix + "."):
            return "fmus" if prefix == "fmus.shim" else prefix
    if name == "cosim.__main__":
        return "cosim.cli"  # ``python -m cosim``: the command line's entry
    return name.split(".")[0]


def _resolve(package: str, level: int, module: str | None) -> str:
    if not level:
        return module or ""
    base = package.split(".")[: len(package.split(".")) - level + 1]
    return ".".join(p for p in (*base, module or "") if p)


def _literal_prefix(node: ast.AST) -> tuple[str, bool] | None:
    """``(text, complete)`` of a string literal, or of the literal start of an f-string."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value, True
    if isinstance(node, ast.JoinedStr) and node.values:
        first = node.values[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            return first.value, False
    return None


def _is_import_module(call: ast.Call) -> bool:
    f = call.func
    return (isinstance(f, ast.Attribute) and f.attr == "import_module") or (
        isinstance(f, ast.Name) and f.id == "import_module")


def _imports(name: str, modules: dict) -> tuple[set[str], list[str]]:
    """Modules of ``modules`` that ``name`` imports anywhere, and its unresolved sites."""
    path, package, _ = modules[name]
    found: set[str] = set()
    unresolved: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            target = _resolve(package, node.level, node.module)
            found.update(t for t in (target, *(f"{target}.{a.name}" for a in node.names))
                         if t in modules)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")  # `import a.b.c` binds and loads a, a.b, a.b.c
                found.update(t for t in (".".join(parts[:i + 1]) for i in range(len(parts)))
                             if t in modules)
        elif isinstance(node, ast.Call) and _is_import_module(node) and node.args:
            literal = _literal_prefix(node.args[0])
            if literal is None:
                unresolved.append(f"{name}:{node.lineno}")
                continue
            text, complete = literal
            if text.startswith("."):
                text = _resolve(package, len(text) - len(text.lstrip(".")), text.lstrip("."))
                text = text + "." if not complete and not text.endswith(".") else text
            if complete:
                found.update({text} & set(modules))
            else:  # every module one level below the literal prefix
                found.update(m for m in modules
                             if m.startswith(text) and "." not in m[len(text):])
    if name in COMPUTED_IMPORTS:
        found.update(COMPUTED_IMPORTS[name][0])
        unresolved = []
    found.discard(name)
    return found, unresolved


def _graph() -> tuple[dict[str, set[str]], dict, list[str]]:
    modules = _modules()
    graph, unresolved = {}, []
    for name in modules:
        graph[name], sites = _imports(name, modules)
        unresolved += sites
    return graph, modules, unresolved


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_walk_sees_every_kind_of_import():
    graph, modules, _ = _graph()
    assert "cosim.interfaces" in graph["cosim.observers"]  # module level
    assert "gyrostab.errors" in graph["gyrostab.reference.fast"]  # relative levels
    assert "gyrostab.controller" in graph["gyrostab"]  # inside a function (the registry)
    assert "cosim.studies.summary" in graph["cosim.cli.run"]  # inside a function
    assert "gyrostab.gyro" in graph["gyrostab.reference.fast"] or "gyrostab" in graph[
        "gyrostab.reference.fast"]  # an import_module("gyrostab.gyro") or the registry
    assert {"Wave", "Controller"} <= graph["fmus.builder.settings"]  # a listed computed site
    assert modules["cosim.__main__"][2] == "cosim.cli" and modules["gyrostab_slave"][2] == "fmus"


def test_every_import_module_site_is_resolved():
    _, _, unresolved = _graph()
    assert not unresolved, ("import_module with a computed name; make it literal or list it "
                            f"in COMPUTED_IMPORTS: {', '.join(unresolved)}")


def test_the_import_graph_has_no_cycle():
    graph, _, _ = _graph()
    # a package's __init__ re-exporting its modules is no cycle with them
    for name in list(graph):
        graph[name] = {t for t in graph[name] if not name.startswith(f"{t}.")}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_no_import_runs_up_a_layer():
    graph, modules, _ = _graph()
    upward = sorted(f"{a} ({modules[a][2]}) -> {b} ({modules[b][2]})"
                    for a, targets in graph.items() for b in targets
                    if modules[b][2] not in ALLOWED[modules[a][2]])
    assert not upward, "\n".join(upward)


def test_only_the_command_lines_gate_reaches_the_builder():
    graph, modules, _ = _graph()
    into_builder = sorted(a for a, targets in graph.items() if modules[a][2].startswith("cosim")
                          and any(modules[b][2] == "fmus.builder" for b in targets))
    assert into_builder == [BUILDER_GATE]


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
