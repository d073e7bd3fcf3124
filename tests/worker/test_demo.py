"""The main job end to end: a real uvicorn service on a temporary SQLite file, the local worker
learning in MuJoCo and talking HTTP to it; a rerun stores nothing twice."""

import json
import sqlite3
import subprocess
import sys

import pytest


def run_demo(tmp_path):
    return subprocess.run(
        [sys.executable, "-m", "worker.demo", "--data-dir", str(tmp_path / "data"),
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=300)


def stored(tmp_path):
    with sqlite3.connect(tmp_path / "data" / "gpdmp.sqlite3") as db:
        prims = db.execute("SELECT task, source FROM primitives ORDER BY id").fetchall()
        versions = db.execute("SELECT count(*) FROM model_versions").fetchone()[0]
    return prims, versions


def test_main_job_learns_stores_and_is_idempotent(tmp_path):
    first = run_demo(tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "model v3" in first.stdout
    prims, versions = stored(tmp_path)
    assert [source for _, source in prims] == ["learned"] * 3
    assert [json.loads(task) for task, _ in prims] == [{"length": 0.37}, {"length": 0.34},
                                                       {"length": 0.33}]
    assert versions == 3
    assert sorted(p.name for p in (tmp_path / "out").glob("*.json")) == [
        "primitive_l33cm_seed0.json", "primitive_l34cm_seed0.json", "primitive_l37cm_seed0.json"]
    assert len(list((tmp_path / "out").glob("*.png"))) == 6

    again = run_demo(tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert stored(tmp_path) == (prims, versions)


def test_bad_arguments_fail_before_the_service_starts(tmp_path, capsys):
    from worker.demo import main

    for argv in (["--seed", "-1"], ["--max-rollouts", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--data-dir", str(tmp_path / "data"), "--out", str(tmp_path / "out")])
        assert exit_info.value.code == 2
        assert argv[0] in capsys.readouterr().err
    assert not (tmp_path / "data").exists()
