"""``gpdmp-worker validate``: measured in the real simulation, posted to a real server."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from gpdmp import streams
from gpdmp.constants import MAX_SEED
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
from gpdmp.environments.ball_in_cup.environment import STREAMS
from gpdmp.worker.cli import main
from gpdmp.worker.client import ServiceClient
from gpdmp.worker.tasks import parse_values

HELD_OUT_SEED = STREAMS.heldout(0)  # validate's default stream


def parse_lengths(text: str) -> list[float]:
    return parse_values(text, "--lengths")


def test_held_out_stream_is_no_learning_stream():
    assert streams.split(HELD_OUT_SEED) == (streams.Purpose.HELDOUT, 0)
    learning = {streams.split(f(s))[0] for f in (STREAMS.exploration, STREAMS.stop_test)
                for s in (0, 1, MAX_SEED - 1)}
    assert learning == {streams.Purpose.EXPLORATION, streams.Purpose.STOP_TEST}


def test_parse_lengths():
    assert parse_lengths("0.30:0.45:0.01") == [round(0.30 + 0.01 * i, 6) for i in range(16)]
    assert parse_lengths("0.30:0.45:0.01")[3] == 0.33
    assert parse_lengths("0.37") == [0.37]
    assert parse_lengths("0.33,0.40") == [0.33, 0.40]
    for bad in ("0.4:0.3:0.01", "0.3:0.4:0", "0.3:0.4", "a", "0.3,0.3", "0.3:0.4:-1",
                "0:1000:0.0001", "nan"):
        with pytest.raises(ValueError, match="--lengths"):
            parse_lengths(bad)


@pytest.mark.parametrize("args, message", [
    (["--lengths", "0.4:0.3:0.01"], "--lengths"),
    (["--lengths", "5"], "--lengths"),
    (["--trials", "0"], "--trials"),
    (["--seed", "-1"], "--seed"),
])
def test_bad_input_exits_2_before_anything_runs(args, message, capsys):
    # No server listens at this address: bad input is caught before any request.
    assert main(["validate", "--service", "http://127.0.0.1:9", *args]) == 2
    assert message in capsys.readouterr().err


def test_measures_in_the_simulation_and_posts_against_the_version(live_server, env, capsys):
    url = live_server()
    demonstration = imitate_demonstration()
    with ServiceClient(url) as client:
        client.post_primitive("ball-in-cup", {"length": 0.37}, demonstration)
        client.post_primitive("ball-in-cup", {"length": 0.40}, demonstration)
    # Version 1 (one primitive), tested after version 2 exists: --version pins it.
    args = ["validate", "--service", url, "--version", "1", "--lengths", "0.36:0.38:0.01",
            "--trials", "4", "--quiet"]
    assert main(args) == 0
    assert "stored validity evaluation 1 of model v1" in capsys.readouterr().out

    items = httpx.get(f"{url}/model/validity").json()["items"]
    assert len(items) == 1
    stored = items[0]
    assert (stored["version"], stored["method"], stored["seed"]) == (1, "model", HELD_OUT_SEED)
    assert [r["task"]["length"] for r in stored["results"]] == [0.36, 0.37, 0.38]
    for result in stored["results"]:  # the same rollouts, run here directly
        length = result["task"]["length"]
        pred = httpx.get(f"{url}/predict", params={"length": length, "version": 1}).json()
        weights = np.repeat(np.array([[pred["weights"]["y"], pred["weights"]["z"]]]), 4, axis=0)
        outcome = env.evaluate(demonstration.config, weights, {"length": length},
                               seed=HELD_OUT_SEED, indices=np.arange(4))
        assert result["trials"] == 4
        assert result["successes"] == int(outcome.successes.sum())
        assert result["mean_return"] == pytest.approx(float(outcome.returns.mean()))
        assert result["valid"] == (result["successes"] == 4)


def test_unknown_version_exits_2_with_the_service_message(live_server, capsys):
    url = live_server()
    assert main(["validate", "--service", url, "--version", "3", "--quiet"]) == 2
    assert "model version 3" in capsys.readouterr().err


def test_an_unsafe_prediction_is_stored_not_run_and_not_valid(live_server, capsys):
    """The steep database's model predicts a policy outside ball-in-cup's limits at 0.45 m:
    validate does not run it, stores it as not run (trials 0, unsafe) and says so; the safe
    tasks are measured as usual."""
    from tests.service.conftest import UNSAFE_AT, UNSAFE_DATABASE, steep_weights

    url = live_server()
    for length in UNSAFE_DATABASE:
        body = {"task": {"length": length}, "weights": steep_weights(length), "source": "learned"}
        assert httpx.post(f"{url}/primitives", json=body).status_code == 201
    args = ["validate", "--service", url, "--lengths", f"0.37,{UNSAFE_AT}", "--trials", "3",
            "--quiet"]
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert f"length = {UNSAFE_AT:g}: not run: the predicted policy is outside" in err
    assert "not run (unsafe), not valid" in out
    (stored,) = httpx.get(f"{url}/model/validity").json()["items"]
    safe, unsafe = stored["results"]
    assert safe["task"] == {"length": 0.37} and safe["trials"] == 3 and safe["unsafe"] is None
    assert unsafe["task"] == {"length": UNSAFE_AT} and (unsafe["trials"], unsafe["valid"]) == (
        0, False)
    assert "outside the robot's limits" in unsafe["unsafe"]
