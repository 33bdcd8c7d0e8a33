"""The laptop's modules import each other one way: maths <- optimizer <- services <- command lines."""

import ast
from pathlib import Path

import exo_pbbo

ROOT = Path(exo_pbbo.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        name = ".".join(("exo_pbbo", *p.relative_to(ROOT).with_suffix("").parts)).removesuffix(".__init__")
        out[name] = p
    return out


def _imports(path: Path, known: dict[str, Path]) -> set[str]:
    """Every ``exo_pbbo`` module ``path`` imports, at the top or inside a function."""
    deps = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("exo_pbbo"):
            deps.add(node.module)
            deps.update(f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in known)
        elif isinstance(node, ast.Import):
            deps.update(a.name for a in node.names if a.name.startswith("exo_pbbo"))
    return {d for d in deps if d in known and d != "exo_pbbo"}


GRAPH = {name: _imports(path, _modules()) - {name} for name, path in _modules().items()}


def _is_command_line(name: str) -> bool:
    last = name.rsplit(".", 1)[-1]
    return last in ("cli", "commands", "demo", "config_check") or last.endswith("_cli")


def test_no_module_imports_one_that_imports_it_back():
    state: dict[str, str] = {}

    def visit(name: str, path: list[str]) -> None:
        state[name] = "open"
        for dep in sorted(GRAPH[name]):
            assert state.get(dep) != "open", "import circle: " + " -> ".join([*path[path.index(dep) :], dep])
            if dep not in state:
                visit(dep, [*path, dep])
        state[name] = "done"

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])


def test_the_optimizer_and_its_maths_import_no_service_and_services_no_command_line():
    services = ("exo_pbbo.session", "exo_pbbo.study")
    for name, deps in GRAPH.items():
        if _is_command_line(name):
            continue
        if not name.startswith(services):
            assert not {d for d in deps if d.startswith(services) or _is_command_line(d)}, name
        assert not {d for d in deps if _is_command_line(d)}, name
    assert "exo_pbbo.speed_prior" not in GRAPH["exo_pbbo.optimizer"]
