"""DMP imitation, rollout, batching, start == goal and JSON round trip."""

import numpy as np
import pytest

from gpdmp import DMP, DMPConfig, WeightsError, imitate, parse_weights, rollout_batch
from gpdmp.dmp import _fit_trajectory, _response_map, integrate
from gpdmp.tour import synthetic_demonstration


def demo():
    """The smooth 2 s, 500 Hz demonstration the core benchmark uses too."""
    return synthetic_demonstration(duration=2.0, rate=500.0)


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_ridge_reproduces_demonstration_within_half_a_millimetre():
    t, pos = demo()
    dmp = imitate(t, pos, dims=("y", "z"))
    traj = dmp.rollout()
    assert traj.pos.shape == (1001, 2)
    assert rmse(traj.pos, pos) < 0.5e-3
    np.testing.assert_allclose(traj.t, t, atol=1e-9)


def test_eq6_is_worse_than_ridge_but_sensible():
    t, pos = demo()
    e6 = rmse(imitate(t, pos, dims=("y", "z"), method="locally_weighted").rollout().pos, pos)
    ridge = rmse(imitate(t, pos, dims=("y", "z")).rollout().pos, pos)
    assert ridge < e6 < 5e-3


def test_trajectory_fit_reproduces_demonstration_within_twenty_micrometres():
    t, pos = demo()
    dmp = imitate(t, pos, dims=("y", "z"), method="trajectory")
    assert rmse(dmp.rollout().pos, pos) < 0.02e-3
    ridge = rmse(imitate(t, pos, dims=("y", "z")).rollout().pos, pos)
    assert rmse(dmp.rollout().pos, pos) < ridge


def test_trajectory_fit_recovers_the_weights_of_a_dmp_rollout():
    cfg = DMPConfig(dims=("y", "z"), duration=1.5, start=(0.1, -0.2), goal=(0.4, -0.2),
                    n_kernels=20, dt=0.002)     # z: start == goal, amplitude 1
    w = np.random.default_rng(5).normal(0, 100, (2, 20))
    traj = DMP(cfg, w).rollout()
    # imitate takes the goal from the last sample, which a rollout reaches only
    # asymptotically, so fit against the rollout's own configuration.
    fit = _fit_trajectory(cfg, traj.t, traj.pos, regularization=0.0)
    np.testing.assert_allclose(fit, w, rtol=0, atol=1e-6 * np.abs(w).max())


def test_trajectory_fit_of_an_irregularly_sampled_demonstration():
    t, pos = demo()
    rng = np.random.default_rng(2)
    t_irr = np.sort(np.concatenate([[0.0, 2.0], rng.uniform(0, 2, 999)]))
    pos_irr = np.stack([np.interp(t_irr, t, pos[:, d]) for d in range(2)], axis=1)
    dmp = imitate(t_irr, pos_irr, dims=("y", "z"), method="trajectory")
    grid = dmp.rollout()
    truth = np.stack([np.interp(grid.t, t, pos[:, d]) for d in range(2)], axis=1)
    assert rmse(grid.pos, truth) < 0.05e-3


def test_regularization_shrinks_trajectory_weights():
    t, pos = demo()
    norms = [np.linalg.norm(imitate(t, pos, dims=("y", "z"), method="trajectory",
                                    regularization=r).weights) for r in (0.0, 1e-4, 1e-1)]
    assert norms[0] > norms[1] > norms[2]


def test_unknown_method_and_negative_regularization_are_rejected():
    t, pos = demo()
    with pytest.raises(ValueError, match="unknown imitation method"):
        imitate(t, pos, dims=("y", "z"), method="spline")
    with pytest.raises(ValueError, match="regularization"):
        imitate(t, pos, dims=("y", "z"), regularization=-1.0)


def test_zero_weights_is_the_spring_damper_from_start_to_goal():
    cfg = DMPConfig(dims=("y",), duration=1.0, start=(0.2,), goal=(-0.1,), n_kernels=10)
    traj = DMP(cfg, np.zeros((1, 10))).rollout(n_steps=2001)
    assert traj.pos[0, 0] == pytest.approx(0.2)
    assert traj.pos[-1, 0] == pytest.approx(-0.1, abs=1e-6)
    # Critically damped: no overshoot below the goal.
    assert traj.pos[:, 0].min() >= -0.1 - 1e-9


def test_start_equal_goal_gives_finite_trajectory_following_demo():
    t, pos = demo()
    loop = pos.copy()
    loop[:, 0] = 0.1 * np.sin(np.pi * t / 2) ** 2           # y starts and ends at 0
    loop[:, 1] = 0.5 + 0.05 * np.sin(np.pi * t / 2) ** 2 * np.cos(np.pi * t)  # 0.5 -> 0.5
    dmp = imitate(t, loop, dims=("y", "z"))
    assert np.array_equal(dmp.config.amplitude, [1.0, 1.0])
    traj = dmp.rollout()
    assert np.all(np.isfinite(traj.pos))
    assert rmse(traj.pos, loop) < 1e-3


def test_batched_rollout_equals_single_rollouts():
    t, pos = demo()
    dmp = imitate(t, pos, dims=("y", "z"))
    rng = np.random.default_rng(3)
    w = dmp.weights[None] + rng.normal(0, 50, (5, 2, 55))
    batch = rollout_batch(dmp.config, w)
    assert batch.pos.shape == (5, 1001, 2)
    for p in range(5):
        single = DMP(dmp.config, w[p]).rollout()
        np.testing.assert_allclose(batch.pos[p], single.pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.acc[p], single.acc, rtol=0, atol=1e-9)


def test_rollout_is_consistent_with_its_own_derivatives():
    t, pos = demo()
    traj = imitate(t, pos, dims=("y", "z")).rollout()
    dt = traj.t[1] - traj.t[0]
    np.testing.assert_allclose(np.gradient(traj.pos, dt, axis=0)[5:-5], traj.vel[5:-5],
                               atol=2e-3)


def test_json_round_trip_is_exact():
    t, pos = demo()
    dmp = imitate(t, pos, dims=("y", "z"))
    back = DMP.from_json(dmp.to_json())
    assert back.config == dmp.config
    assert np.array_equal(back.weights, dmp.weights)


@pytest.mark.parametrize("bad", [np.zeros((2, 54)), np.zeros((3, 55)), np.full((2, 55), np.nan)])
def test_bad_weights_are_rejected(bad):
    cfg = DMPConfig(dims=("y", "z"), duration=1.0, start=(0, 0), goal=(1, 1))
    with pytest.raises(ValueError):
        DMP(cfg, bad)


SMALL = DMPConfig(dims=("y", "z"), duration=1.0, start=(0, 0), goal=(1, 1), n_kernels=3)


def test_parse_weights_orders_by_dims_and_takes_rows_too():
    expected = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert np.array_equal(parse_weights(SMALL, {"z": [4, 5, 6.0], "y": [1.0, 2, 3]}), expected)
    assert np.array_equal(parse_weights(SMALL, expected.tolist()), expected)
    assert np.array_equal(parse_weights(SMALL, expected), expected)


@pytest.mark.parametrize("weights, loc, reason", [
    ({"y": [1, 2, 3]}, ("z",), "dimension is missing"),
    ({"y": [1, 2, 3], "z": [1, 2, 3], "x": [1, 2, 3]}, ("x",), "unknown dimension"),
    ({"y": [1, 2], "z": [1, 2, 3]}, ("y",), "expected 3 weights, got 2"),
    ({"y": "123", "z": [1, 2, 3]}, ("y",), "expected a list of 3 numbers"),
    ({"y": [1, 2, 3], "z": [1, True, 3]}, ("z", 1), "must be a number"),
    ({"y": [1, "2", 3], "z": [1, 2, 3]}, ("y", 1), "must be a number"),
    ({"y": [1, 2, 3], "z": [1, 2, float("nan")]}, ("z", 2), "must be finite"),
    ({"y": [1, 2, 10**400], "z": [1, 2, 3]}, ("y", 2), "must be finite"),
    ([[1, 2, 3]], (), "expected 2 rows"),
    (None, (), "expected an object"),
])
def test_parse_weights_names_the_first_bad_entry(weights, loc, reason):
    with pytest.raises(WeightsError, match=reason) as caught:
        parse_weights(SMALL, weights)
    assert caught.value.loc == loc
    with pytest.raises(ValueError, match=reason):  # the same checks for a primitive's JSON
        DMP.from_dict({"config": SMALL.to_dict(), "weights": weights})


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="start and goal"):
        DMPConfig(dims=("y", "z"), duration=1.0, start=(0,), goal=(1, 1))
    with pytest.raises(ValueError, match="duration"):
        DMPConfig(dims=("y",), duration=-1.0, start=(0,), goal=(1,))
    with pytest.raises(ValueError, match="unknown"):
        DMPConfig.from_dict({"dims": ["y"], "duration": 1, "start": [0], "goal": [1], "x": 1})


def test_response_map_is_shared_across_start_and_goal():
    t, pos = demo()
    a = imitate(t, pos, dims=("y", "z"))
    b = imitate(t, pos + 0.3, dims=("p", "q"))
    assert a.config != b.config
    assert _response_map(a.config, 1001) is _response_map(b.config, 1001)


def test_linear_map_rollout_equals_step_by_step_integration():
    t, pos = demo()
    dmp = imitate(t, pos, dims=("y", "z"))
    ref = integrate(dmp.config, dmp.weights, n_steps=1200)      # past the duration too
    fast = dmp.rollout(n_steps=1200)
    np.testing.assert_allclose(fast.pos, ref.pos, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.vel, ref.vel, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast.acc, ref.acc, rtol=0, atol=1e-6)


@pytest.mark.slow  # a fresh interpreter
def test_the_package_exports_lazily_what_it_lists():
    """``import gpdmp`` loads no numerical module (so the service's and the worker's command lines
    set thread limits before numpy loads); each listed name loads its own on first use."""
    import subprocess
    import sys

    probe = ("import sys, gpdmp, gpdmp.service.cli, gpdmp.worker.cli;"
             "assert 'numpy' not in sys.modules, 'numpy loaded';"
             "missing = [n for n in gpdmp.__all__ if getattr(gpdmp, n, None) is None];"
             "assert not missing, missing; assert sorted(gpdmp.__all__) == sorted(gpdmp._HOME)")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr


@pytest.mark.slow  # a fresh interpreter
def test_power_stays_the_function_after_its_module_is_imported():
    import subprocess
    import sys

    # the submodule first, as any `from gpdmp.power import PowerConfig` elsewhere does
    probe = ("import types, gpdmp.power; from gpdmp import power;"
             "assert isinstance(power, types.FunctionType), power")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
