"""``gpdmp-worker run | submit | status | cancel``: bad input and an unreachable service end
with a message and a non-zero exit code before anything is queued or claimed."""

from __future__ import annotations

import pytest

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
    assert "unreachable" in capsys.readouterr().err


def test_argparse_refuses_unknown_choices():
    with pytest.raises(SystemExit) as exc:
        main(["submit", "--length", "0.4", "--init", "guess"])
    assert exc.value.code == 2
