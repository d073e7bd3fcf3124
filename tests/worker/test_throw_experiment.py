"""``gpdmp-worker experiment throw --quick``: the real pipeline end to end (a local service,
MuJoCo, the three methods over the grid), its files and their consistency."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpdmp.environments.throw.experiment import DISTANCES, HEIGHTS, METHODS
from gpdmp.environments.throw.verdict import VALID_RATE
from gpdmp.worker.cli import main


def test_bad_arguments_exit_2_before_simulating(tmp_path, capsys):
    assert main(["experiment", "throw", "--out", str(tmp_path), "--seeds", "0"]) == 2
    assert "--seeds must be in [1, 32]" in capsys.readouterr().err
    assert main(["experiment", "throw", "--outt", str(tmp_path)]) == 2  # argparse's own
    assert not (tmp_path / "report.json").exists()


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("throw")
    assert main(["experiment", "throw", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "report.json").read_text())


def test_quick_run_writes_report_tables_and_heat_maps(quick):
    out, report = quick
    assert (out / "results.md").read_text().startswith("# Throw")
    assert report["figures"] == ["heatmap.png", "heatmap_seed0.png"]
    for name in report["figures"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert report["settings"]["quick"] and report["versions"]["mujoco"]


def test_quick_run_is_consistent(quick):
    _, report = quick
    (seed,) = report["seeds"]
    assert [r["task"] for r in seed["learning"]][0] == {"distance": 1.2, "height": 0.15}
    assert seed["learning"][0]["init"] == "demonstration"
    assert {r["init"] for r in seed["learning"][1:]} == {"model"}
    stored = sum(r["stored"] for r in seed["learning"])
    assert seed["model"]["n_primitives"] == stored
    summary = report["summary"]
    for method in METHODS:
        rates = np.asarray(seed["rates"][method])
        assert rates.shape == (len(HEIGHTS), len(DISTANCES))
        assert np.all((rates >= 0) & (rates <= 1))
        # Rates are successes out of streams x draws rollouts per cell.
        n = report["settings"]["streams"] * report["settings"]["draws"]
        np.testing.assert_allclose(rates * n, np.round(rates * n), atol=1e-9)
        assert summary["scores"][method] == [pytest.approx(rates.mean())]
        assert summary["valid_cells"][method] == [int((rates >= VALID_RATE).sum())]
    assert set(summary["verdicts"]) == {"lwr", "nearest"}
    assert set(summary["verdicts"].values()) <= {"better", "worse", "no clear difference"}
