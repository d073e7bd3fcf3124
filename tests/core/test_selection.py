"""Global model fitting and model selection: known answers and the documented edge cases."""

import json

import numpy as np
import pytest

from gpdmp import PolynomialModel, SelectionSettings, fit_global_model, select_orders
from gpdmp.selection import SelectionResult, admissible_orders, replicate_noise_scale


def smooth_noise(rng, k, n, scale):
    """Correlated noise along the kernel axis, like the errors of learned DMP weights."""
    raw = rng.normal(0, 1, (k, n + 8))
    return scale * np.stack([np.convolve(r, np.ones(9) / 9, "valid") for r in raw])


def stack(*dims):
    return np.stack(dims, axis=1)


def test_fig1b_seven_samples_of_a_smooth_nonlinear_function_choose_order_2():
    rng = np.random.default_rng(0)
    l = np.linspace(5, 35, 7)
    f = 10 + 0.9 * l - 0.018 * l**2           # a concave curve like Fig. 1b (10..25)
    shape = np.sin(np.linspace(0, 3, 20))
    w = np.outer(f, shape) + smooth_noise(rng, 7, 20, 0.05)
    sel = select_orders(l, w[:, None, :])
    assert sel.orders == (2,)


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_noiseless_polynomial_of_order_p_is_recovered(order):
    """A Chebyshev polynomial T_p over the sampled range (plus an offset).

    With s re-estimated from the linear fit, the modified BIC keeps order p only when the
    order-p term is a sizeable part of what the linear model misses (RSS_{p-1} / RSS_1 >
    log K / K here): a tiny cubic term on top of a large quadratic one is dropped. T_p is
    the clear case.
    """
    l = np.linspace(0.30, 0.45, 9)
    x = (l - 0.375) / 0.075
    truth = 2.0 + np.polynomial.chebyshev.chebval(x, [0] * order + [1])
    shape = np.cos(np.linspace(0, 2, 55))
    w = np.outer(truth, shape)
    assert select_orders(l, w[:, None, :]).orders == (order,)


def test_y_quadratic_z_constant_gives_2_0_and_model_predicts_exactly():
    l = np.linspace(0.30, 0.45, 6)
    y = np.outer((l - 0.3) ** 2 * 100 - l, np.linspace(1, 2, 55))
    z = np.outer(np.ones_like(l), np.linspace(-1, 1, 55))
    model, sel = fit_global_model(l, stack(y, z))
    assert sel.orders == (2, 0)
    q = np.array([0.33, 0.47])
    expected_y = np.outer((q - 0.3) ** 2 * 100 - q, np.linspace(1, 2, 55))
    np.testing.assert_allclose(model.predict(q)[:, 0], expected_y, atol=1e-9)
    np.testing.assert_allclose(model.predict(q)[:, 1], np.outer([1, 1], np.linspace(-1, 1, 55)),
                               atol=1e-9)


def test_admissibility_rule():
    s = SelectionSettings()
    assert admissible_orders(1, 1, s) == [0]
    assert admissible_orders(2, 1, s) == [0]
    assert admissible_orders(3, 1, s) == [0, 1]
    assert admissible_orders(10, 1, s) == [0, 1, 2, 3, 4]
    loose = SelectionSettings(admissible="j_at_most_k")
    assert admissible_orders(3, 1, loose) == [0, 1, 2]
    assert admissible_orders(6, 2, s) == [0, 1]   # J(2 params, order 2) = 6 > 5


def test_interpolating_model_wins_when_j_equals_k_is_admitted():
    """The documented reason for the default rule: with J = K admissible, K = 3 picks order 2."""
    rng = np.random.default_rng(1)
    l = np.array([0.33, 0.34, 0.37])
    w = (np.ones((3, 55)) + smooth_noise(rng, 3, 55, 0.1))[:, None, :]
    assert select_orders(l, w, SelectionSettings(admissible="j_at_most_k")).orders == (2,)
    assert select_orders(l, w).orders in {(0,), (1,)}


def test_table_has_every_criterion_and_order_and_finite_values():
    rng = np.random.default_rng(2)
    l = np.linspace(0.3, 0.45, 8)
    w = stack(np.outer(l, np.ones(55)), np.outer(l**2, np.ones(55))) + rng.normal(0, .01,
                                                                                  (8, 2, 55))
    sel = select_orders(l, w)
    assert set(sel.table) == {"modified_bic", "aic", "bic", "aicc", "loo"}
    for crit, cols in sel.table.items():
        assert len(cols) == 2
        for col in cols:
            assert sorted(col) == [0, 1, 2, 3, 4]
            if crit != "aicc":
                assert all(np.isfinite(v) for v in col.values())
    six = select_orders(l[:6], w[:6])
    assert six.table["aicc"][0][4] == float("inf")     # K - J - 1 = 0
    assert np.isfinite(six.table["aicc"][0][3])
    d = sel.to_dict(["y", "z"])
    assert d["orders"] == dict(zip(["y", "z"], sel.orders, strict=True))
    assert six.to_dict(["y", "z"])["table"]["aicc"]["y"]["4"] is None  # JSON has no infinity


def test_small_k_and_noise_scale_fallbacks():
    w = np.ones((2, 2, 55))
    for k in (1, 2):
        sel = select_orders(np.array([0.37, 0.34])[:k], w[:k])
        assert sel.orders == (0, 0)
        assert all(np.isfinite(sel.noise_scale)) and all(s > 0 for s in sel.noise_scale)
    fixed = select_orders(np.linspace(0.3, 0.4, 5), np.ones((5, 2, 55)),
                          SelectionSettings(noise_scale=0.5))
    assert fixed.noise_scale == (0.5, 0.5)


def test_loo_matches_explicit_refits():
    rng = np.random.default_rng(4)
    l = np.linspace(0.3, 0.45, 6)
    w = rng.normal(0, 1, (6, 1, 7))
    sel = select_orders(l, w)
    for p, value in sel.table["loo"][0].items():
        errs = []
        for k in range(6):
            keep = np.arange(6) != k
            m = PolynomialModel([p]).fit(l[keep], w[keep])
            errs.append(np.sum((m.predict(l[k:k + 1])[0] - w[k]) ** 2))
        assert value == pytest.approx(np.mean(errs), rel=1e-8)


def test_vector_task_parameters_total_degree():
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (12, 2))
    truth = 1 + x[:, 0] - 2 * x[:, 1] + 0.5 * x[:, 0] * x[:, 1]
    w = np.outer(truth, np.ones(4))[:, None, :]
    model, sel = fit_global_model(x, w)
    assert sel.orders == (2,)
    np.testing.assert_allclose(model.predict(x)[:, 0, 0], truth, atol=1e-9)


def test_model_dict_round_trip():
    l = np.linspace(0.3, 0.45, 5)
    w = np.random.default_rng(6).normal(0, 1, (5, 2, 55))
    model = PolynomialModel([2, 0]).fit(l, w)
    back = PolynomialModel.from_dict(model.to_dict())
    np.testing.assert_array_equal(back.predict([0.41]), model.predict([0.41]))


def test_bad_inputs():
    with pytest.raises(ValueError):
        select_orders([0.3, 0.4], np.ones((3, 2, 55)))
    with pytest.raises(ValueError):
        select_orders([0.3, np.nan], np.ones((2, 2, 55)))
    with pytest.raises(ValueError):
        SelectionSettings(criterion="xic")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        SelectionSettings(noise_scale=-1.0)


def test_linear_fit_cost_at_k3_is_3_plus_2_ln3_for_any_data():
    """With K = 3 and s from the linear fit, the linear residual has rank 1, so
    RSS_1 / s = K (s = its only nonzero eigenvalue, RSS_1 / K) and B_1 = 3 + 2 ln 3."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        w = rng.normal(size=(3, 2, 55)) * rng.uniform(0.1, 100)
        sel = select_orders(rng.uniform(0.3, 0.45, 3), w)
        for col in sel.table["modified_bic"]:
            assert col[1] == pytest.approx(3 + 2 * np.log(3), rel=1e-9)


def test_replicate_noise_scale_is_the_top_eigenvalue_of_the_replicates_covariance():
    rng = np.random.default_rng(2)
    reps = rng.normal(size=(4, 2, 55))
    reps[:, 1] *= 10
    s = replicate_noise_scale(reps)
    for d in range(2):
        cov = np.cov(reps[:, d].T)                      # 1 / (R - 1), about the mean
        assert s[d] == pytest.approx(np.linalg.eigvalsh(cov)[-1], rel=1e-9)
    assert s[1] == pytest.approx(100 * s[0], rel=0.8)   # scales with the data's variance
    with pytest.raises(ValueError):
        replicate_noise_scale(reps[:1])


def test_replicates_option_fixes_s_and_round_trips_through_a_dict():
    rng = np.random.default_rng(3)
    w = rng.normal(size=(5, 2, 55))
    x = np.linspace(0.3, 0.45, 5)
    settings = SelectionSettings.from_dict({"noise_scale": "replicates",
                                            "replicate_scale": [2.0, 3.0]})
    sel = select_orders(x, w, settings)
    assert sel.noise_scale == (2.0, 3.0)
    assert SelectionSettings.from_dict(settings.to_dict()) == settings
    # s only scales the fit term: a huge s makes order 0 win, a tiny s the highest order.
    big = SelectionSettings(noise_scale="replicates", replicate_scale=(1e9, 1e9))
    tiny = SelectionSettings(noise_scale="replicates", replicate_scale=(1e-9, 1e-9))
    assert select_orders(x, w, big).orders == (0, 0)
    assert select_orders(x, w, tiny).orders == (3, 3)


@pytest.mark.parametrize("bad", [{"noise_scale": "replicates"},
                                 {"noise_scale": "replicates", "replicate_scale": [1.0, -1.0]},
                                 {"noise_scale": "linear_mle", "replicate_scale": [1.0]},
                                 {"noise_scale": "replicates", "replicate_scale": [True]}])
def test_replicates_option_is_validated(bad):
    with pytest.raises(ValueError):
        SelectionSettings.from_dict(bad)


def test_replicates_option_needs_one_scale_per_dimension():
    settings = SelectionSettings(noise_scale="replicates", replicate_scale=(1.0,))
    with pytest.raises(ValueError, match="dimensions"):
        select_orders(np.linspace(0.3, 0.4, 4), np.zeros((4, 2, 3)), settings)


def test_the_json_form_states_every_criterions_choice_and_reads_back():
    rng = np.random.default_rng(6)
    l = np.linspace(0.3, 0.45, 6)
    w = np.stack([np.outer((l - 0.3) ** 2 * 100, np.ones(9)), rng.normal(size=(6, 9))], axis=1)
    sel = select_orders(l, w)
    d = sel.to_dict(["y", "z"])
    assert set(d) == {"criterion", "orders", "choices", "table", "noise_scale", "n_samples"}
    assert d["choices"] == {c: dict(zip(["y", "z"], sel.chosen(c), strict=True))
                            for c in sel.table}
    assert d["choices"][d["criterion"]] == d["orders"]
    assert d["table"]["aicc"]["y"]["4"] is None and sel.table["aicc"][0][4] == float("inf")
    assert SelectionResult.from_dict(d, ["y", "z"]) == sel
    # The dimensions' order comes from `dims`, not from the keys (JSONB sorts them).
    swapped = {**d, "noise_scale": dict(reversed(d["noise_scale"].items()))}
    assert SelectionResult.from_dict(swapped, ["y", "z"]) == sel
    # The form the service stored before (no orders, no choices) reads the same: both follow
    # from the table.
    old = {k: v for k, v in d.items() if k not in ("orders", "choices")}
    assert SelectionResult.from_dict(old, ["y", "z"]) == sel
    assert SelectionResult.from_dict(json.loads(json.dumps(d))).to_dict(["y", "z"]) == d
    with pytest.raises(ValueError):
        sel.to_dict(["y"])


@pytest.mark.parametrize("bad", [{"max_order": 11}, {"max_order": True}, {"max_order": 2.0},
                                 {"noise_scale": 1e-13}, {"noise_scale": float("nan")},
                                 {"variance_floor": 2.0}, {"admissible": "any"},
                                 {"colour": 1}])
def test_settings_refuse_what_their_annotations_refuse(bad):
    with pytest.raises(ValueError):
        SelectionSettings.from_dict(bad)


def test_interpolating_linear_fit_never_sets_the_noise_scale():
    """With j_at_most_k at K = J_1 the linear fit is admissible but interpolates: its residual
    is rounding noise, so s falls back to the order-0 fit's eigenvalue (module docstring)."""
    rng = np.random.default_rng(6)
    for n_params, k in ((1, 2), (2, 3)):
        x = rng.uniform(0.3, 0.45, (k, n_params))
        w = rng.normal(size=(k, 2, 55))
        loose = select_orders(x, w, SelectionSettings(admissible="j_at_most_k"))
        strict = select_orders(x, w)
        assert 1 in loose.table["modified_bic"][0] and 1 not in strict.table["modified_bic"][0]
        assert loose.noise_scale == strict.noise_scale
        assert min(loose.noise_scale) > 1e-3
