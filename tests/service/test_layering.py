"""The service's layers, read from its source (AST, nothing imported): no import cycle inside
gpdmp/service (imports under ``if TYPE_CHECKING:`` and inside functions count too: a cycle
hidden there is still one), the domain modules speak no HTTP, and no request can end in an
AssertionError.

(tests/test_layout.py and the whole-package checks look at gpdmp/ as a whole; this file keeps
to gpdmp/service.)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SERVICE = Path(__file__).resolve().parents[2] / "gpdmp" / "service"
PACKAGE = "gpdmp.service"
# Below the routes: they raise gpdmp.service.errors, never an HTTP exception, and import
# nothing of the web framework (the app maps their errors: gpdmp.service.http_errors).
DOMAIN = ("errors", "jobs", "repository", "validity", "prediction", "fitting", "skills", "pages",
          "schemas", "tables")
WEB = ("fastapi", "starlette")


def _module(path: Path) -> str:
    parts = path.relative_to(SERVICE.parent.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module(p): p for p in sorted(SERVICE.rglob("*.py"))}


def _imports(path: Path) -> set[str]:
    """Every module of gpdmp.service that ``path`` imports, anywhere in the file."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, up level - 1
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            found.add(base)
            # "from gpdmp.service.routes import jobs" imports the submodule routes.jobs
            found.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES)
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_from_the_source():
    # The walk finds what it should (a broken walk would find no cycle in anything).
    assert f"{PACKAGE}.repository" in GRAPH[f"{PACKAGE}.jobs"]
    assert f"{PACKAGE}.routes.jobs" in GRAPH[f"{PACKAGE}.app"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_in_the_service():
    assert _cycles(GRAPH) == []


def test_only_the_app_and_the_routes_see_the_cache_bag():
    users = sorted(m for m, deps in GRAPH.items() if f"{PACKAGE}.caches" in deps)
    assert all(m == f"{PACKAGE}.app" or m.startswith(f"{PACKAGE}.routes") for m in users), users


@pytest.mark.parametrize("name", DOMAIN)
def test_the_domain_speaks_no_http(name):
    tree = ast.parse(MODULES[f"{PACKAGE}.{name}"].read_text())
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module or "" for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom)}
    assert not {m for m in imported if m.split(".")[0] in WEB}, name
    assert f"{PACKAGE}.http_errors" not in imported, name


def test_no_assertion_can_end_a_request():
    # An assert (or AssertionError) is a 500 when it fires: the service says what is wrong
    # with a domain error instead.
    found = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assert) or (
                    isinstance(node, ast.Raise) and "AssertionError" in ast.dump(node)):
                found.append(f"{name}:{node.lineno}")
    assert found == []
