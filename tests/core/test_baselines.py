"""LWR, GPR and nearest neighbour share the global model's fit/predict interface."""

import numpy as np
import pytest

from gpdmp import GPR, LWR, NearestNeighbour, PolynomialModel, make_estimator


def data(k=6):
    l = np.linspace(0.30, 0.45, k)
    shape = np.linspace(-1, 1, 55)
    w = np.stack([np.outer(2 * l, shape), np.outer(np.ones(k), shape)], axis=1)
    return l, w


@pytest.mark.parametrize("method", ["model", "lwr", "gpr", "nearest"])
def test_same_interface_and_shapes(method):
    l, w = data()
    est = make_estimator(method, orders=(1, 0)).fit(l, w)
    out = est.predict([0.33, 0.40, 0.50])
    assert out.shape == (3, 2, 55)
    assert np.all(np.isfinite(out))


def test_nearest_returns_the_closest_primitive():
    l, w = data()
    out = NearestNeighbour().fit(l, w).predict([0.31, 0.449, 0.9])
    np.testing.assert_array_equal(out, w[[0, 5, 5]])


def test_lwr_is_exact_on_affine_data_and_extrapolates_it():
    l, w = data()
    lwr = LWR().fit(l, w)
    np.testing.assert_allclose(lwr.predict([0.37, 0.50]), np.stack([
        np.stack([2 * 0.37 * np.linspace(-1, 1, 55), np.linspace(-1, 1, 55)]),
        np.stack([2 * 0.50 * np.linspace(-1, 1, 55), np.linspace(-1, 1, 55)])]), atol=1e-6)
    assert lwr.bandwidth_ in lwr.bandwidth_grid


def test_lwr_flattens_a_parabola_when_extrapolating_where_the_global_model_does_not():
    l = np.linspace(0.30, 0.40, 7)
    truth = lambda q: 50 * (np.asarray(q) - 0.35) ** 2       # noqa: E731
    w = np.outer(truth(l), np.ones(3))[:, None, :]
    q = [0.46]
    quad = PolynomialModel([2]).fit(l, w).predict(q)[0, 0, 0]
    lwr = LWR().fit(l, w).predict(q)[0, 0, 0]
    assert quad == pytest.approx(truth(0.46), rel=1e-9)
    assert abs(lwr - truth(0.46)) > 0.05 * truth(0.46)


def test_gpr_interpolates_and_tends_to_the_mean_far_away():
    l = np.linspace(0.30, 0.45, 8)
    w = np.outer(np.sin(40 * l), np.linspace(-1, 1, 55))[:, None, :]
    gpr = GPR().fit(l, w)
    np.testing.assert_allclose(gpr.predict(l[3:4]), w[3:4], atol=0.05)
    far = gpr.predict([5.0])
    np.testing.assert_allclose(far, w.mean(axis=0, keepdims=True), atol=0.05)


def test_single_primitive_everywhere_for_every_method():
    l, w = data(1)
    for method in ("lwr", "gpr", "nearest"):
        out = make_estimator(method).fit(l, w).predict([0.30, 0.44])
        np.testing.assert_allclose(out, np.repeat(w, 2, axis=0), atol=1e-6)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown method"):
        make_estimator("svm")


@pytest.mark.parametrize(("k", "p"), [(3, 1), (40, 1), (25, 2)])
def test_lwr_leave_one_out_error_is_the_one_fit_per_held_out_sample(k, p, monkeypatch):
    # The batched leave-one-out (LWR._loo_error) against its definition: for each k, the fit of
    # _predict_at on every other sample, evaluated at x_k. Blocks smaller than K are exercised.
    rng = np.random.default_rng(k)
    tasks = rng.uniform(0.3, 0.45, (k, p))
    weights = rng.normal(size=(k, 2, 7)) + 5.0 * tasks[:, :1, None] ** 2
    model = LWR().fit(tasks, weights)
    x, y = model.x_, model.y_
    monkeypatch.setattr(LWR, "LOO_BLOCK", 7)
    for h in model.bandwidth_grid:
        expected = 0.0
        for i in range(k):
            keep = np.arange(k) != i
            expected += float(np.sum((model._predict_at(x[i:i + 1], x[keep], y[keep], h)
                                      - y[i]) ** 2))
        assert model._loo_error(x, y, h) == pytest.approx(expected, rel=1e-9)
