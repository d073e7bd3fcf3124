"""Batched evaluation with mujoco.rollout: exactness, perturbations, instability reports."""

import mujoco
import numpy as np
import pytest

from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
from gpdmp.environments.ball_in_cup.sim import perturb
from gpdmp.environments.ball_in_cup.sim.evaluate import Evaluator
from gpdmp.environments.ball_in_cup.sim.scene import CupSpec


@pytest.fixture(scope="module")
def batch():
    """The imitated demonstration plus 5 smooth variations of its weights."""
    dmp = imitate_demonstration()
    rng = np.random.default_rng(0)
    w = dmp.weights[None] + rng.normal(0, 30.0, (5, *dmp.weights.shape))
    return dmp.config, np.concatenate([dmp.weights[None], w])


@pytest.mark.parametrize("seed", [None, 5])
def test_batched_equals_sequential_exactly(env, batch, seed):
    config, weights = batch
    together = env.evaluate(config, weights, {"length": 0.37}, seed=seed, traces=True)
    for i in range(len(weights)):
        alone = env.evaluate(config, weights[i:i + 1], {"length": 0.37}, seed=seed, indices=[i],
                              traces=True)
        np.testing.assert_array_equal(alone.ball[0], together.ball[i])
        np.testing.assert_array_equal(alone.rim[0], together.rim[i])
        assert alone.returns[0] == together.returns[i]
        assert alone.successes[0] == together.successes[i]
    assert together.returns.shape == (6,) and together.ball.shape[1:] == (1501, 3)
    assert not together.unstable.any()


def test_single_thread_pool_gives_the_same_numbers(env, batch):
    config, weights = batch
    ev = Evaluator(nthread=1)
    try:
        one = ev.simulate(0.37, *env.controls(config, weights), seed=3, traces=True)
    finally:
        ev.close()
    two = env.evaluate(config, weights, {"length": 0.37}, seed=3, traces=True)
    np.testing.assert_array_equal(one.ball, two.ball)
    np.testing.assert_array_equal(one.returns, two.returns)


def test_perturbations_are_seeded_and_change_the_outcome(env, batch):
    config, weights = batch
    w = np.repeat(weights[:1], 4, axis=0)
    a = env.evaluate(config, w, {"length": 0.37}, seed=1, traces=True)
    b = env.evaluate(config, w, {"length": 0.37}, seed=1, traces=True)
    c = env.evaluate(config, w, {"length": 0.37}, seed=2, traces=True)
    unperturbed = env.evaluate(config, w[:1], {"length": 0.37}, traces=True)
    np.testing.assert_array_equal(a.ball, b.ball)
    assert not np.array_equal(a.ball, c.ball)
    assert len(set(a.returns.round(6))) > 1  # each rollout of the batch is perturbed differently
    assert not np.array_equal(a.ball[0], unperturbed.ball[0])


def test_perturbation_magnitudes_match_their_spec():
    p = perturb.S1
    d = perturb.draw(p, seed=0, indices=np.arange(200), n_steps=1501, dt=0.002)
    steady = d.pos[:, 100:]  # after the fade-in
    assert np.std(steady) == pytest.approx(p.tracking_std, rel=0.15)
    assert np.all(d.pos[:, 0] == 0) and np.all(d.vel[:, 0] == 0)  # no jump at t = 0
    # the velocity noise is the derivative of the position noise
    # (away from the end of the fade-in, where the window's 2nd derivative jumps and the
    # finite difference is off by h/2 times that jump)
    fd = np.gradient(d.pos[0, :, 0], 0.002)
    ok = np.r_[2:45, 56:1499]
    np.testing.assert_allclose(fd[ok], d.vel[0, ok, 0], atol=2e-3 * np.abs(fd).max())
    assert np.std(d.ball_offset[:, 0]) == pytest.approx(p.ball_offset_std, rel=0.2)
    assert np.all(d.ball_offset[:, 1] == 0)  # along y only; the height follows the string
    assert np.std(d.ball_vel) == pytest.approx(p.ball_velocity_std, rel=0.2)
    assert np.abs(d.length_delta).max() <= p.length_jitter
    assert np.std(d.length_delta) == pytest.approx(p.length_jitter / np.sqrt(3), rel=0.2)
    again = perturb.draw(p, seed=0, indices=np.array([7]), n_steps=1501, dt=0.002)
    np.testing.assert_array_equal(again.pos[0], d.pos[7])


def test_instability_is_reported_not_scored():
    """An absurdly stiff position gain diverges: MuJoCo resets the state; we flag it."""
    ev = Evaluator(CupSpec(0.37, kp=1e9, force_limit=1e12), nthread=1)
    try:
        pos = np.zeros((2, 300, 2))
        res = ev.simulate(0.37, pos, np.zeros_like(pos))
    finally:
        ev.close()
    assert res.unstable.all()
    assert "state reset" in res.reasons[0]
    assert res.warnings.get("mjWARN_BADQACC", 0) >= 1
    assert np.all(res.returns == 0) and not res.successes.any()
    assert ev.n_unstable == 2


def test_normal_rollouts_are_not_flagged(env, batch):
    config, weights = batch
    res = env.evaluate(config, weights, {"length": 0.45}, seed=0)
    assert not res.unstable.any() and res.warnings == {}
    assert np.all(res.max_stretch < 0.02)


def test_bad_control_shapes_are_rejected(env):
    with pytest.raises(ValueError, match=r"\[P, T, 2\]"):
        env.evaluator.simulate(0.37, np.zeros((1, 10, 3)), np.zeros((1, 10, 3)))


def test_indices_must_match_the_batch(env):
    pos = np.zeros((1, 10, 2))
    with pytest.raises(ValueError, match="indices"):
        env.evaluator.simulate(0.37, pos, pos, seed=0, indices=[0, 1, 2])


def test_no_model_is_compiled_on_the_hot_path(env, batch, monkeypatch):
    """Once a length has been simulated, further batches there (perturbed or not) reuse
    the compiled model and its jittered copies."""
    config, weights = batch
    env.evaluate(config, weights, {"length": 0.38}, seed=0)

    def compile_(*args, **kwargs):
        raise AssertionError("model compiled again")

    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", compile_)
    env.evaluate(config, weights, {"length": 0.38})
    env.evaluate(config, weights[:2], {"length": 0.38}, seed=1)


def test_results_do_not_depend_on_earlier_batches(env, batch):
    """The per-thread MjData serve every length: what they simulated before leaves no trace."""
    config, weights = batch
    env.evaluate(config, weights, {"length": 0.45}, seed=2)
    env.evaluate(config, weights, {"length": 0.31})
    used = env.evaluate(config, weights, {"length": 0.37}, seed=1, traces=True)
    fresh = Evaluator(nthread=2)
    try:
        new = fresh.simulate(0.37, *env.controls(config, weights), seed=1, traces=True)
    finally:
        fresh.close()
    np.testing.assert_array_equal(used.ball, new.ball)
