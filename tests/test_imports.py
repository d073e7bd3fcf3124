"""The import graph of gpdmp/, read from the code (AST, nothing imported): no module imports
itself back through others, the worker's runtime reaches no plugin and no experiment, and the
service's domain layer (below the routes) speaks no HTTP and sees only the caches it uses.

Every import counts: at module level, inside functions (lazy) and under ``TYPE_CHECKING``. An
import names the most specific module of the tree it reaches (``from gpdmp.worker import plots``
is gpdmp/worker/plots.py), not the packages around it.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "gpdmp"
# The worker's command line: `gpdmp-worker run` (and every other command) starts here.
RUN_ENTRY_POINT = "gpdmp.worker.cli"


def _modules() -> dict[str, Path]:
    """Import name -> file of every module under gpdmp/."""
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(REPO).with_suffix("").parts
        if "__pycache__" in parts or ("versions" in parts and "migrations" in parts):
            continue  # Alembic's revisions are loaded by file, never imported by name
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is a module of the tree (None: not ours)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in modules:
            return ".".join(parts[:n])
    return None


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of the tree it imports (every import statement in its file)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1
                    up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*up, base] if base else up)
                # `from a import b` reaches a.b when b is a module, else a.
                names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                         for alias in node.names]
            else:
                continue
            targets |= {t for t in (_resolve(n, modules) for n in names) if t and t != module}
        graph[module] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(component)

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = {start}, [start]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def test_the_graph_is_read():
    graph = import_graph()
    assert len(graph) >= 70 and "gpdmp.worker.environment" in graph["gpdmp.worker.learn"]
    assert "gpdmp.environments.ball_in_cup.sim.evaluate" in graph[
        "gpdmp.environments.ball_in_cup.environment"]


def test_cycles_are_found():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert cycles(graph) == [{"a", "b", "c"}]


def test_no_import_cycles_in_gpdmp():
    # Imports under ``if TYPE_CHECKING:`` and inside functions count: a cycle hidden there is
    # still one.
    assert sorted(map(sorted, cycles(import_graph()))) == []


def test_the_worker_and_the_service_import_no_plugin():
    """gpdmp.worker (the interface, the learner, the job loop, the client, the CLI) and
    gpdmp.service find environments through the entry point only."""
    graph = import_graph()
    offenders = {(m, t) for m, targets in graph.items()
                 if m.startswith(("gpdmp.worker", "gpdmp.service")) for t in targets
                 if t.startswith("gpdmp.environments")}
    assert offenders == set()


def test_the_run_entry_point_reaches_no_plugin_and_no_experiment():
    """Everything `gpdmp-worker run` can import, lazily or not: the worker, the core, no
    plugin module (ball-in-cup comes through its entry point at run time), no experiment."""
    reached = reachable(import_graph(), RUN_ENTRY_POINT)
    assert {"gpdmp.worker.run", "gpdmp.worker.learn", "gpdmp.worker.environment",
            "gpdmp.worker.client", "gpdmp.power"} <= reached
    assert sorted(m for m in reached if m.startswith("gpdmp.environments")
                  or "experiments" in m) == []


@pytest.mark.slow  # a fresh interpreter
def test_run_loads_the_plugin_but_no_experiment_and_no_matplotlib():
    """At run time: `gpdmp-worker run` (here against a service that is not there) loads the
    ball-in-cup plugin through its entry point, and neither the experiments nor matplotlib."""
    probe = ("import sys; from gpdmp.worker.cli import main; "
             "code = main(['run', '--once', '--retry-for', '0', '--service', "
             "'http://127.0.0.1:9']); "
             "print(code); print(' '.join(sorted(m for m in sys.modules if m.startswith("
             "('gpdmp.environments', 'matplotlib')))))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    code, loaded = done.stdout.splitlines()
    assert code == "1"  # the service is unreachable: the run went as far as its first claim
    loaded_modules = set(loaded.split())
    assert "gpdmp.environments.ball_in_cup.plugin" in loaded_modules
    assert sorted(m for m in loaded_modules if "experiments" in m or "matplotlib" in m) == []


# ---- the service's layers -----------------------------------------------------------------------

SERVICE = "gpdmp.service"
# Below the routes: they raise gpdmp.service.errors, never an HTTP exception, and import
# nothing of the web framework (the app maps their errors: gpdmp.service.http_errors).
DOMAIN = ("errors", "jobs", "repository", "validity", "prediction", "fitting", "skills", "pages",
          "schemas", "tables")
WEB = ("fastapi", "starlette")


def test_only_the_app_and_the_routes_see_the_cache_bag():
    graph = import_graph()
    users = sorted(m for m, deps in graph.items() if f"{SERVICE}.caches" in deps)
    assert users and all(m == f"{SERVICE}.app" or m.startswith(f"{SERVICE}.routes")
                         for m in users), users


@pytest.mark.parametrize("name", DOMAIN)
def test_the_domain_speaks_no_http(name):
    path = _modules()[f"{SERVICE}.{name}"]
    tree = ast.parse(path.read_text())
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module or "" for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom)}
    assert not {m for m in imported if m.split(".")[0] in WEB}, name
    assert f"{SERVICE}.http_errors" not in imported, name


def test_no_assertion_can_end_a_request():
    # An assert (or AssertionError) is a 500 when it fires: the service says what is wrong
    # with a domain error instead.
    found = []
    for name, path in _modules().items():
        if not name.startswith(SERVICE):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assert) or (
                    isinstance(node, ast.Raise) and "AssertionError" in ast.dump(node)):
                found.append(f"{name}:{node.lineno}")
    assert found == []
