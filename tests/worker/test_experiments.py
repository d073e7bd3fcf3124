"""``gpdmp-worker experiment paper --quick``: the real pipeline end to end (service, MuJoCo),
checked for structure and basic sanity; plus the protocol helpers."""

import json

import pytest

from gpdmp.environments.ball_in_cup.experiments import protocol
from gpdmp.environments.ball_in_cup.experiments.cli import _seed_list
from gpdmp.environments.ball_in_cup.experiments.common import (
    VALID_RATE,
    grid,
    range_stats,
    valid_range,
)
from gpdmp.environments.ball_in_cup.experiments.report import PAPER_FIGURES
from gpdmp.worker.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def test_valid_range_is_the_contiguous_run():
    res = {"lengths": grid(0.30, 0.36, 0.01),
           "valid": [False, True, True, False, True, True, True]}
    assert res["lengths"] == [0.30, 0.31, 0.32, 0.33, 0.34, 0.35, 0.36]
    assert valid_range(res) == [0.34, 0.36]
    assert valid_range(res, 0.31) == [0.31, 0.32]
    assert valid_range(res, 0.33) is None
    st = range_stats([[0.34, 0.36], None, [0.35, 0.38]])
    assert st["none"] == 1 and st["lo"]["median"] == pytest.approx(0.345)


def test_bad_arguments_exit_2_before_simulating(tmp_path, capsys):
    assert main(["experiment", "paper", "--out", str(tmp_path), "--level", "nope"]) == 2
    assert main(["experiment", "paper", "--out", str(tmp_path), "--seeds", "1"]) == 2
    assert "error" in capsys.readouterr().err
    for bad in ("8-3", "a", "-1", "0-5000", "1,,2"):
        assert main(["experiment", "paper", "--out", str(tmp_path), "--seeds", bad]) == 2
        assert "seeds must be a list of seeds or ranges" in capsys.readouterr().err
    assert main(["experiment", "paper", "--outt", str(tmp_path)]) == 2  # argparse's own
    assert main(["experiment", "nope"]) == 2
    assert "no experiment 'nope' is installed" in capsys.readouterr().err


def test_seed_lists_and_ranges():
    assert _seed_list("8-11") == (8, 9, 10, 11)
    assert _seed_list("3,0-1, 7") == (0, 1, 3, 7)


def test_a_missing_extra_is_named_in_one_line(monkeypatch, tmp_path, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "uvicorn" else real(name, *a))
    assert main(["experiment", "paper", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "uvicorn is not installed" in err and "gpdmp[experiments]" in err
    assert main(["experiment", "throw", "--quick", "--out", str(tmp_path)]) == 2
    assert "experiment throw" in capsys.readouterr().err


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["experiment", "paper", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "report.json").read_text())


@pytest.mark.slow  # the paper's experiments, --quick (~2 min)
def test_quick_run_writes_report_and_pngs(quick):
    out, rep = quick
    for name in PAPER_FIGURES.values():
        assert (out / name).read_bytes()[:8] == PNG
    assert sorted(rep["figures"]) == sorted(PAPER_FIGURES.values())
    assert rep["settings"]["quick"] and rep["settings"]["level"]["name"]
    assert {"mujoco", "numpy"} <= set(rep["versions"]) and rep["total_wall_s"] > 0
    assert [s["seed"] for s in rep["seeds"]] == [0, 1]
    assert [s["seed"] for s in rep["headline_seeds"]] == [2]  # headline-only seeds
    assert (out / "results.md").read_text().count("| IV-") >= 10
    # Every registered claim has one row, judged by its rule in the protocol's words.
    rows = {row["id"]: row for row in rep["summary"]["rows"]}
    assert set(rows) == {c["id"] for c in protocol.load()["claims"]}
    for row in rows.values():
        assert row["paper"] and row["why"]
        rule = protocol.claim(row["id"])["rule"]
        allowed = {"premise": {"met", "not met"}, "not_testable": {"not testable here"}}.get(
            rule, {"reproduced", "partly", "not reproduced"})
        assert row["verdict"] in allowed, (row["id"], row["verdict"])
    head = rows["IV-C.040"]
    assert head["n"] == 3 and head["ci95"][0] <= head["ratio"] <= head["ci95"][1]
    assert head["wins"] + head["losses"] + head["ties"] == 3
    # The protocol is recorded: path, sha256 of the file as it is, the commit that added it.
    rec = rep["protocol"]
    assert rec["path"].endswith("protocol.json") and rec["name"] == protocol.load()["name"]
    import hashlib
    assert rec["sha256"] == hashlib.sha256(protocol.PATH.read_bytes()).hexdigest()


def test_premise_at_the_default_level(quick):
    """The paper's premise on held-out draws at the default level: the imitated demonstration
    misses at 0.37 m (<= 10 % of 200 draws) and learning it takes more than PoWER's 11-rollout
    floor (median over the run's seeds)."""
    _, rep = quick
    im = rep["imitation_037"]
    assert im["draws"] == 200 and im["successes"] <= 20
    x037 = [s["learning"]["0.37"]["exploration_rollouts"]
            for s in rep["seeds"] + rep["headline_seeds"]]
    assert sorted(x037)[len(x037) // 2] > 11
    assert rep["summary"]["rows"][0]["id"] == "premise"


@pytest.mark.slow  # the paper's experiments, --quick (~2 min)
def test_quick_run_is_sane(quick):
    _, rep = quick
    for seed in rep["seeds"]:
        # RL did the work at 0.37 m: the learned policy (the K = 1 model) succeeds on most
        # held-out draws there, where the imitation succeeds on at most 10 % (the premise).
        k1 = seed["incremental"]["stages"][0]["state"]
        assert k1["K"] == 1 and k1["orders"] == [0, 0]
        sel = k1["models"]["selected"]
        assert sel["rates"][sel["lengths"].index(0.37)] >= 0.5
        # Every learning run counts exploration and stop-test rollouts, and their sum.
        runs = list(seed["learning"].values()) + [
            r for t in seed["speedup"]["targets"].values() for r in t.values()]
        for r in runs:
            if isinstance(r, dict):
                assert r["total_rollouts"] == r["exploration_rollouts"] + r["stop_test_rollouts"]
                assert r["exploration_rollouts"] >= 11
                assert r["converged"] or r["exploration_rollouts"] == rep["settings"]["cap"]
        # The databases the selection experiment judged: 0.37, 0.34, 0.33 (+ 0.40).
        inc = seed["selection"]["incremental"]
        assert sorted(inc["db_lengths"])[:3] == [0.33, 0.34, 0.37]
        assert len(inc["orders"]) == 2 and "modified_bic_replicates" in inc["chosen"]
        ext = seed["extrapolation"]["models"]
        assert {"order_4", "selected", "lwr"} <= set(ext)
        assert all(len(m["peak_acceleration"]) == 2 for m in ext.values())
    k3 = rep["summary"]["k3_linear_cost"]
    assert VALID_RATE == protocol.load()["experiment"]["valid_rate"]
    for measured in k3["measured"]:
        assert measured == pytest.approx(k3["expected"])
