"""The wheel works from anywhere: built from the sources alone, installed into a fresh venv
outside the repository, it migrates, serves a prediction and learns.

The fresh venv gets only the wheel (``--no-deps``); the third-party packages come from this
test's own environment through a ``.pth`` line, which adds their folder to ``sys.path`` without
running its ``.pth`` files, so the editable install of the repository stays invisible. Whether
the extras declare every third-party import is tests/test_compose.py's check; this one is about
our own files: packages, package data, entry points.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import httpx
import pytest

from gpdmp.worker.local import LocalService

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
# What a build needs (the Dockerfile copies the same).
SOURCES = ["pyproject.toml", "README.md", "gpdmp"]


LINKED = ["service", "worker", "migrations", "assets"]  # <name> -> gpdmp/<name>


def _package_folders() -> dict[str, Path]:
    """Import name -> folder of every regular package (an ``__init__.py``) under gpdmp/."""
    return {".".join(init.parent.relative_to(REPO).parts): init.parent
            for init in sorted((REPO / "gpdmp").rglob("__init__.py"))}


def test_the_top_level_folders_are_links_into_the_package():
    """service/ is gpdmp/service (a relative symlink, so a clone anywhere resolves it): the
    design's folder names stay at the top, the files live where their import names say."""
    for name in LINKED:
        link = REPO / name
        assert link.is_symlink() and os.readlink(link) == f"gpdmp/{name}", name
        assert (REPO / "gpdmp" / name).is_dir() and not (REPO / "gpdmp" / name).is_symlink()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the sources (a build writes build/ and egg-info)."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(REPO / name, src / name)
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(out),
                    str(src)], check=True, timeout=300)
    (path,) = out.glob("gpdmp-*.whl")
    return path


def test_the_wheel_holds_every_module_and_data_file(wheel):
    """pyproject.toml lists no packages: discovery must find every package folder."""
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = set()
    for name, folder in _package_folders().items():
        base = name.replace(".", "/")
        expected |= {f"{base}/{p.name}" for p in folder.glob("*.py")}
    for data in ["gpdmp/py.typed", "gpdmp/assets/ball_in_cup.xml",
                 "gpdmp/assets/demonstration.csv", "gpdmp/assets/skills/ball-in-cup.json",
                 "gpdmp/assets/throw.xml", "gpdmp/assets/throw_demonstration.csv",
                 "gpdmp/assets/skills/throw.json",
                 "gpdmp/migrations/script.py.mako", "gpdmp/service/static/index.html"]:
        expected.add(data)
    for version in (REPO / "gpdmp" / "migrations" / "versions").glob("0*.py"):
        expected.add(f"gpdmp/migrations/versions/{version.name}")
    for static in (REPO / "gpdmp" / "service" / "static").rglob("*"):
        if static.is_file():
            expected.add(static.relative_to(REPO).as_posix())
    assert sorted(expected - names) == []
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"
    assert {n.split("/")[0] for n in names} == {"gpdmp", dist_info}  # one import name
    entry_points = zipfile.ZipFile(wheel).read(
        next(n for n in names if n.endswith(".dist-info/entry_points.txt"))).decode()
    for script, target in PYPROJECT["project"]["scripts"].items():
        assert f"{script} = {target}" in entry_points
    for group, points in PYPROJECT["project"]["entry-points"].items():  # the plugins
        assert f"[{group}]" in entry_points
        for name, target in points.items():
            assert f"{name} = {target}" in entry_points


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv (no pip, no site packages) with the wheel installed, outside the tree."""
    root = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True,
                   timeout=120)
    purelib = Path(subprocess.run(
        [str(root / "bin" / "python"), "-c",
         "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True).stdout.strip())
    (purelib / "_test_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(root / "bin" / "python"),
                    "install", "--quiet", "--no-deps", str(wheel)], check=True, timeout=300)
    return root


def _run(venv: Path, cwd: Path, *argv: str, env: dict | None = None, timeout: float = 120):
    return subprocess.run([str(venv / "bin" / argv[0]), *argv[1:]], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_installed_modules_come_from_the_wheel(venv, tmp_path):
    # The built-in plugin comes through its entry point, from the wheel's files.
    probe = ("import inspect, gpdmp, gpdmp.service.app, gpdmp.assets, gpdmp.migrations;"
             "from gpdmp.worker.environment import plugin_for;"
             "import gpdmp.environments.ball_in_cup.demonstration as d;"
             "print(gpdmp.service.app.__file__); print(d.DEMONSTRATION);"
             "print(inspect.getfile(plugin_for('ball-in-cup').make))")
    result = _run(venv, tmp_path, "python", "-c", probe)
    assert result.returncode == 0, result.stderr
    for line in result.stdout.split():
        assert Path(line).is_relative_to(venv) and Path(line).exists(), line


def test_the_core_tour_runs_from_the_wheel(venv, tmp_path):
    toured = _run(venv, tmp_path, "gpdmp-tour")
    assert toured.returncode == 0, toured.stderr
    assert "modified BIC per order" in toured.stdout


def test_migrate_serve_predict_and_learn_from_the_wheel(venv, tmp_path):
    env = {**os.environ, "GPDMP_DATA_DIR": str(tmp_path / "data")}
    env.pop("GPDMP_DATABASE_URL", None)
    migrated = _run(venv, tmp_path, "gpdmp-service", "migrate", env=env)
    assert migrated.returncode == 0, migrated.stderr
    assert "ball-in-cup" in migrated.stdout  # the skill definition came from the package data

    learned = _run(venv, tmp_path, "gpdmp-worker", "learn", "--length", "0.37", "--init",
                   "demonstration", "--max-rollouts", "12", "--out", str(tmp_path / "p.json"),
                   "--quiet", env={**env, "MPLBACKEND": "Agg"}, timeout=300)
    assert learned.returncode in (0, 3), learned.stderr  # 3: stopped without converging
    primitive = json.loads((tmp_path / "p.json").read_text())
    weights = primitive["dmp"]["weights"]
    assert set(weights) == {"y", "z"}

    program = [str(venv / "bin" / "gpdmp-service")]
    with LocalService(env, cwd=tmp_path, program=program) as service:
        url = service.url
        index = httpx.get(f"{url}/ui/", timeout=10)
        assert index.status_code == 200 and "<html" in index.text.lower()  # static package data
        body = {"skill": "ball-in-cup", "task": {"length": 0.37},
                "weights": weights, "source": "learned"}
        created = httpx.post(f"{url}/primitives", json=body, timeout=30)
        assert created.status_code == 201, created.text
        predicted = httpx.get(f"{url}/predict", params={"length": 0.40}, timeout=30)
        assert predicted.status_code == 200, predicted.text
        served = predicted.json()["weights"]
        assert {d: len(w) for d, w in served.items()} == {"y": 55, "z": 55}


def test_the_tests_import_the_package_by_its_one_name():
    """No module imports the folders' own names (``service``, ``worker``): they are not
    installed under them."""
    offenders = []
    for folder in ["gpdmp", "tests", "benchmarks"]:
        for path in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0
                         and node.module else [])
                offenders += [f"{path.relative_to(REPO)}: {n}" for n in names
                              if n.split(".")[0] in ("service", "worker", "migrations", "assets")]
    assert offenders == []
