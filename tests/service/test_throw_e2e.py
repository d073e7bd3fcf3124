"""The built-in throw skill end to end, a two-parameter task from the API to MuJoCo and back: a
real uvicorn service (which creates ``throw`` from assets/skills/ at start-up), a real
``gpdmp-worker run`` process learning in real MuJoCo, jobs queued with ``gpdmp-worker submit
--skill throw --task distance=.. --task height=..`` and over HTTP, then ``/predict?distance=..
&height=..`` from the model over both task parameters."""

from __future__ import annotations

import subprocess
import sys
import time

import httpx
import pytest

from gpdmp.worker.local import start_worker, stop_process

FIRST = {"distance": 1.2, "height": 0.15}   # the demonstration falls 12 cm short here
SECOND = {"distance": 1.3, "height": 0.25}  # farther and higher: the first throw falls short


def gpdmp_worker(*args: str, url: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpdmp.worker", *args], capture_output=True,
                          text=True, timeout=120, env={"GPDMP_SERVICE_URL": url,
                                                       "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_throw_jobs_learn_and_the_model_predicts_over_distance_and_height(database_url,
                                                                         start_server,
                                                                         tmp_path):
    server = start_server({"GPDMP_DATABASE_URL": database_url})
    url = server.url
    worker_log = tmp_path / "worker.log"
    with httpx.Client(base_url=url, timeout=30) as http:
        skill = http.get("/skills/throw").json()
        assert [p["name"] for p in skill["parameters"]] == ["distance", "height"]
        assert skill["dmp"]["dims"] == ["x", "z"]
        worker = start_worker(url, "thrower", worker_log, "--poll", "0.2", "--heartbeat", "0.5")
        try:
            first = gpdmp_worker("submit", "--skill", "throw", "--task", "distance=1.2",
                                 "--task", "height=0.15", "--init", "demonstration",
                                 "--max-rollouts", "300", "--wait", url=url)
            assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
            assert f"stored primitive 1 {FIRST} -> model v1" in first.stdout
            second = http.post("/jobs", json={"skill": "throw", "task": SECOND, "init": "model",
                                              "max_rollouts": 300})
            assert second.status_code == 202, second.text
            job = _wait(http, second.json()["id"])
        finally:
            stop_process(worker, grace=30.0)
        assert job["status"] == "done", job
        assert (job["start_version"], job["version"]) == (1, 2)
        # Both had to learn: the demonstration and the first primitive miss these baskets.
        assert http.get("/jobs/1").json()["progress"]["rollouts"] > 11
        assert job["progress"]["rollouts"] > 11

        stored = http.get("/primitives", params={"skill": "throw"}).json()["items"]
        assert [p["task"] for p in stored] == [FIRST, SECOND]
        model = http.get("/model", params={"skill": "throw"}).json()
        assert model["n_primitives"] == 2 and set(model["orders"]) == {"x", "z"}
        assert model["task_bounds"] == {"distance": [1.2, 1.3], "height": [0.15, 0.25]}
        predicted = http.get("/predict", params={"skill": "throw", "distance": 1.25,
                                                 "height": 0.2, "include": "trajectory"})
        assert predicted.status_code == 200, predicted.text
        body = predicted.json()
        assert body["task"] == {"distance": 1.25, "height": 0.2}
        assert {d: len(w) for d, w in body["weights"].items()} == {"x": 30, "z": 30}
        assert set(body["trajectory"]) >= {"t", "x", "z"}
        missing = http.get("/predict", params={"skill": "throw", "distance": 1.25})
        assert missing.status_code == 422
        assert missing.json()["detail"][0]["loc"] == ["query", "height"]
        outside = http.get("/predict", params={"skill": "throw", "distance": 1.25,
                                               "height": 0.9})
        assert outside.status_code == 422 and "outside the limits" in outside.text
    log = worker_log.read_text()
    assert "event=worker_start" in log and "throw" in log.split("event=worker_start")[1]
    assert "event=job_done job=2 " in log

    # Validity over a grid of the task plane (what the dashboard's heat map shows): the
    # learned tasks, where the primitives passed their stopping tests, and two between them.
    validated = gpdmp_worker("validate", "--skill", "throw", "--grid", "distance=1.2,1.3",
                             "--grid", "height=0.15,0.25", "--trials", "5", "--quiet", url=url)
    assert validated.returncode == 0, validated.stderr[-2000:]
    rows = [line for line in validated.stdout.splitlines() if line.startswith("distance = ")]
    assert len(rows) == 4 and all("/5" in row for row in rows), validated.stdout
    assert "stored validity evaluation 1 of model v2" in validated.stdout


def _wait(http: httpx.Client, job_id: int, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = http.get(f"/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "dead", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job {job_id} stuck: {job}"
        time.sleep(0.2)
