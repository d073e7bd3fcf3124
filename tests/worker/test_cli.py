"""``gpdmp-worker learn`` / ``python -m gpdmp.worker learn``: bad input fails early and clearly."""

import json
import re
import subprocess
import sys

import pytest

from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
from gpdmp.environments.ball_in_cup.sim.evaluate import Evaluator
from gpdmp.worker.cli import _parser, main
from gpdmp.worker.learn import MAX_ROLLOUTS


@pytest.mark.parametrize("length", ["0", "-0.37", "nan", "12"])
def test_bad_length_exits_nonzero_with_message(length, capsys):
    assert main(["learn", "--length", length, "--init", "demonstration"]) == 2
    err = capsys.readouterr().err
    assert "length" in err and "error" in err


@pytest.mark.parametrize("argv, message", [
    (["--length", "0.15"], r"outside the limits \[0.2, 0.6\] m"),  # the skill's, not the scene's
    (["--task", "width=0.3"], "'width' is not a task parameter"),
    (["--length", "0.37", "--task", "length=0.37"], "given twice"),
    (["--length", "0.37", "--skill", "juggling"], "no environment for skill 'juggling'"),
    (["--length", "0.37", "--environment", "ball-in-cup=nomodule:plugin"], "cannot load"),
])
def test_bad_task_or_skill_exits_2_before_anything_runs(argv, message, capsys):
    assert main(["learn", "--init", "demonstration", *argv]) == 2
    assert re.search(message, capsys.readouterr().err)


def test_task_option_is_the_length_option(tmp_path):
    """``--task length=L`` and ``--length L`` are one task: the same rollouts, the same JSON."""
    outs = [tmp_path / "a.json", tmp_path / "b.json"]
    for task, out in zip((["--length", "0.37"], ["--task", "length=0.37"]), outs, strict=True):
        assert main(["learn", *task, "--init", "demonstration", "--max-rollouts", "12",
                     "--out", str(out), "--quiet"]) in (0, 3)
    assert outs[0].read_text() == outs[1].read_text()


@pytest.mark.parametrize("flag, value", [("--seed", "-1"), ("--max-rollouts", "0")])
def test_bad_seed_or_budget_exits_nonzero(flag, value, capsys):
    assert main(["learn", "--length", "0.37", "--init", "demonstration", flag, value]) == 2
    assert flag in capsys.readouterr().err


def test_cli_defaults_are_learns():
    """The CLI keeps its own copy of the cap (importing worker.learn would slow --help)."""
    args = _parser().parse_args(["learn", "--length", "0.37", "--init", "demonstration"])
    assert args.max_rollouts == MAX_ROLLOUTS and args.seed == 0


def test_unreadable_init_file(tmp_path, capsys):
    assert main(["learn", "--length", "0.37", "--init", str(tmp_path / "missing.json")]) == 2
    assert "cannot read init file" in capsys.readouterr().err
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{not json")
    assert main(["learn", "--length", "0.37", "--init", str(garbage)]) == 2
    assert "not JSON" in capsys.readouterr().err


def test_wrong_weight_shape(tmp_path, capsys):
    d = imitate_demonstration().to_dict()
    d["config"]["n_kernels"] = 40  # weights still have 55 entries per dim
    path = tmp_path / "p.json"
    path.write_text(json.dumps(d))
    assert main(["learn", "--length", "0.37", "--init", str(path)]) == 2
    assert "shape" in capsys.readouterr().err


def _primitive_file(tmp_path, **config):
    d = imitate_demonstration().to_dict()
    d["config"].update(config)
    if "dims" in config:
        d["weights"] = dict(zip(config["dims"], d["weights"].values(), strict=True))
    path = tmp_path / "init.json"
    path.write_text(json.dumps(d))
    return str(path)


@pytest.mark.parametrize("case, message", [
    ("out_is_a_directory", "is a directory"),
    ("out_in_a_missing_directory", "does not exist"),
    ("plot_is_a_file", "--plot"),
    ("dims", "dims must be"),
    ("dt", "must equal the sim timestep"),
    ("duration", "duration"),
])
def test_bad_input_is_rejected_before_any_simulation(case, message, tmp_path, monkeypatch,
                                                     capsys):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated despite bad input")

    monkeypatch.setattr(Evaluator, "simulate", no_simulation)
    (tmp_path / "file").write_text("")
    demo = ["--init", "demonstration"]
    argv = {
        "out_is_a_directory": lambda: [*demo, "--out", str(tmp_path)],
        "out_in_a_missing_directory": lambda: [*demo, "--out",
                                               str(tmp_path / "missing" / "p.json")],
        "plot_is_a_file": lambda: [*demo, "--plot", str(tmp_path / "file")],
        "dims": lambda: ["--init", _primitive_file(tmp_path, dims=["x", "z"])],
        "dt": lambda: ["--init", _primitive_file(tmp_path, dt=0.001)],
        "duration": lambda: ["--init", _primitive_file(tmp_path, duration=1e6)],
    }[case]()
    assert main(["learn", "--length", "0.37", *argv]) == 2
    err = capsys.readouterr().err
    assert "error" in err and message in err


@pytest.mark.slow  # a worker process that learns
def test_python_m_worker_learns_and_writes_the_primitive(tmp_path):
    out = tmp_path / "p.json"
    proc = subprocess.run(
        [sys.executable, "-m", "gpdmp.worker", "learn", "--length", "0.37",
         "--init", "demonstration", "--seed", "3", "--max-rollouts", "30",
         "--out", str(out), "--plot", str(tmp_path), "--quiet"],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 3), proc.stderr
    d = json.loads(out.read_text())
    assert d["task"] == {"length": 0.37}
    assert d["rollouts"] == len(d["learning_curve"]) <= 30
    assert (proc.returncode == 0) == d["converged"]
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "learning_curve_l37cm_seed3.png", "trajectories_l37cm_seed3.png"]


def test_progress_shows_rollouts_current_and_best_return(capsys):
    assert main(["learn", "--length", "0.37", "--init", "demonstration", "--seed", "3",
                 "--max-rollouts", "12"]) in (0, 3)
    captured = capsys.readouterr()
    assert re.search(r"1[12]/12 .*best=[01]\.\d{3}, current=[01]\.\d{3}", captured.err)
    assert '"learning_curve"' in captured.out  # no --out: the primitive JSON goes to stdout


def test_rollout_cap_exits_3_and_still_writes_the_primitive(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["learn", "--length", "0.37", "--init", "demonstration", "--max-rollouts", "1",
                 "--out", str(out), "--quiet"]) == 3
    d = json.loads(out.read_text())
    assert not d["converged"] and d["rollouts"] == 1
    assert "NOT converged" in capsys.readouterr().err


@pytest.mark.slow  # a worker process
def test_bad_input_in_a_subprocess_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "gpdmp.worker", "learn", "--length", "-1",
                           "--init", "demonstration"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "length" in proc.stderr


def test_init_from_a_primitive_file_written_by_out(tmp_path, capsys):
    """--out output is a valid --init: restarting at the same length is already a success."""
    first = tmp_path / "first.json"
    assert main(["learn", "--length", "0.37", "--init", "demonstration", "--seed", "3",
                 "--out", str(first), "--quiet"]) == 0
    second = tmp_path / "second.json"
    assert main(["learn", "--length", "0.37", "--init", str(first), "--seed", "1",
                 "--max-rollouts", "50", "--out", str(second), "--quiet"]) == 0
    d1, d2 = json.loads(first.read_text()), json.loads(second.read_text())
    assert d2["converged"] and d2["rollouts"] <= 50
    assert d2["dmp"]["config"] == d1["dmp"]["config"]
    assert "converged" in capsys.readouterr().err
