"""``gpdmp-worker campaign start | status | cancel``: bad input ends with one message and exit 2
before any request; against a real server (in this process) the service's 422 is exit 2 too, a
campaign is started, shown with its steps and cancelled; ``--wait``'s exit code by the status."""

from __future__ import annotations

import pytest

from gpdmp.worker import campaign_cli
from gpdmp.worker.cli import main

NOWHERE = "http://127.0.0.1:9"  # the discard port: nothing listens there


@pytest.mark.parametrize("argv, message", [
    (["--range", "length"], "NAME=LO:HI"),
    (["--range", "length=0.3"], "expected LO:HI"),
    (["--range", "length=0.3:x"], "--range length"),
    (["--range", "length=0.3:0.4", "--range", "length=0.3:0.4"], "given twice"),
    (["--range", "length=0.3:0.4", "--plan", "fixed"], "needs its tasks"),
    (["--range", "length=0.3:0.4", "--task", "length=0.35"], "--plan fixed only"),
])
def test_bad_input_exits_2_before_any_request(argv, message, capsys):
    assert main(["campaign", "start", "--service", NOWHERE, *argv]) == 2
    assert message in capsys.readouterr().err


def test_unreachable_service_exits_1(capsys):
    assert main(["campaign", "status", "--service", NOWHERE]) == 1
    assert "unreachable" in capsys.readouterr().err


def test_start_status_cancel_against_a_real_service(live_server, capsys):
    url = live_server()
    assert main(["campaign", "start", "--service", url, "--range", "length=0.1:0.4"]) == 2
    assert "outside the skill's limits" in capsys.readouterr().err
    assert main(["campaign", "start", "--service", url, "--range", "length=0.30:0.45",
                 "--plan", "fixed", "--task", "length=0.37", "--task", "length=0.34",
                 "--budget", "500", "--seed", "2"]) == 0
    assert "campaign 1 running: fixed" in capsys.readouterr().out
    assert main(["campaign", "status", "--service", url, "1"]) == 0
    shown = capsys.readouterr().out
    assert "campaign 1 running" in shown and "fixed plan task 1 of 2" in shown
    assert main(["campaign", "cancel", "--service", url, "1"]) == 0
    assert "campaign 1 cancelled, 0 rollouts" in capsys.readouterr().out
    assert main(["campaign", "status", "--service", url]) == 0
    assert "cancelled" in capsys.readouterr().out
    # a task of two parameters: --range once per parameter
    assert main(["campaign", "start", "--service", url, "--skill", "throw",
                 "--range", "distance=1.0:1.4", "--range", "height=0.0:0.3",
                 "--budget", "500"]) == 0
    assert "campaign 2 running: active" in capsys.readouterr().out
    assert main(["campaign", "status", "--service", url, "2"]) == 0
    shown = capsys.readouterr().out
    assert "distance" in shown and "height" in shown, shown
    assert main(["campaign", "cancel", "--service", url, "2"]) == 0


@pytest.mark.parametrize("status, code", [("done", 0), ("exhausted", 3), ("cancelled", 3),
                                          ("failed", 3)])
def test_wait_exit_code_by_status(status, code, capsys):
    campaign = {"id": 4, "status": status, "coverage": {"length": [0.3, 0.4]},
                "coverage_version": 5, "steps": [], "error": None,
                "rollouts": {"exploration": 1, "stop_test": 2, "validation": 3, "total": 6}}
    assert campaign_cli.report(campaign) == code
    assert f"campaign 4 {status}: coverage length [0.3, 0.4] (model v5)" in \
        capsys.readouterr().out
