"""``gpdmp-worker run | submit | status | cancel``: bad input and an unreachable service end
with a message and a non-zero exit code before anything is queued or claimed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gpdmp.worker import jobs_cli
from gpdmp.worker.cli import main

NOWHERE = "http://127.0.0.1:9"  # the discard port: nothing listens there


@pytest.mark.parametrize("argv, message", [
    (["submit", "--service", NOWHERE], "give the task"),
    (["submit", "--service", NOWHERE, "--task", "length"], "NAME=NUMBER"),
    (["submit", "--service", NOWHERE, "--length", "0.4", "--task", "length=0.4"], "twice"),
    (["submit", "--service", NOWHERE, "--skill", "throw", "--task", "distance=inf"], "finite"),
    (["run", "--service", NOWHERE, "--environment", "x=gpdmp.constants:DEFAULT_SKILL",
      "--skill", "x"], "not an EnvironmentPlugin"),
    (["run", "--service", NOWHERE, "--environment", "x=gpdmp.worker.learn:check_seed",
      "--skill", "x"], "does not load"),  # a callable that raises
    (["run", "--service", NOWHERE, "--environment", "ball-in-cup"], "SKILL=module:attribute"),
    (["run", "--service", NOWHERE, "--environment", "x=nomodule:plugin", "--skill", "x",
      "--once"], "cannot load"),
    (["run", "--service", NOWHERE, "--skill", "juggling"], "no environment for skill"),
    (["run", "--service", NOWHERE, "--poll", "0"], "--poll must be a positive"),
    (["run", "--service", NOWHERE, "--heartbeat", "nan"], "--heartbeat must be a positive"),
])
def test_bad_input_exits_2_with_the_reason(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["status"], ["cancel", "3"],
                                  ["submit", "--length", "0.4"],
                                  ["run", "--once", "--retry-for", "0"]])
def test_unreachable_service_exits_1(argv, capsys):
    assert main([*argv, "--service", NOWHERE]) == 1
    assert f"the service at {NOWHERE} is unreachable" in capsys.readouterr().err


def test_unreachable_names_the_url_from_the_environment(monkeypatch, capsys):
    monkeypatch.setenv("GPDMP_SERVICE_URL", "http://127.0.0.1:7")
    assert main(["status"]) == 1
    assert "the service at http://127.0.0.1:7 is unreachable" in capsys.readouterr().err


class _Queue:
    """A service that queues the job, then the user presses Ctrl-C while it is followed."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit_job(self, task, **options):
        return {"id": 7, "skill": "ball-in-cup", "task": task, "init": options["init"]}

    def job(self, job_id):
        raise KeyboardInterrupt


def test_ctrl_c_in_submit_wait_stops_following_without_a_traceback(monkeypatch, capsys):
    monkeypatch.setattr(jobs_cli, "service_client", lambda args: _Queue())
    assert main(["submit", "--length", "0.4", "--wait"]) == jobs_cli.EXIT_INTERRUPTED == 130
    out, err = capsys.readouterr()
    assert "queued job 7" in out
    assert "stopped following job 7" in err and "gpdmp-worker cancel 7" in err
    assert "Traceback" not in err


@pytest.mark.slow  # a Python process: what a user's `gpdmp-worker status` imports
def test_status_does_not_import_scipy():
    """`status` is the queue at a glance: no numpy, scipy or MuJoCo behind it (scipy alone was
    4 s of its 6-11 s on a loaded machine)."""
    code = ("import sys; from gpdmp.worker.cli import main; "
            f"code = main(['status', '--service', '{NOWHERE}']); "
            "print(code, sorted(m for m in ('scipy', 'numpy', 'mujoco', 'sklearn') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.stdout.split(None, 1) == ["1", "[]\n"], done.stderr


def test_argparse_refuses_unknown_choices():
    with pytest.raises(SystemExit) as exc:
        main(["submit", "--length", "0.4", "--init", "guess"])
    assert exc.value.code == 2
