"""Learning one primitive with PoWER in the simulation, and the primitive JSON it writes."""

import json

import numpy as np
import pytest

from worker.learn import imitate_demonstration, learn, load_demonstration, load_primitive
from worker.task import VALIDITY_SEED, Validity, valid_interval


def test_demonstration_is_500_hz_and_its_imitation_needs_rl(task):
    t, pos = load_demonstration()
    assert np.allclose(np.diff(t), 0.002) and pos.shape == (t.size, 2)
    dmp = imitate_demonstration()
    assert dmp.weights.shape == (2, 55)
    res = task.evaluate(dmp.config, dmp.weights[None], 0.37)
    assert 0 < res.returns[0] < 0.9  # the ball gets above the rim ...
    assert not res.successes[0]      # ... but does not land: RL is needed


def test_short_learning_run_improves_the_return(task):
    dmp = imitate_demonstration()
    before = task.evaluate(dmp.config, dmp.weights[None], 0.37).returns[0]
    learned = learn(task, dmp, 0.37, seed=0, max_rollouts=40)
    assert learned.reward > before + 0.2
    assert learned.rollouts <= 40
    assert learned.curve[0][0] == 1 and len(learned.curve) == learned.rollouts
    assert learned.success or not learned.converged  # converged implies a nominal success


def test_stop_test_and_final_verdict_simulate_each_policy_once(task, monkeypatch):
    """Outside exploration (stream ``seed``) no policy is simulated twice, and
    ``check_rollouts`` counts exactly the rollouts spent there."""
    evaluate = task.evaluate
    checks = []

    def recording(config, weights, length, *, seed=None, **kwargs):
        if seed != 3:
            checks.append((seed, np.asarray(weights)[0].tobytes(), len(weights)))
        return evaluate(config, weights, length, seed=seed, **kwargs)

    monkeypatch.setattr(task, "evaluate", recording)
    learned = learn(task, imitate_demonstration(), 0.37, seed=3, max_rollouts=60)
    assert learned.converged
    keys = [(seed, w) for seed, w, _ in checks]
    assert len(keys) == len(set(keys))
    assert learned.check_rollouts == sum(n for _, _, n in checks)
    assert {seed for seed, _, _ in checks} == {None, VALIDITY_SEED}


def test_primitive_json_round_trip(task, tmp_path):
    dmp = imitate_demonstration()
    learned = learn(task, dmp, 0.37, seed=3, max_rollouts=12)
    path = tmp_path / "p.json"
    path.write_text(json.dumps(learned.to_dict()))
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


def test_cup_is_brought_to_rest_for_the_success_window(task):
    """After the DMP's duration the cup stops smoothly and is still during the last 10 %."""
    dmp = imitate_demonstration()
    pos, vel = task.controls(dmp.config, dmp.weights[None])
    n_dmp = dmp.config.n_steps
    assert pos.shape[1] == task.n_steps(dmp.config) == n_dmp + 300
    traj = dmp.rollout()
    np.testing.assert_array_equal(pos[0, :n_dmp], traj.pos)
    # continuous at the junction: the first hold step moves as the DMP was moving
    assert np.abs(pos[0, n_dmp] - pos[0, n_dmp - 1]).max() < np.abs(traj.vel[-1]).max() * 0.0021
    n_end = pos.shape[1] // 10
    assert np.abs(vel[0, -n_end:]).max() < 1e-3
    assert np.abs(np.diff(pos[0, -n_end:], axis=0)).max() < 1e-5


def test_learned_policy_is_valid_only_near_its_length(task):
    """The issue's difficulty requirement, on one seed: valid at 0.37, not at 0.33 / 0.41."""
    learned = learn(task, imitate_demonstration(), 0.37, seed=4)
    assert learned.converged and learned.valid
    verdicts = task.validity_range(learned.config, learned.weights, [0.33, 0.37, 0.41])
    assert [v.valid for v in verdicts] == [False, True, False]
    assert valid_interval(verdicts, 0.37) == (0.37, 0.37)
    assert valid_interval(verdicts, 0.33) is None


def test_valid_interval_extends_over_neighbours():
    verdicts = [Validity(x, ok, 10 if ok else 3, 0.9, ok)
                for x, ok in [(0.35, False), (0.36, True), (0.37, True), (0.38, True),
                              (0.39, False), (0.40, True)]]
    assert valid_interval(verdicts, 0.37) == (0.36, 0.38)
    assert valid_interval(verdicts, 0.40) == (0.40, 0.40)
    assert valid_interval(verdicts, 0.39) is None
