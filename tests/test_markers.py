"""The fast loop stays in-process: every test that starts a process itself is marked ``slow``
(``make test-fast`` runs ``pytest -m "not slow and not db"``), and ``make test`` still runs
everything.

Static: reads the test modules and the Makefile, runs none of them. What tests/conftest.py marks
from a directory, a module table or a fixture needs no decorator; this checks the rest.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
# What starts a process: an interpreter, a server, a worker, a browser.
STARTS = re.compile(r"\bsubprocess\b|\bsys\.executable\b|\bLocalService\b|\bstart_worker\b"
                    r"|\bPopen\b|\bsync_playwright\b|\bos\.system\b")
SLOW_MARKERS = {"slow", "e2e", "browser", "postgres"}
# Fixtures tests/conftest.py marks by (E2E_FIXTURES, postgres_server).
MARKED_FIXTURES = {"live_server", "serve", "start_server", "postgres_server"}


def _marker_names(decorators: list[ast.expr]) -> set[str]:
    """``pytest.mark.NAME`` and ``pytest.mark.NAME(...)`` decorators -> their NAMEs."""
    names = set()
    for decorator in decorators:
        node = decorator.func if isinstance(decorator, ast.Call) else decorator
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
                and node.value.attr == "mark"):
            names.add(node.attr)
    return names


def _module_marked_slow(tree: ast.Module) -> bool:
    """``pytestmark = pytest.mark.slow`` (or a list holding it) at module level."""
    for node in tree.body:
        if (isinstance(node, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets)):
            values = node.value.elts if isinstance(node.value, ast.List) else [node.value]
            if _marker_names(values) & SLOW_MARKERS:
                return True
    return False


def unmarked_process_starters(source: str) -> list[str]:
    """Test functions of one module that start a process, directly or through a module-level
    helper or fixture they call or take, and are not marked slow (by decorator, by a fixture
    conftest.py marks, or by the module's ``pytestmark``)."""
    tree = ast.parse(source)
    if _module_marked_slow(tree):
        return []
    functions = {node.name: node for node in tree.body
                 if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)}

    def used(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> set[str]:
        names = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)}
        return names | {a.arg for a in fn.args.args}

    starters = {name for name, fn in functions.items()
                if STARTS.search(ast.get_source_segment(source, fn) or "")}
    while True:  # helpers of helpers
        more = {name for name, fn in functions.items() if used(fn) & starters} - starters
        if not more:
            break
        starters |= more
    return sorted(
        name for name in starters
        if name.startswith("test_")
        and not _marker_names(functions[name].decorator_list) & SLOW_MARKERS
        and not {a.arg for a in functions[name].args.args} & MARKED_FIXTURES)


def test_every_test_that_starts_a_process_is_slow(slow_modules):
    found = {}
    for path in sorted(TESTS.rglob("test_*.py")):
        module = path.relative_to(TESTS).as_posix()
        if module in slow_modules or module.startswith("browser/"):
            continue  # conftest.py marks every test there
        if module == "test_markers.py":
            continue  # its own example source starts processes on purpose
        unmarked = unmarked_process_starters(path.read_text())
        if unmarked:
            found[module] = unmarked
    assert found == {}, ("these start a process: mark them @pytest.mark.slow, or list the module "
                         "in tests/conftest.py SLOW_MODULES")


def test_the_check_sees_a_process_through_a_helper_and_a_decorator():
    source = '''
import subprocess, pytest

def _run(): return subprocess.run(["true"])

@pytest.fixture
def ran(): return _run()

def test_direct(): subprocess.run(["true"])
def test_helper(): _run()
def test_fixture(ran): pass
@pytest.mark.slow
def test_marked(): _run()
def test_served(live_server): pass
def test_pure(): assert 1 + 1 == 2
'''
    assert unmarked_process_starters(source) == ["test_direct", "test_fixture", "test_helper"]
    assert unmarked_process_starters("import pytest\npytestmark = [pytest.mark.slow]\n"
                                     + source) == []


def test_every_slow_module_listed_exists(slow_modules):
    assert sorted(m for m in slow_modules if not (TESTS / m).is_file()) == []


def test_make_test_runs_everything_and_test_fast_leaves_out_slow_and_db():
    """CI (.ci/run) calls `make test`: its pytest line selects nothing away."""
    recipes: dict[str, list[str]] = {}
    target = None
    for line in (REPO / "Makefile").read_text().splitlines():
        if match := re.match(r"^([\w.-]+):", line):
            target = match.group(1)
            recipes[target] = []
        elif line.startswith("\t") and target:
            recipes[target].append(line.strip())
    pytest_lines = {t: [c for c in cmds if "pytest" in c] for t, cmds in recipes.items()}
    # `make test` runs pytest with no selection (its only prefix points the PostgreSQL tests at
    # this machine's server, so they run outside CI too).
    [line] = pytest_lines["test"]
    prefix, _, args = line.partition("$(BIN)/pytest")
    assert args == "" and prefix.startswith("GPDMP_TEST_POSTGRES_URL=")
    assert pytest_lines["test-fast"] == ['$(BIN)/pytest -m "not slow and not db" -q']
    assert "make test\n" in (REPO / ".ci" / "run").read_text()


def test_the_summary_line_says_which_backends_ran(summary_line):
    url = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
    both = {"sqlite": {"passed": 40, "failed": 1}, "postgresql": {"passed": 20, "skipped": 2}}
    assert summary_line(both, None, url) == ("backends: sqlite, postgresql (127.0.0.1:5432, "
                                             "20 tests)")
    skipped = {"sqlite": {"passed": 3}, "postgresql": {"skipped": 5}}
    assert summary_line(skipped, "PostgreSQL at X unreachable: refused", url) == (
        "backends: sqlite; postgresql skipped: PostgreSQL at X unreachable: refused")
    assert summary_line({"sqlite": {}, "postgresql": {}}, None, None) == (
        "backends: none (no database test selected)")


def test_make_main_job_installs_the_runtime_alone_and_make_test_the_dev_extra():
    makefile = (REPO / "Makefile").read_text()
    assert re.search(r"^main-job: \$\(RUNTIME\)$", makefile, re.M)
    assert re.search(r"^\$\(RUNTIME\): pyproject.toml.*\n\t\$\(EDITABLE\) '\.\[all\]'$",
                     makefile, re.M)
    assert re.search(r"^\$\(STAMP\): pyproject.toml.*\n\t\$\(EDITABLE\) '\.\[dev\]'$",
                     makefile, re.M)
    assert re.search(r"^lint: \$\(STAMP\)$", makefile, re.M)  # test runs lint first
