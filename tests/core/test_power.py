"""PoWER and its correlated exploration noise."""

import numpy as np
import pytest

from gpdmp import CorrelatedNoise, DMPConfig, PowerConfig, exploration_gamma, power
from gpdmp.power import control_cost, finite_difference


def test_second_difference_matrix_has_eq26_boundary_rows():
    a = finite_difference(5, 2)
    assert a.shape == (7, 5)
    np.testing.assert_array_equal(a[0], [1, 0, 0, 0, 0])
    np.testing.assert_array_equal(a[1], [-2, 1, 0, 0, 0])
    np.testing.assert_array_equal(a[2], [1, -2, 1, 0, 0])
    np.testing.assert_array_equal(a[-2], [0, 0, 0, 1, -2])
    np.testing.assert_array_equal(a[-1], [0, 0, 0, 0, 1])
    assert np.linalg.matrix_rank(control_cost(5)) == 5


def test_noise_is_small_at_the_ends_and_large_in_the_middle():
    cov = CorrelatedNoise(55).covariance()
    d = np.diag(cov)
    assert d[0] == pytest.approx(d[-1])
    assert d[0] < 1.0 < 900 < d[27]
    np.testing.assert_allclose(cov, np.linalg.inv(control_cost(55)), rtol=1e-9, atol=1e-9)


def test_sampled_noise_has_covariance_gamma_beta_R_inverse():
    """Each entry of the sample covariance is within 5 standard errors of gamma*beta*R^-1.

    For Gaussian samples, var(S_ij) = (C_ij^2 + C_ii C_jj) / n exactly, so the bound is sound
    for every entry; with 55*56/2 entries, 5 sigma keeps false alarms below 1e-3.
    """
    n, draws, scale = 20, 20000, 0.3
    noise = CorrelatedNoise(n)
    eps = noise.sample(np.random.default_rng(0), draws, scale)
    assert eps.shape == (draws, n)
    cov = scale * np.linalg.inv(control_cost(n))
    emp = eps.T @ eps / draws                      # zero-mean estimator
    se = np.sqrt((cov**2 + np.outer(np.diag(cov), np.diag(cov))) / draws)
    assert np.all(np.abs(emp - cov) < 5 * se)
    # Smooth: consecutive samples correlate strongly in the middle.
    corr = cov[9, 10] / np.sqrt(cov[9, 9] * cov[10, 10])
    assert corr > 0.98


def test_power_converges_on_an_analytic_problem_and_is_deterministic():
    n = 20
    base = 10 * np.sin(np.linspace(0, np.pi, n))
    target = np.stack([base, -base])

    def evaluate(w):
        return np.exp(-np.sum((w - target) ** 2, axis=(1, 2)) / 200)

    start = np.zeros((2, n))
    cfg = PowerConfig(gamma=0.01, max_rollouts=300, patience=0)
    res = power(evaluate, start, cfg, seed=0)
    assert evaluate(start[None])[0] < 1e-3
    assert res.final_return > 0.9
    assert res.n_rollouts == 300 and len(res.curve) == 300
    assert [c[0] for c in res.curve] == list(range(1, 301))
    assert all(b1 <= b2 for (_, _, b1), (_, _, b2) in zip(res.curve, res.curve[1:], strict=False))
    again = power(evaluate, start, cfg, seed=0)
    np.testing.assert_array_equal(res.theta, again.theta)


def test_all_zero_returns_skip_the_update():
    calls = []

    def evaluate(w):
        calls.append(len(w))
        return np.zeros(len(w))

    theta0 = np.ones((1, 10))
    res = power(evaluate, theta0, PowerConfig(max_rollouts=30), seed=1)
    np.testing.assert_array_equal(res.theta, theta0)
    assert res.final_return == 0.0
    assert calls[0] == 11 and calls[-1] == 1 and sum(calls) == 31   # 30 + final evaluation
    assert not res.converged


def test_final_evaluation_can_be_left_to_the_caller():
    calls = []

    def evaluate(w):
        calls.append(len(w))
        return np.ones(len(w))

    res = power(evaluate, np.zeros((1, 6)), PowerConfig(max_rollouts=15, patience=0,
                                                        final_evaluation=False), seed=0)
    assert np.isnan(res.final_return)
    assert sum(calls) == 15 == res.n_rollouts


def test_stop_hook_and_progress_callback():
    seen: list[dict] = []

    def evaluate(w):
        return np.full(len(w), 0.5)

    res = power(evaluate, np.zeros((1, 8)), PowerConfig(max_rollouts=100), seed=0,
                callback=seen.append, stop=lambda theta: True)
    assert res.stopped_by == "stop" and res.converged
    assert res.n_rollouts == 11
    assert seen[0]["rollouts"] == 11 and seen[0]["best"] == 0.5


def test_negative_returns_are_rejected():
    with pytest.raises(ValueError, match=">= 0"):
        power(lambda w: -np.ones(len(w)), np.zeros((1, 5)), PowerConfig(max_rollouts=20))


def test_exploration_gamma_gives_the_requested_position_std():
    cfg = DMPConfig(dims=("y", "z"), duration=1.0, start=(0, 0), goal=(0.5, 0), n_kernels=15,
                    dt=0.01)
    gamma = exploration_gamma(cfg, 0.025)
    from gpdmp import rollout_batch
    rng = np.random.default_rng(0)
    noise = CorrelatedNoise(15)
    eps = np.stack([noise.sample(rng, 4000, g) for g in gamma], axis=1)
    pos = rollout_batch(cfg, eps).pos - rollout_batch(cfg, np.zeros((1, 2, 15))).pos
    std = pos.std(axis=0).max(axis=0)
    np.testing.assert_allclose(std, 0.025, rtol=0.05)
