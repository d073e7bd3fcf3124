"""The safety gate's core (gpdmp.safety): peaks of a DMP rollout, the limits, the paper's Fig. 7
case; and PoWER's admissible samples (gpdmp.power)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpdmp import assets
from gpdmp.dmp import DMPConfig, imitate, integrate
from gpdmp.model import PolynomialModel
from gpdmp.power import PowerConfig, power
from gpdmp.safety import RobotLimits, peaks, within_limits

SKILL = json.loads(assets.path("skills", "ball-in-cup.json").read_text())
LIMITS = RobotLimits.from_dict(SKILL["safety"], SKILL["dmp"]["dims"])
DATABASE = np.array([0.30, 0.33, 0.37, 0.40])  # four primitives, as in the paper's Fig. 7


def _demonstration():
    data = np.loadtxt(assets.path("demonstration.csv"), delimiter=",", skiprows=1)
    return imitate(data[:, 0], data[:, 1:3], dims=("y", "z"), n_kernels=55, dt=0.002)


def _steep(length: float) -> np.ndarray:
    """The demonstration's weights scaled by 1 + 10 (l - 0.37) (tests/service/conftest.py)."""
    return _demonstration().weights * (1.0 + 10.0 * (length - 0.37))


def test_peaks_are_those_of_the_step_by_step_integration():
    dmp = _demonstration()
    rng = np.random.default_rng(0)
    batch = dmp.weights[None] + rng.normal(scale=20.0, size=(3, *dmp.weights.shape))
    found = peaks(dmp.config, batch)
    for p in range(3):
        ref = integrate(dmp.config, batch[p])   # the reference integrator, no shared code path
        jerk = np.diff(ref.acc, axis=0) / dmp.config.dt
        np.testing.assert_allclose(found.velocity[p], np.abs(ref.vel).max(axis=0), rtol=1e-9)
        np.testing.assert_allclose(found.acceleration[p], np.abs(ref.acc).max(axis=0),
                                   rtol=1e-9)
        np.testing.assert_allclose(found.jerk[p], np.abs(jerk).max(axis=0), rtol=1e-7)
        np.testing.assert_allclose(found.low[p], ref.pos.min(axis=0), atol=1e-12)
        np.testing.assert_allclose(found.high[p], ref.pos.max(axis=0), atol=1e-12)
    # One weight set [D, N] is P = 1.
    np.testing.assert_array_equal(peaks(dmp.config, batch[0]).velocity, found.velocity[:1])


def test_the_demonstration_is_within_the_skills_limits_with_its_stated_margins():
    dmp = _demonstration()
    found = peaks(dmp.config, dmp.weights)
    assert found.within(LIMITS)[0] and found.violations(LIMITS) == []
    # The jerk limit is 3 times the demonstration's peak rounded up; the box 0.2 m around it.
    assert 2.5 < LIMITS.jerk.max() / found.jerk.max() < 3.5
    np.testing.assert_allclose(found.low[0] - LIMITS.workspace[:, 0], 0.2, atol=0.01)
    np.testing.assert_allclose(LIMITS.workspace[:, 1] - found.high[0], 0.2, atol=0.01)


def test_each_limit_is_checked_on_its_own_axis():
    dmp = _demonstration()
    found = peaks(dmp.config, dmp.weights)
    for name in ("velocity", "acceleration", "jerk"):
        for d, axis in enumerate(LIMITS.dims):
            tight = LIMITS.to_dict()
            tight[name][axis] = float(getattr(found, name)[0, d]) * 0.99
            limits = RobotLimits.from_dict(tight, LIMITS.dims)
            assert not found.within(limits)[0]
            (line,) = found.violations(limits)
            assert line.startswith(f"peak {name} of {axis}")
    box = LIMITS.to_dict()
    box["workspace"]["z"] = [float(found.low[0, 1]) + 0.01, 1.0]
    limits = RobotLimits.from_dict(box, LIMITS.dims)
    assert found.violations(limits) == [
        f"z spans [{found.low[0, 1]:.4g}, {found.high[0, 1]:.4g}] m, outside the workspace "
        f"[{found.low[0, 1] + 0.01:.4g}, 1] m"]


def test_the_set_within_the_limits_is_convex():
    """Every peak is a max of |affine| in the weights: a convex combination of safe policies is
    safe (what keeps PoWER's mean inside, gpdmp.power)."""
    dmp = _demonstration()
    rng = np.random.default_rng(3)
    batch = dmp.weights[None] + rng.normal(scale=2500.0, size=(400, *dmp.weights.shape))
    safe = batch[within_limits(dmp.config, batch, LIMITS)]
    assert 20 < len(safe) < 380  # both kinds drawn
    mix = rng.dirichlet(np.ones(len(safe)), size=50) @ safe.reshape(len(safe), -1)
    assert within_limits(dmp.config, mix.reshape(50, *dmp.weights.shape), LIMITS).all()


def test_non_finite_rollouts_are_never_within():
    config = DMPConfig(dims=("y", "z"), duration=1.0, start=(0, 0), goal=(0.1, 0.1),
                       n_kernels=5)
    weights = np.full((2, 2, 5), 1e308)
    weights[1] = np.nan
    found = peaks(config, weights)
    assert np.isinf(found.velocity[1]).all() and not found.within(LIMITS).any()


def test_limits_refuse_what_does_not_fit():
    good = LIMITS.to_dict()
    with pytest.raises(ValueError, match="exactly the axes"):
        RobotLimits.from_dict(good, ("y",))
    for name, value in (("velocity", {"y": 0.0, "z": 1.0}), ("jerk", {"y": np.inf, "z": 1.0}),
                        ("workspace", {"y": [1.0, 0.0], "z": [0.0, 1.0]})):
        with pytest.raises(ValueError, match=name):
            RobotLimits.from_dict({**good, name: value}, LIMITS.dims)
    with pytest.raises(ValueError, match="limits of axes"):
        peaks(DMPConfig(dims=("x",), duration=1.0, start=(0,), goal=(1,), n_kernels=5),
              np.zeros((1, 5))).within(LIMITS)


def test_fig7_extrapolation_at_045():
    """The paper's Fig. 7: four primitives, a model extrapolated to 0.45 m. On primitives whose
    swing grows with the length (safe at every stored length), the orders the service can
    select with K = 4 (J < K: 1-3) extrapolate the trend beyond the speed limit; order 4, which
    the paper shows, is not determined by K = 4 and lstsq's minimum-norm solution shrinks the
    weights and stays within the limits here, as in the reproduction (benchmarks/results/paper:
    within the limits in 8 of 8 seeds). So the unsafe case of the tests is the steep database
    with the selected model, not order 4."""
    dmp = _demonstration()
    weights = np.stack([_steep(length) for length in DATABASE])
    assert within_limits(dmp.config, weights, LIMITS).all()
    for order in (1, 2, 3, 4):
        model = PolynomialModel((order, order)).fit(DATABASE[:, None], weights)
        at = model.predict(np.array([[0.45]]))[0]
        found = peaks(dmp.config, at)
        assert found.within(LIMITS)[0] == (order == 4), order
        if order < 4:
            assert found.velocity.max() > 2.0


def _target_problem():
    n = 20
    base = 10 * np.sin(np.linspace(0, np.pi, n))
    target = np.stack([base, -base])

    def evaluate(w):
        return np.exp(-np.sum((w - target) ** 2, axis=(1, 2)) / 200)

    return evaluate, np.zeros((2, n))


def test_power_never_evaluates_an_inadmissible_sample_and_counts_the_skipped():
    evaluate, start = _target_problem()
    evaluated: list[np.ndarray] = []

    def counted(w):
        evaluated.append(w.copy())
        return evaluate(w)

    def admissible(w):  # a convex set: the first weight of dimension 0 below 6
        return w[:, 0, 5] < 6.0

    cfg = PowerConfig(gamma=0.01, max_rollouts=300, patience=0)
    res = power(counted, start, cfg, seed=0, admissible=admissible)
    seen = np.concatenate(evaluated)
    assert (seen[:, 0, 5] < 6.0).all()
    assert res.skipped > 0 and res.n_rollouts == 300 == len(seen) - 1  # + the final evaluation
    assert res.theta[0, 5] < 6.0  # the mean stays inside (a convex combination)
    # Without refusals the draws are exactly those of an ungated run.
    free = power(evaluate, start, cfg, seed=0, admissible=lambda w: np.ones(len(w), bool))
    np.testing.assert_array_equal(free.theta, power(evaluate, start, cfg, seed=0).theta)
    assert free.skipped == 0


def test_power_stops_when_exploration_keeps_leaving_the_admissible_set():
    evaluate, start = _target_problem()
    calls: list[int] = []

    def counted(w):
        calls.append(len(w))
        return evaluate(w)

    res = power(counted, start,
                PowerConfig(max_rollouts=50, max_skipped=30, final_evaluation=False), seed=0,
                admissible=lambda w: np.zeros(len(w), bool))
    assert res.stopped_by == "skipped" and not res.converged
    assert res.skipped >= 30 and res.n_rollouts == 0 and calls == []
