"""Learning one primitive with PoWER in the simulation, and the primitive JSON it writes."""

import json

import numpy as np
import pytest

from gpdmp.constants import N_VALIDITY
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration, load_demonstration
from gpdmp.environments.ball_in_cup.environment import (
    STREAMS,
    Validity,
    valid_interval,
)
from gpdmp.worker.learn import learn, load_primitive

L37 = {"length": 0.37}


def test_demonstration_is_500_hz_and_its_imitation_needs_rl(env_s1):
    """At S1, the level the demonstration was made for (at the wider calibrated cup the
    imitation already lands the ball: README, Results)."""
    env = env_s1
    t, pos = load_demonstration()
    assert np.allclose(np.diff(t), 0.002) and pos.shape == (t.size, 2)
    dmp = imitate_demonstration()
    assert dmp.weights.shape == (2, 55)
    res = env.evaluate(dmp.config, dmp.weights[None], L37)
    assert 0 < res.returns[0] < 0.9  # the ball gets above the rim ...
    assert not res.successes[0]      # ... but does not land: RL is needed


@pytest.mark.slow  # PoWER learns in MuJoCo
def test_short_learning_run_improves_the_return(env_s1):
    env = env_s1
    dmp = imitate_demonstration()
    before = env.evaluate(dmp.config, dmp.weights[None], L37).returns[0]
    learned = learn(env, dmp, L37, seed=0, max_rollouts=40)
    assert learned.reward > before + 0.2
    assert learned.rollouts <= 40
    assert learned.curve[0][0] == 1 and len(learned.curve) == learned.rollouts
    assert learned.success or not learned.converged  # converged implies an unperturbed success


@pytest.mark.slow  # PoWER learns in MuJoCo
def test_stop_test_uses_fresh_draws_and_costs_less_than_exploration(env_s1, monkeypatch):
    """Outside exploration (``STREAMS.exploration(seed)``) only the stop stream and one final
    unperturbed rollout are simulated; no stop-test draw is counted twice; ``check_rollouts`` counts
    exactly the rollouts a robot would run (a test ends at its first failure); and the
    stopping rule's budget holds: check_rollouts <= exploration + N_VALIDITY + 1."""
    env = env_s1
    evaluate = env.evaluate
    calls = []

    def recording(config, weights, task, *, seed=None, indices=None, **kwargs):
        assert task == L37  # the task dict reaches the environment as given
        res = evaluate(config, weights, task, seed=seed, indices=indices, **kwargs)
        if seed != STREAMS.exploration(3):
            idx = np.arange(len(weights)) if indices is None else np.asarray(indices)
            calls.append((seed, idx, res.successes.copy()))
        return res

    monkeypatch.setattr(env, "evaluate", recording)
    learned = learn(env, imitate_demonstration(), L37, seed=3, max_rollouts=150)
    assert learned.converged and learned.valid
    stop = [(idx, ok) for seed, idx, ok in calls if seed == STREAMS.stop_test(3)]
    assert {seed for seed, _, _ in calls} == {None, STREAMS.stop_test(3)}
    assert sum(seed is None for seed, _, _ in calls) == 1          # the final unperturbed rollout
    counted = []
    for idx, ok in stop:
        n = N_VALIDITY if ok.all() else int(np.argmin(ok)) + 1
        counted += list(idx[:n])
    assert len(counted) == len(set(counted))                      # every draw used once
    assert learned.check_rollouts == len(counted) + 1
    assert learned.stop_tests == len(stop) >= 1
    assert stop[-1][1].all()                                       # the last test passed
    assert learned.check_rollouts <= learned.rollouts + N_VALIDITY + 1
    assert learned.total_rollouts == learned.rollouts + learned.check_rollouts


@pytest.mark.slow  # PoWER learns in MuJoCo
def test_progress_reports_stop_test_rollouts_and_can_abort(env_s1):
    """The worker loop aborts learning by raising from the progress callback."""
    seen = []

    class Abort(Exception):
        pass

    def progress(record):
        seen.append(record)
        if record["rollouts"] >= 13:
            raise Abort

    with pytest.raises(Abort):
        learn(env_s1, imitate_demonstration(), {"length": 0.45}, seed=0, max_rollouts=100,
              progress=progress)
    assert [r["rollouts"] for r in seen] == [11, 12, 13]
    assert {"rollouts", "return", "best", "check_rollouts"} <= set(seen[-1])


def test_primitive_json_round_trip(env, tmp_path):
    dmp = imitate_demonstration()
    learned = learn(env, dmp, L37, seed=3, max_rollouts=12)
    path = tmp_path / "p.json"
    path.write_text(json.dumps(learned.to_dict("ball-in-cup")))
    d = json.loads(path.read_text())
    assert d["task"] == {"length": 0.37} and d["skill"] == "ball-in-cup"
    assert {"reward", "rollouts", "learning_curve", "dmp"} <= set(d)
    again = load_primitive(path)
    np.testing.assert_array_equal(again.weights, learned.weights)
    assert again.config == learned.config


def test_load_primitive_rejects_wrong_shapes(tmp_path):
    d = imitate_demonstration().to_dict()
    d["weights"]["y"] = d["weights"]["y"][:-1]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"dmp": d}))
    with pytest.raises(ValueError, match="shape"):
        load_primitive(path)


@pytest.mark.parametrize("value", ["1.5", True, None, [1.0]])
def test_load_primitive_rejects_weights_that_are_not_numbers(value, tmp_path):
    d = imitate_demonstration().to_dict()
    d["weights"]["z"][7] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="not a primitive"):
        load_primitive(path)


def test_cup_is_brought_to_rest_for_the_success_window(env):
    """After the DMP's duration the cup stops smoothly and is still during the last 10 %."""
    dmp = imitate_demonstration()
    pos, vel = env.controls(dmp.config, dmp.weights[None])
    n_dmp = dmp.config.n_steps
    assert pos.shape[1] == env.n_steps(dmp.config) == n_dmp + 300
    traj = dmp.rollout()
    np.testing.assert_array_equal(pos[0, :n_dmp], traj.pos)
    # continuous at the junction: the first hold step moves as the DMP was moving
    assert np.abs(pos[0, n_dmp] - pos[0, n_dmp - 1]).max() < np.abs(traj.vel[-1]).max() * 0.0021
    n_end = pos.shape[1] // 10
    assert np.abs(vel[0, -n_end:]).max() < 1e-3
    assert np.abs(np.diff(pos[0, -n_end:], axis=0)).max() < 1e-5


@pytest.mark.slow  # PoWER learns in MuJoCo
def test_learned_policy_is_valid_only_near_its_length(env):
    """Generalization matters at the default (calibrated) level, judged on held-out streams:
    the 0.37 m policy succeeds at 0.37 m and mostly fails 4 cm away on either side.

    At the faithful level F2 (a 9 cm cup) the learned policy succeeds on about 80-85 % of
    held-out draws at its own length (measured: 85 % of 20 for seed 4; 20 % at 0.33 m, 0 %
    at 0.41 m): the stopping rule's 10 consecutive successes admit such a policy with
    probability 0.85^10 = 0.2 per test, so it is not the 90 % the 21 cm cup gave."""
    learned = learn(env, imitate_demonstration(), L37, seed=4)
    assert learned.converged and learned.valid
    rates = {x: env.heldout_successes(learned.config, learned.weights, x, 2, 10).mean()
             for x in (0.33, 0.37, 0.41)}
    assert rates[0.37] >= 0.75
    assert rates[0.33] <= 0.3 and rates[0.41] <= 0.3


def test_heldout_streams_are_not_the_learners_streams(env):
    """Held-out draws differ from the stop test's and exploration's (stream numbers)."""
    dmp = imitate_demonstration()
    w = np.repeat(dmp.weights[None], 10, axis=0)
    runs = [env.evaluate(dmp.config, w, {"length": 0.40}, seed=s).returns
            for s in (STREAMS.heldout(0), STREAMS.stop_test(0), STREAMS.exploration(0))]
    assert not np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    ok = env.heldout_successes(dmp.config, dmp.weights, 0.40, 2, 10)
    assert ok.shape == (2, 10) and ok.dtype == bool
    np.testing.assert_array_equal(ok[0], env.evaluate(dmp.config, w, {"length": 0.40},
                                                       seed=STREAMS.heldout(0)).successes)


def test_valid_interval_extends_over_neighbours():
    verdicts = [Validity(x, ok, 10 if ok else 3, 0.9, ok)
                for x, ok in [(0.35, False), (0.36, True), (0.37, True), (0.38, True),
                              (0.39, False), (0.40, True)]]
    assert valid_interval(verdicts, 0.37) == (0.36, 0.38)
    assert valid_interval(verdicts, 0.40) == (0.40, 0.40)
    assert valid_interval(verdicts, 0.39) is None
