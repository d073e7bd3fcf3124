"""A lab's environment plugin, installed from outside the tree, runs real jobs: a two-parameter
skill created with ``POST /skills``, jobs queued with ``gpdmp-worker submit --task x=.. --task
y=..``, a real ``gpdmp-worker run`` process that finds the plugin through its entry point in
``gpdmp.environments`` (no ``--environment``, no ``PYTHONPATH``), and the task dicts arriving at
the robot exactly as the jobs hold them.

The plugin (tests/service/plugins/planar_reach/: a synthetic planar robot, numpy alone) is
copied into tmp_path, built into a wheel and installed into a fresh venv, which sees this
test environment's packages (gpdmp included) through a ``.pth`` file, as tests/test_wheel.py
does; this environment stays untouched.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import httpx
import pytest

from gpdmp.worker.local import start_worker, stop_process

PLUGIN_SOURCE = Path(__file__).resolve().parent / "plugins" / "planar_reach"
SKILL = "planar-reach"
FIRST = {"x": 0.5, "y": 0.52}    # the demonstration passes (0.49, 0.49): no learning needed
SECOND = {"x": 0.55, "y": 0.45}  # 8 cm from it: PoWER has to move the via point


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    """A fresh venv with the plugin's wheel installed; gpdmp and numpy from this environment."""
    src = tmp_path_factory.mktemp("plugin-src")
    shutil.copytree(PLUGIN_SOURCE, src, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__"))
    dist = tmp_path_factory.mktemp("plugin-dist")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                    str(dist), str(src)], check=True, timeout=300)
    (wheel,) = dist.glob("gpdmp_test_reach-*.whl")
    root = tmp_path_factory.mktemp("plugin-venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True,
                   timeout=120)
    python = root / "bin" / "python"
    purelib = Path(subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True).stdout.strip())
    here = Path(sysconfig.get_path("purelib"))
    # This environment's packages; an editable gpdmp is a finder that a .pth line installs.
    lines = [str(here)] + [line for pth in sorted(here.glob("__editable__*gpdmp*.pth"))
                           for line in pth.read_text().splitlines() if line.startswith("import")]
    (purelib / "_test_dependencies.pth").write_text("\n".join(lines) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
                    "--no-deps", str(wheel)], check=True, timeout=300)
    return root


def gpdmp_worker(venv: Path, *args: str, url: str) -> subprocess.CompletedProcess:
    """``gpdmp-worker ARGS`` in the plugin's venv."""
    return subprocess.run([str(venv / "bin" / "python"), "-m", "gpdmp.worker", *args],
                          capture_output=True, text=True, timeout=300,
                          env={"GPDMP_SERVICE_URL": url, "PATH": "/usr/bin:/bin"})


def test_the_plugin_is_found_through_its_entry_point_only(venv, tmp_path):
    probe = ("import gpdmp_test_reach, gpdmp.worker.environment as e; "
             "print(gpdmp_test_reach.__file__); print(sorted(e.available()))")
    done = subprocess.run([str(venv / "bin" / "python"), "-c", probe], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    where, skills = done.stdout.splitlines()
    assert Path(where).is_relative_to(venv)  # the installed copy, not the tree's
    assert skills == str(["ball-in-cup", SKILL, "throw"])
    # This test environment has no such plugin: the venv's install did not leak.
    from gpdmp.worker.environment import available

    assert SKILL not in available()


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_two_parameter_skill_learns_through_an_installed_plugin(venv, database_url,
                                                                  start_server, tmp_path):
    server = start_server({"GPDMP_DATABASE_URL": database_url})
    url = server.url
    definition = json.loads(subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import json; from gpdmp_test_reach import "
         "DEFINITION; print(json.dumps(DEFINITION))"],
        check=True, capture_output=True, text=True, timeout=60).stdout)
    tasks_seen = tmp_path / "tasks.jsonl"
    worker_log = tmp_path / "worker.log"
    with httpx.Client(base_url=url, timeout=30) as http:
        created = http.post("/skills", json=definition)
        assert created.status_code == 201, created.text
        assert [p["name"] for p in created.json()["parameters"]] == ["x", "y"]

        worker = start_worker(url, "lab-robot", worker_log, "--poll", "0.2", "--heartbeat",
                              "0.5", env={"REACH_TASK_LOG": str(tasks_seen)},
                              program=(str(venv / "bin" / "python"), "-m", "gpdmp.worker"))
        try:
            first = gpdmp_worker(venv, "submit", "--skill", SKILL, "--task", "x=0.5",
                                 "--task", "y=0.52", "--init", "demonstration",
                                 "--max-rollouts", "100", "--wait", url=url)
            assert first.returncode == 0, first.stderr[-2000:]
            assert f"stored primitive 1 {FIRST} -> model v1" in first.stdout
            second = http.post("/jobs", json={"skill": SKILL, "task": SECOND, "init": "model",
                                              "max_rollouts": 300})
            assert second.status_code == 202, second.text
            job = _wait(http, second.json()["id"])
        finally:
            stop_process(worker, grace=30.0)
        assert job["status"] == "done", job
        assert (job["start_version"], job["version"]) == (1, 2)
        assert job["progress"]["rollouts"] > 11  # it had to learn: the start missed (x, y)

        stored = http.get("/primitives", params={"skill": SKILL}).json()["items"]
        assert [p["task"] for p in stored] == [FIRST, SECOND]
        model = http.get("/model", params={"skill": SKILL}).json()
        assert model["n_primitives"] == 2 and set(model["orders"]) == {"a", "b"}
        predicted = http.get("/predict", params={"skill": SKILL, "x": 0.52, "y": 0.5})
        assert predicted.status_code == 200, predicted.text
        assert {d: len(w) for d, w in predicted.json()["weights"].items()} == {"a": 8, "b": 8}
        outside = http.get("/predict", params={"skill": SKILL, "x": 1.5, "y": 0.5})
        assert outside.status_code == 422 and "outside the limits" in outside.text

    # What the robot was handed: the jobs' task dicts, both parameters, unchanged.
    seen = [json.loads(line) for line in tasks_seen.read_text().splitlines()]
    assert {json.dumps(t, sort_keys=True) for t in seen} == {
        json.dumps(FIRST, sort_keys=True), json.dumps(SECOND, sort_keys=True)}
    log = worker_log.read_text()
    assert "event=worker_start" in log and SKILL in log.split("event=worker_start")[1]
    assert "event=job_done job=2 " in log

    # The same plugin measures validity over a grid of the task plane.
    validated = gpdmp_worker(venv, "validate", "--skill", SKILL, "--grid", "x=0.5,0.55",
                             "--grid", "y=0.45:0.5:0.05", "--trials", "3", "--quiet", url=url)
    assert validated.returncode == 0, validated.stderr[-2000:]
    rows = [line for line in validated.stdout.splitlines() if line.startswith("x = ")]
    assert len(rows) == 4 and all("/3" in row for row in rows)  # 2 x 2 tasks, 3 trials each
    assert "stored validity evaluation 1 of model v2" in validated.stdout
    refused = gpdmp_worker(venv, "validate", "--skill", SKILL, "--grid", "x=2", url=url)
    assert refused.returncode == 2
    assert refused.stderr.strip().count("\n") == 0 and "outside the limits" in refused.stderr


def _wait(http: httpx.Client, job_id: int, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = http.get(f"/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "dead", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job {job_id} stuck: {job}"
        time.sleep(0.2)
