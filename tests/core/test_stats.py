"""Sufficient statistics against the full fit: every insert/retraction sequence, the hard cases,
serialisation. Tolerances: costs to 1e-10 of max(|cost|, 1), noise scales to 1e-10, RSS to
1e-10 (of RSS_0 where a fit interpolates), predictions to 1e-9 of the weights' magnitude; the
benchmark (benchmarks/results/core.md) measures ~1e-15-2e-12 on the same kinds of data."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpdmp.model import PolynomialModel
from gpdmp.power import CorrelatedNoise
from gpdmp.selection import SelectionSettings, _fits, fit_global_model, select_orders
from gpdmp.stats import STATS_CRITERIA, SufficientStats

N = 55
DOMAINS = {1: [[0.2, 0.6]], 2: [[0.2, 0.6], [0.0, 0.1]]}
LENGTHS = np.linspace(0.33, 0.37, 9)       # a grid: repeats are exact, no near-coincidences


def weights_for(rng, tasks):
    """[K, 2, N] weights of magnitude 1e3-1e4 varying with the task, PoWER-like noise."""
    grid = np.linspace(0, 1, N)
    base = np.stack([6000 * np.sin(np.pi * grid) + 2000, -4000 * np.cos(2 * np.pi * grid) + 1000])
    t = tasks[:, 0] - 0.35
    trend = 1 + 3 * t + 20 * t**2 + 40 * t**3
    if tasks.shape[1] == 2:
        trend = trend * (1 + 2 * (tasks[:, 1] - 0.035))
    noise = CorrelatedNoise(N)
    return base[None] * trend[:, None, None] + np.stack(
        [noise.sample(rng, len(tasks), 0.1) for _ in range(2)], axis=1)


def realistic(rng, k, n_params=1):
    tasks = rng.uniform(0.33, 0.37, (k, n_params))
    if n_params == 2:
        tasks[:, 1] = rng.uniform(0.02, 0.05, k)
    return tasks, weights_for(rng, tasks)


def assert_matches_full(stats, tasks, weights, selection=None, default_norm=False):
    """Table, noise scale, K and chosen orders of every criterion equal to select_orders'; the
    fitted model's predictions equal to fit_global_model's."""
    selection = selection or SelectionSettings()
    domain = None if default_norm else stats.domain
    ours = stats.select(selection)
    full = select_orders(tasks, weights, selection, STATS_CRITERIA, domain=domain)
    assert ours.n_samples == full.n_samples == len(tasks)
    assert ours.criterion == full.criterion
    assert set(ours.table) == set(full.table)
    for c in full.table:
        assert ours.chosen(c) == full.chosen(c), c
        for d, col in enumerate(full.table[c]):
            assert sorted(ours.table[c][d]) == sorted(col)
            for p, v in col.items():
                if math.isinf(v):
                    assert ours.table[c][d][p] == v
                else:
                    assert abs(ours.table[c][d][p] - v) <= 1e-10 * max(abs(v), 1.0), (c, d, p)
    np.testing.assert_allclose(ours.noise_scale, full.noise_scale, rtol=1e-10)
    assert ours.orders == full.orders
    model, _ = stats.fit(selection)
    ref, _ = fit_global_model(tasks, weights, selection, STATS_CRITERIA, domain=domain)
    assert model.orders == ref.orders
    q = np.array([[0.30, 0.01], [0.35, 0.04], [0.40, 0.08]])[:, :tasks.shape[1]]
    scale = np.abs(weights).max()
    np.testing.assert_allclose(model.predict(q), ref.predict(q), rtol=0, atol=1e-9 * scale)


# -- random sequences of inserts and retractions against the full fit ---------------------------

@st.composite
def histories(draw):
    n_params = draw(st.sampled_from([1, 2]))
    pool = draw(st.integers(1, 24))
    idx = draw(st.lists(st.integers(0, len(LENGTHS) - 1), min_size=pool, max_size=pool))
    tasks = LENGTHS[idx][:, None]
    if n_params == 2:
        second = draw(st.lists(st.sampled_from([0.02, 0.03, 0.045]), min_size=pool,
                               max_size=pool))
        tasks = np.column_stack([tasks, second])
    ops: list[tuple[int, int]] = []
    held: list[int] = []
    for _ in range(draw(st.integers(1, 60))):
        out = [i for i in range(pool) if i not in held]
        if held and (not out or draw(st.booleans())):
            i = draw(st.sampled_from(held))
            held.remove(i)
            ops.append((-1, i))
        else:
            i = draw(st.sampled_from(out))
            held.append(i)
            ops.append((1, i))
    selection = draw(st.sampled_from([SelectionSettings(),
                                      SelectionSettings(admissible="j_at_most_k"),
                                      SelectionSettings(noise_scale=250.0, criterion="aicc"),
                                      SelectionSettings(max_order=2, criterion="bic")]))
    return tasks, ops, held, selection, draw(st.integers(0, 2**32 - 1))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(histories())
def test_any_sequence_of_inserts_and_retractions_matches_the_full_fit(history):
    tasks, ops, held, selection, seed = history
    weights = weights_for(np.random.default_rng(seed), tasks)
    stats = SufficientStats(DOMAINS[tasks.shape[1]], 2, N)
    for sign, i in ops:
        (stats.add if sign > 0 else stats.remove)(tasks[i], weights[i])
    assert stats.n_samples == len(held)
    if not held:
        with pytest.raises(ValueError, match="empty"):
            stats.select()
        assert not np.any(stats._sums[0]) and not np.any(stats._sums[1])
        return
    assert_matches_full(stats, tasks[held], weights[held], selection)


# -- the hard cases, named ------------------------------------------------------------------------

@pytest.mark.parametrize("n_params", [1, 2])
@pytest.mark.parametrize("k", [1, 2, 3, 10, 400])
def test_realistic_data_matches_the_full_fit_with_either_normalisation(n_params, k):
    rng = np.random.default_rng(k + 10 * n_params)
    tasks, w = realistic(rng, k, n_params)
    stats = SufficientStats.from_primitives(DOMAINS[n_params], tasks, w)
    assert_matches_full(stats, tasks, w)
    assert_matches_full(stats, tasks, w, default_norm=True)
    for p in range(5):
        if math.comb(p + n_params, n_params) < k:
            resid, _ = _fits(stats.normalizer(tasks), w, p)
            np.testing.assert_allclose(stats.rss(p), np.sum(resid**2, axis=(0, 2)), rtol=1e-10)


@pytest.mark.parametrize("n_params, k", [(1, 5), (2, 6), (1, 2), (2, 3)])
def test_interpolating_fit_j_equals_k(n_params, k):
    rng = np.random.default_rng(7)
    tasks, w = realistic(rng, k, n_params)
    stats = SufficientStats.from_primitives(DOMAINS[n_params], tasks, w)
    loose = SelectionSettings(admissible="j_at_most_k")
    assert_matches_full(stats, tasks, w, loose)
    top = max(stats.select(loose).table["modified_bic"][0])
    assert math.comb(top + n_params, n_params) == k       # the interpolating order is scored
    assert max(stats.rss(top)) <= 1e-20 * min(stats.rss(0))


@pytest.mark.parametrize("tasks", [
    np.repeat([[0.33], [0.34], [0.37]], 4, axis=0),                       # 3 lengths, J up to 5
    np.full((6, 1), 0.35),                                               # one task, 6 times
    np.column_stack([np.linspace(0.33, 0.37, 12), np.full(12, 0.03)]),   # on a line in 2-D
], ids=["three-lengths", "one-task", "line-in-2d"])
def test_repeated_tasks_rank_deficient_designs(tasks):
    rng = np.random.default_rng(8)
    w = weights_for(rng, tasks)
    stats = SufficientStats.from_primitives(DOMAINS[tasks.shape[1]], tasks, w)
    for selection in (SelectionSettings(), SelectionSettings(noise_scale=100.0, criterion="aic")):
        assert_matches_full(stats, tasks, w, selection)
    # The minimum-norm model, as lstsq gives it, also off the data's span.
    model = stats.model((4, 1))
    ref = PolynomialModel((4, 1), domain=stats.domain).fit(tasks, w)
    q = np.array([[0.30, 0.08], [0.45, 0.0]])[:, :tasks.shape[1]]
    np.testing.assert_allclose(model.predict(q), ref.predict(q), atol=1e-8 * np.abs(w).max())


def test_retraction_down_to_zero_and_back():
    rng = np.random.default_rng(9)
    tasks, w = realistic(rng, 80)
    stats = SufficientStats(DOMAINS[1], 2, N)
    for i in range(80):
        stats.add(tasks[i], w[i])
    order = rng.permutation(80)
    for step, i in enumerate(order):
        stats.remove(tasks[i], w[i])
        left = np.sort(order[step + 1:])
        if len(left) in (59, 10, 5, 3, 2, 1):
            assert_matches_full(stats, tasks[left], w[left])
    assert stats.n_samples == 0
    with pytest.raises(ValueError, match="empty"):
        stats.remove(tasks[0], w[0])
    stats.add(tasks[0], w[0]).add(tasks[1], w[1])
    assert_matches_full(stats, tasks[:2], w[:2])


def test_many_inserts_then_retractions_stay_exact():
    """3,000 one-by-one inserts then retractions down to 4 (the benchmark runs 100,000)."""
    rng = np.random.default_rng(10)
    tasks, w = realistic(rng, 3000)
    stats = SufficientStats(DOMAINS[1], 2, N)
    for i in range(3000):
        stats.add(tasks[i], w[i])
    assert_matches_full(stats, tasks, w)
    keep = np.sort(rng.choice(3000, 4, replace=False))
    for i in rng.permutation(np.setdiff1d(np.arange(3000), keep)):
        stats.remove(tasks[i], w[i])
    assert_matches_full(stats, tasks[keep], w[keep])


def test_extend_equals_one_by_one_adds():
    rng = np.random.default_rng(11)
    tasks, w = realistic(rng, 300, 2)
    one = SufficientStats(DOMAINS[2], 2, N)
    for t, wk in zip(tasks, w, strict=True):
        one.add(t, wk)
    many = SufficientStats.from_primitives(DOMAINS[2], tasks, w)
    assert many.n_samples == one.n_samples == 300
    a, b = one.select(), many.select()
    assert a.orders == b.orders
    for c in a.table:
        for col_a, col_b in zip(a.table[c], b.table[c], strict=True):
            for p in col_a:
                assert col_a[p] == pytest.approx(col_b[p], rel=1e-14, abs=1e-12)


def test_noise_scale_options_match_the_full_fit():
    rng = np.random.default_rng(12)
    tasks, w = realistic(rng, 30)
    stats = SufficientStats.from_primitives(DOMAINS[1], tasks, w)
    for selection in (SelectionSettings(noise_scale=50.0),
                      SelectionSettings(noise_scale="replicates", replicate_scale=(40.0, 90.0)),
                      SelectionSettings(max_order=3, variance_floor=1e-6)):
        assert_matches_full(stats, tasks, w, selection)


# -- refusals and serialisation -------------------------------------------------------------------

def test_loo_and_bad_requests_are_refused():
    rng = np.random.default_rng(13)
    tasks, w = realistic(rng, 6)
    stats = SufficientStats.from_primitives(DOMAINS[1], tasks, w, max_order=3)
    with pytest.raises(ValueError, match="loo.*select_orders"):
        stats.select(SelectionSettings(criterion="loo"))
    with pytest.raises(ValueError, match="loo"):
        stats.select(criteria=("aic", "loo"))
    with pytest.raises(ValueError, match="max_order"):
        stats.select(SelectionSettings(max_order=4))
    with pytest.raises(ValueError, match="task"):
        stats.add([0.3, 0.4], w[0])
    with pytest.raises(ValueError, match="weights"):
        stats.add(0.3, w[0, :, :10])
    with pytest.raises(ValueError, match="finite"):
        stats.add(0.3, np.full((2, N), np.nan))
    with pytest.raises(ValueError, match="domain"):
        SufficientStats([0.6, 0.2], 2, N)
    with pytest.raises(ValueError, match="n_kernels"):
        SufficientStats([0.2, 0.6], 2, 0)
    # A primitive that was never added and would leave a negative sum of squares.
    before = stats.to_bytes()
    with pytest.raises(ValueError, match="not in the statistics"):
        stats.remove(tasks[0], 100 * w[0])
    assert stats.to_bytes() == before


@pytest.mark.parametrize("n_params, size", [(1, 58_357), (2, 77_653)])
def test_serialisation_round_trips_losslessly(n_params, size):
    rng = np.random.default_rng(14)
    tasks, w = realistic(rng, 25, n_params)
    stats = SufficientStats.from_primitives(DOMAINS[n_params], tasks, w)
    data = stats.to_bytes()
    assert len(data) == size          # 21-byte header + 16 P + 16 (J(J+1)/2 + J D N + D N(N+1)/2)
    back = SufficientStats.from_bytes(data)
    assert back.to_bytes() == data
    assert back.select() == stats.select()
    through_json = SufficientStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    assert through_json.to_bytes() == data
    assert repr(back) == repr(stats)
    for bad in (data[:-8], b"XXXX" + data[4:], data[:10]):
        with pytest.raises(ValueError):
            SufficientStats.from_bytes(bad)
    with pytest.raises(ValueError, match="disagrees"):
        SufficientStats.from_dict({**stats.to_dict(), "n_samples": 3})


def test_polynomial_model_domain_changes_no_prediction():
    rng = np.random.default_rng(15)
    tasks, w = realistic(rng, 12, 2)
    a = PolynomialModel((3, 2)).fit(tasks, w)
    b = PolynomialModel((3, 2), domain=DOMAINS[2]).fit(tasks, w)
    q = rng.uniform(0.3, 0.4, (5, 2))
    np.testing.assert_allclose(a.predict(q), b.predict(q), atol=1e-9 * np.abs(w).max())
    np.testing.assert_allclose(b.normalizer_.offset, [0.4, 0.05], rtol=1e-15)
    np.testing.assert_allclose(b.normalizer_.scale, [0.2, 0.05], rtol=1e-15)
    with pytest.raises(ValueError, match="component"):
        PolynomialModel((1, 1), domain=DOMAINS[1]).fit(tasks, w)
    with pytest.raises(ValueError, match="coefficients"):
        PolynomialModel.from_coefficients((2,), [np.zeros((2, N))], b.normalizer_)
