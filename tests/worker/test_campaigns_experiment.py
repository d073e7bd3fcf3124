"""``gpdmp-worker experiment campaigns``: the protocol's plans, the statistics, and one tiny
run of every plan in MuJoCo (seconds) whose rollouts must add up and whose report is written."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gpdmp.campaign import decided
from gpdmp.environments.ball_in_cup.experiments import campaigns as exp
from gpdmp.environments.ball_in_cup.experiments import campaigns_report as rep
from gpdmp.worker.cli import main


def test_fixed_plan_is_the_protocols_sequence():
    settings = exp.Settings.make()
    listed = exp.load_protocol()["plan_tasks"]["fixed"].split(": ")[-1]
    assert [t["length"] for t in exp.fixed_tasks(settings)] == [float(x) for x in
                                                                 listed.split(", ")]
    grid = exp.plan_tasks("grid", settings)
    assert [t["length"] for t in grid] == [0.30, 0.33, 0.36, 0.39, 0.42, 0.45]


def test_the_protocol_is_campaigns_2_with_the_shipped_validation():
    settings = exp.Settings.make()
    assert exp.load_protocol()["name"] == "campaigns-2"
    assert settings.curtail and settings.safety and settings.thresholds == (0.9, 0.7)
    assert (settings.seeds, settings.budget, settings.draws) == (tuple(range(8)), 1200, 20)


def test_coverage_per_trial_integrates_the_latest_validation():
    # fraction 0 until 100, 0.5 from 100 to 300, then 1 held to the budget 400
    curve = [[100, 0.5, 1.0], [300, 1.0, 1.0], [500, 0.0, 0.0]]
    assert exp.coverage_per_trial(curve, 1, 400) == pytest.approx((0.5 * 200 + 100) / 400)
    assert exp.coverage_per_trial(curve, 2, 400) == pytest.approx(300 / 400)
    assert exp.coverage_per_trial([], 1, 400) == 0.0


def test_ratios_and_verdict_words():
    covered = lambda t, total=1200: {"trials_to_cover": {"0.9": t}, "rollouts": {"total": total}}  # noqa: E731
    a = [covered(300), covered(None), covered(200), covered(None)]
    b = [covered(600), covered(500), covered(None, 1250), covered(None)]
    assert rep.trial_ratios(a, b, "0.9") == [0.5, float("inf"), 200 / 1250, None]
    assert rep.goal_verdict([0.5] * 8)["verdict"] == "met"
    assert rep.goal_verdict([0.9] * 8)["verdict"] == "partly"      # clearly fewer, not 30 %
    assert rep.goal_verdict([0.5, 0.6, 2.0, 3.0, 0.4, 5.0])["verdict"] == "not met"
    assert rep.goal_verdict([0.5, None, None, None, None, 0.5, 0.5])["verdict"] == "not testable"
    stats = rep.median_ci([1.0, float("inf"), float("inf")])
    assert stats["median"] == float("inf") and not np.isnan(stats["ci95"]).any()
    assert rep.coverage_verdict([0.5] * 8, [0.25] * 8)["verdict"] == "more coverage per trial"


def test_bad_arguments_and_a_missing_extra_exit_2(monkeypatch, tmp_path, capsys):
    import importlib.util

    assert main(["experiment", "campaigns", "--out", str(tmp_path), "--seeds", "x"]) == 2
    assert "seeds must be" in capsys.readouterr().err
    assert main(["experiment", "campaigns", "--out", str(tmp_path), "--workers", "0"]) == 2
    assert "--workers must be in [1, 16]" in capsys.readouterr().err
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "mujoco" else real(name, *a))
    assert main(["experiment", "campaigns", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "experiment campaigns" in err and "gpdmp[experiments]" in err
    assert not (tmp_path / "campaigns.json").exists()


def test_tiny_run_adds_up_and_writes_the_report(tmp_path):
    settings = dataclasses.replace(exp.Settings.make(quick=True), seeds=(0,), budget=60,
                                   cap=20, n_candidates=3, draws=4)
    lines: list[str] = []
    doc = exp.run(settings, tmp_path, progress=lines.append)
    assert {r["plan"] for r in doc["runs"]} == {"fixed", "grid", "random", "active"}
    for r in doc["runs"]:
        kinds = r["rollouts"]
        assert kinds["total"] == kinds["exploration"] + kinds["stop_test"] + kinds["validation"]
        assert kinds["total"] >= settings.budget or r["status"] == "plan ended"
        for kind in ("exploration", "stop_test", "validation"):
            assert sum(s["rollouts"].get(kind, 0) for s in r["steps"]) == kinds[kind]
        validations = [s for s in r["steps"] if s["kind"] == "validate"]
        # curtailed: each candidate's trials stop where its decision at both thresholds is
        # fixed (at most the 4 draws); an unsafe candidate is not run (0 trials)
        assert kinds["validation"] == sum(sum(v["trials"]) for v in validations)
        for v in validations:
            for succ, trials in zip(v["successes"], v["trials"], strict=True):
                assert 0 <= succ <= trials <= 4
                assert trials in (0, 4) or decided(succ, trials, 4, settings.thresholds)
            assert sum(t == 0 for t in v["trials"]) == len(v["unsafe"])
        # a validation judges a version no earlier validation judged
        assert [v["version"] for v in validations] == sorted({v["version"] for v in validations})
        for s in r["steps"]:
            assert s["kind"] == "validate" or 0.30 <= s["task"]["length"] <= 0.45
        assert r["steps"][-1]["total_rollouts"] == kinds["total"]
    # a line per step and one per finished campaign
    assert len(lines) == sum(len(r["steps"]) for r in doc["runs"]) + 4
    assert "rollouts" in lines[0] and "coverage" in lines[0]
    assert lines[-1].startswith("campaigns: 4/4 campaigns done")
    assert not (tmp_path / "campaigns.partial.jsonl").exists()
    saved = json.loads((tmp_path / "campaigns.json").read_text())
    assert saved["summary"]["plans"].keys() == {"fixed", "grid", "random", "active"}
    assert (tmp_path / "results.md").read_text().startswith("# Campaigns")
    assert (tmp_path / "coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
