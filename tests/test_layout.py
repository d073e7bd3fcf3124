"""The tree resolves for every tool as it is: no import hook, no mapping, no hand-made tree.

The package's files live where their import names say (``gpdmp.service.app`` is
gpdmp/service/app.py); the top-level service/, worker/, migrations/ and assets/ are committed
links into it (tests/test_wheel.py checks the links and the wheel). ruff's import sorting
(gpdmp first-party) and mypy run in ``make lint``; this file checks pyright and the editable
install.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_pyright_resolves_every_import():
    """basedpyright (pyright with a PyPI wheel) with ``[tool.pyright]``: no unresolved import in
    gpdmp/, tests/ or benchmarks/ (optional anchors excepted inline)."""
    program = shutil.which("basedpyright", path=str(Path(sys.executable).parent))
    assert program is not None, "basedpyright is in the test extra"
    done = subprocess.run([program, "--outputjson", "--pythonpath", sys.executable], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    report = json.loads(done.stdout)
    unresolved = [f"{d['file']}:{d['range']['start']['line'] + 1}: {d['message']}"
                  for d in report["generalDiagnostics"]]
    assert unresolved == []
    assert report["summary"]["filesAnalyzed"] >= 100  # it read the tree, service/ included


@pytest.fixture
def new_module():
    """A module written into gpdmp/worker/ after the install, removed afterwards."""
    name = f"_probe_{uuid.uuid4().hex[:8]}"
    path = REPO / "gpdmp" / "worker" / f"{name}.py"
    path.write_text("ANSWER = 42\n")
    try:
        yield f"gpdmp.worker.{name}"
    finally:
        path.unlink()


def test_a_new_module_imports_without_a_reinstall(new_module, tmp_path):
    """The editable install maps the one name ``gpdmp`` to gpdmp/; everything below it is found
    by plain path search (run from outside the tree, so the working directory does not help)."""
    done = subprocess.run([sys.executable, "-c", f"import {new_module} as m; print(m.ANSWER)"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "42"


def test_the_folder_names_are_not_importable_from_outside(tmp_path):
    """Only ``gpdmp`` is installed: the links' names (``service``, ``worker``) stay unknown."""
    for name in ("service", "worker", "migrations", "assets"):
        done = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode != 0 and "ModuleNotFoundError" in done.stderr, name
