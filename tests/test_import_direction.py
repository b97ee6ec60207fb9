"""Dependencies in ffinit_core point one way, as DESIGN draws them (parsed, not imported).

Every import of every module (also those inside functions: a lazy import is still a
dependency; only ``if TYPE_CHECKING:`` blocks are skipped, they are annotations) must go to a
unit of the same or a lower layer below, and the module graph has no cycle. So: the core
never imports a UI (app, layouts, rerun, viser); types and geometry (camera, imu) import
nothing of init; io never imports the simulator (the simulator registers itself); init
never imports baselines or methods; features never imports init. The layouts never import
the app (the entity paths live in layouts/entities.py, below both). No module names another
of the project by a string (a forkserver preload, an ``import_module``): a hidden arrow the
graph would not see.
"""

from __future__ import annotations

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "ffinit_core"

#: unit -> layer; a module may import its own unit or units of a lower layer.
LAYERS = {
    "errors": 0,
    "jit": 0,
    "types": 1,
    "options": 1,
    "world": 1,
    "camera": 2,
    "imu": 2,
    "io": 3,
    "models": 4,
    "sim": 4,
    "features": 4,
    "init": 5,
    "baselines": 6,
    "methods": 7,
    "pipeline": 8,
    "session": 9,
    "session_pool": 10,
    "track": 11,
    "explain": 11,
    "eval": 12,
}
UI = ("app", "layouts", "rerun", "viser", "rerun_bindings")


def _module_name(path: Path) -> str:
    rel = path.relative_to(CORE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, module: str) -> set[str]:
    """Absolute names of everything the module imports (outside TYPE_CHECKING blocks)."""
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # "from pkg import x": x is a submodule or a name of pkg (resolved in _graph)
            out.update(f"{stem}.{a.name}" for a in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return out


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in CORE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        targets = set()
        for imp in _imports(path, name):
            while imp and imp not in modules:  # "pkg.mod.func" -> "pkg.mod"
                imp = imp.rpartition(".")[0]
            if imp and imp != name:
                targets.add(imp)
        graph[name] = targets
    return graph


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "ffinit_core"


def test_every_module_belongs_to_a_layer():
    units = {_unit(m) for m in _graph()} - {"ffinit_core"}
    assert units <= set(LAYERS), f"modules outside the layer map: {units - set(LAYERS)}"


def test_the_core_never_imports_a_user_interface():
    bad = []
    for path in CORE.rglob("*.py"):
        name = _module_name(path)
        for imp in _imports(path, name):
            if imp.split(".")[0] in UI:
                bad.append(f"{name} -> {imp}")
    assert not bad, bad


def test_the_layouts_never_import_the_app():
    root = CORE.parent
    bad = []
    for path in (root / "layouts").rglob("*.py"):
        name = ".".join(path.relative_to(root).with_suffix("").parts)
        bad += [f"{name} -> {imp}" for imp in _imports(path, name) if imp.split(".")[0] == "app"]
    assert not bad, bad


def test_imports_point_down_the_layers():
    bad = []
    for module, targets in _graph().items():
        src = _unit(module)
        for target in targets:
            dst = _unit(target)
            if src == "ffinit_core" or dst == "ffinit_core" or src == dst:
                continue
            if LAYERS[dst] >= LAYERS[src]:
                bad.append(f"{module} ({src}, layer {LAYERS[src]}) -> {target} ({dst}, layer "
                           f"{LAYERS[dst]})")  # fmt: skip
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycle_between_modules():
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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

    for v in sorted(graph):
        if v not in index:
            strong(v)
    assert not cycles, cycles


def test_the_checks_see_a_forbidden_edge():
    """The parser finds imports inside functions and resolves relative ones (a check that
    saw nothing would pass on anything)."""
    imports = _imports(CORE / "session.py", "ffinit_core.session")
    assert "ffinit_core.sim" in imports and "ffinit_core.pipeline.initialize" in imports
    lazy = _imports(CORE / "methods" / "base.py", "ffinit_core.methods.base")
    assert "ffinit_core.models.factory.make_model" in lazy  # inside AttemptContext.prediction
    assert LAYERS[_unit("ffinit_core.io.catalog")] < LAYERS[_unit("ffinit_core.sim.samples")]
    blueprint = _imports(CORE.parent / "layouts" / "blueprints.py", "layouts.blueprints")
    assert "layouts.entities.BOX" in blueprint  # an edge inside layouts is seen


#: The project's packages: a string naming one of their modules is a hidden import.
PROJECT = ("ffinit_core", "app", "layouts")


def _project_modules() -> set[str]:
    root = CORE.parent
    out = set()
    for package in PROJECT:
        for path in (root / package).rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out.add(".".join(parts))
    return out


def _module_name_strings(source: str, modules: set[str]) -> list[str]:
    """String constants (docstrings aside) that name a module of the project."""
    tree = ast.parse(source)
    docs = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            docs.add(id(body[0].value))
    return [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str)
        and id(node) not in docs and node.value.partition(":")[0] in modules
    ]  # fmt: skip


def test_no_module_is_named_by_a_string():
    modules = _project_modules()
    bad = []
    for package in PROJECT:
        for path in (CORE.parent / package).rglob("*.py"):
            bad += [f"{path.relative_to(CORE.parent)}: {s!r}"
                    for s in _module_name_strings(path.read_text(), modules)]  # fmt: skip
    assert not bad, bad


def test_the_string_check_sees_a_module_name():
    """The check flags a preload list naming a module, not a docstring that mentions one."""
    modules = _project_modules()
    src = '"""Uses ffinit_core.explain."""\nPRELOAD = ("ffinit_core.explain",)\n'
    assert _module_name_strings(src, modules) == ["ffinit_core.explain"]
