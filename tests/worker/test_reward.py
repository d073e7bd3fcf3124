"""Eq. 28 reward and the success test on constructed ball and rim trajectories."""

import numpy as np
import pytest

from gpdmp.environments.ball_in_cup.sim.reward import crossing, inside, reward, score, success

T = 1000
HALF_WIDTH, DEPTH = 0.045, 0.08


def flight(y_offset: float, apex: float = 0.15, land: float = -0.06) -> tuple[np.ndarray, ...]:
    """Rim fixed at the origin; ball thrown up from below, falling back at y_offset, landing."""
    t = np.linspace(0, 2, T)
    ball = np.zeros((1, T, 3))
    ball[0, :, 1] = y_offset
    z = apex - 4.9 * (t - 1.0) ** 2  # apex at t = 1 s
    ball[0, :, 2] = np.maximum(z, land) if abs(y_offset) < HALF_WIDTH else z
    rim = np.zeros((1, T, 3))
    return ball, rim


def test_ball_that_never_rises_gets_zero():
    t = np.linspace(0, 2, T)
    ball = np.zeros((1, T, 3))
    ball[0, :, 1] = 0.2 * np.sin(5 * t)  # swinging below the cup, highest point 1 cm under
    ball[0, :, 2] = -0.01 - 0.45 * np.abs(np.cos(2.5 * t))
    rim = np.zeros_like(ball)
    assert reward(ball, rim)[0] == 0.0
    assert not crossing(ball, rim)[0][0]
    assert not success(ball, rim, HALF_WIDTH, DEPTH)[0]


def test_ball_in_the_cup_without_entering_over_the_rim_is_no_success():
    """E.g. tunnelling through the floor: inside at the end, but never above the rim."""
    ball, rim = flight(0.0, apex=-0.01)  # clamped at the floor height, never above the rim
    assert inside(ball, rim, HALF_WIDTH, DEPTH)[0, -1]
    assert not success(ball, rim, HALF_WIDTH, DEPTH)[0]


def test_centred_catch_gets_one_and_succeeds():
    ball, rim = flight(0.0)
    assert reward(ball, rim)[0] == pytest.approx(1.0, abs=1e-12)
    assert success(ball, rim, HALF_WIDTH, DEPTH)[0]


@pytest.mark.parametrize("d", [0.01, 0.03, 0.1, 0.3])
def test_reward_is_exp_minus_100_d_squared(d):
    ball, rim = flight(d)
    assert reward(ball, rim)[0] == pytest.approx(np.exp(-100 * d**2), rel=1e-12)


def test_crossing_is_interpolated_between_steps():
    """The horizontal distance at t_c is interpolated, not taken at either neighbouring step."""
    ball = np.zeros((1, 4, 3))
    ball[0, :, 2] = [-0.1, 0.03, 0.01, -0.03]  # crosses between steps 2 and 3, a = 0.25
    ball[0, :, 1] = [0.0, 0.0, 0.0, 0.08]
    rim = np.zeros_like(ball)
    crossed, t_c, d = crossing(ball, rim)
    assert crossed[0] and t_c[0] == pytest.approx(2.25)
    assert d[0] == pytest.approx(0.02)
    assert reward(ball, rim)[0] == pytest.approx(np.exp(-100 * 0.02**2))


def test_first_downward_crossing_counts_not_the_upward_one():
    ball = np.zeros((1, 6, 3))
    ball[0, :, 2] = [-0.1, 0.05, 0.1, -0.05, 0.05, -0.05]
    ball[0, :, 1] = [0.5, 0.5, 0.5, 0.2, 0.0, 0.0]  # second descent is centred, first is not
    rim = np.zeros_like(ball)
    crossed, t_c, d = crossing(ball, rim)
    assert t_c[0] == pytest.approx(2 + 0.1 / 0.15)
    assert reward(ball, rim)[0] < 0.01


def test_rim_moves_with_the_cup():
    """Distances and heights are relative to the (moving) rim, not to the world."""
    ball, rim = flight(0.02)
    shift = np.array([0.0, 0.3, -0.2])
    assert reward(ball + shift, rim + shift)[0] == pytest.approx(reward(ball, rim)[0])


def test_success_needs_the_whole_last_tenth_inside():
    ball, rim = flight(0.0)
    assert success(ball, rim, HALF_WIDTH, DEPTH)[0]
    ball[0, -5, 1] = 0.06  # the ball is out of the cup for one step at the end
    assert not success(ball, rim, HALF_WIDTH, DEPTH)[0]
    ball2, rim2 = flight(0.0)
    ball2[0, int(0.85 * T)] = [0, 0.3, 0]  # before the last 10 %: does not matter
    assert success(ball2, rim2, HALF_WIDTH, DEPTH)[0]


def test_ball_outside_after_a_miss_fails():
    ball, rim = flight(0.07)  # falls past the cup
    assert 0 < reward(ball, rim)[0] < 0.7
    assert not success(ball, rim, HALF_WIDTH, DEPTH)[0]
    assert not inside(ball, rim, HALF_WIDTH, DEPTH)[0, -1]


def test_score_is_reward_and_success_together():
    """(success() is score()'s second half, so only the returns are compared with reward())"""
    rows = [flight(d) for d in (0.0, 0.03, 0.07, 0.2)]
    ball = np.concatenate([b for b, _ in rows])
    rim = np.concatenate([r for _, r in rows])
    returns, successes = score(ball, rim, HALF_WIDTH, DEPTH)
    np.testing.assert_array_equal(returns, reward(ball, rim))
    assert successes.tolist() == [True, True, False, False]


def test_batch_rows_are_independent():
    rows = [flight(d) for d in (0.0, 0.05, 0.2)]
    ball = np.concatenate([b for b, _ in rows])
    rim = np.concatenate([r for _, r in rows])
    batched = reward(ball, rim)
    single = [reward(b, r)[0] for b, r in rows]
    np.testing.assert_array_equal(batched, single)
