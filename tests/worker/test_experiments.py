"""``gpdmp-worker experiment paper --quick``: the real pipeline end to end (service, MuJoCo),
checked for structure and basic sanity; plus the protocol helpers."""

import json

import pytest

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
    assert main(["experiment", "paper", "--outt", str(tmp_path)]) == 2  # argparse's own
    assert main(["experiment", "nope"]) == 2
    assert "no experiment 'nope' is installed" in capsys.readouterr().err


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
    assert (out / "results.md").read_text().count("| IV-") >= 10
    for row in rep["summary"]["rows"]:
        assert row["verdict"] in ("reproduced", "partly", "not") and row["paper"]


@pytest.mark.slow  # the paper's experiments, --quick (~2 min)
def test_quick_run_is_sane(quick):
    _, rep = quick
    for seed in rep["seeds"]:
        # The 0.37 m policy (the K = 1 model) is valid at 0.37 m on the held-out streams.
        k1 = seed["incremental"]["stages"][0]["state"]
        assert k1["K"] == 1 and k1["orders"] == [0, 0]
        sel = k1["models"]["selected"]
        at = sel["lengths"].index(0.37)
        assert sel["valid"][at] and sel["rates"][at] >= VALID_RATE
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
    for measured in k3["measured"]:
        assert measured == pytest.approx(k3["expected"])
