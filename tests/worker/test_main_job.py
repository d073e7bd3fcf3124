"""The main job end to end: a real uvicorn service on a temporary SQLite file, a real worker
process claiming the queued jobs, learning in MuJoCo and posting back over HTTP; a rerun stores
nothing twice."""

import json
import sqlite3
import subprocess
import sys

import pytest


def run_main_job(tmp_path):
    return subprocess.run(
        [sys.executable, "-m", "gpdmp.worker.main_job", "--data-dir", str(tmp_path / "data"),
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=300)


def stored(tmp_path):
    with sqlite3.connect(tmp_path / "data" / "gpdmp.sqlite3") as db:
        prims = db.execute("SELECT task, source, job_id FROM primitives ORDER BY id").fetchall()
        versions = db.execute("SELECT count(*) FROM model_versions").fetchone()[0]
        jobs = db.execute("SELECT id, status, init, start_version FROM jobs ORDER BY id"
                          ).fetchall()
    return prims, versions, jobs


def test_main_job_learns_stores_and_is_idempotent(tmp_path):
    first = run_main_job(tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "model v4" in first.stdout and "prediction for unseen l = 0.36 m" in first.stdout
    prims, versions, jobs = stored(tmp_path)
    assert [source for _, source, _ in prims] == ["learned"] * 4
    assert [json.loads(task) for task, _, _ in prims] == [
        {"length": 0.37}, {"length": 0.34}, {"length": 0.33}, {"length": 0.40}]
    assert versions == 4
    # Each primitive came from its own job; each job after the first started from the model
    # version the previous job's primitive made.
    assert [job_id for _, _, job_id in prims] == [1, 2, 3, 4]
    assert jobs == [(1, "done", "demonstration", None), (2, "done", "model", 1),
                    (3, "done", "model", 2), (4, "done", "model", 3)]
    assert sorted(p.name for p in (tmp_path / "out").glob("*.json")) == [
        f"primitive_l{cm}cm_seed0.json" for cm in (33, 34, 37, 40)]
    assert len(list((tmp_path / "out").glob("*.png"))) == 8

    again = run_main_job(tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert stored(tmp_path) == (prims, versions, jobs)  # nothing queued or stored again


def test_bad_arguments_fail_before_the_service_starts(tmp_path, capsys):
    from gpdmp.worker.main_job import main

    for argv in (["--seed", "-1"], ["--max-rollouts", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--data-dir", str(tmp_path / "data"), "--out", str(tmp_path / "out")])
        assert exit_info.value.code == 2
        assert argv[0] in capsys.readouterr().err
    assert not (tmp_path / "data").exists()
