"""The panel's modules depend one way: none imports, even for type checking only, a module that imports it back."""

import ast
from pathlib import Path

import exo_panel

PACKAGE = Path(exo_panel.__file__).parent


def _imports() -> dict[str, set[str]]:
    """Each module of exo_panel and the exo_panel modules it imports."""
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "exo_panel":
                deps |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("exo_panel."):
                deps.add(node.module.split(".")[1])
            elif isinstance(node, ast.Import):
                deps |= {a.name.split(".")[1] for a in node.names if a.name.startswith("exo_panel.")}
        graph[path.stem] = deps
    return graph


def test_no_panel_module_imports_one_that_imports_it_back():
    graph = _imports()
    assert {"panel", "view", "situation"} <= set(graph)

    def cycle(start: str, at: str, path: tuple[str, ...]) -> tuple[str, ...] | None:
        for dep in sorted(graph.get(at, ())):
            if dep == start:
                return (*path, dep)
            if dep not in path:
                found = cycle(start, dep, (*path, dep))
                if found:
                    return found
        return None

    cycles = [c for m in sorted(graph) if (c := cycle(m, m, (m,)))]
    assert not cycles, " -> ".join(cycles[0])
