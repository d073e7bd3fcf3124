"""gpdmp.streams: no (purpose, stream, index) shares a draw with another (issue 16).

The former seeding ``default_rng([stream, index])`` made exploration draw 512 of stream s the
first stop-test draw (stream 2**41 + s) and draw 1024 of stream k the first held-out draw
(stream 2**42 + k); these are the points checked here, with the real ball-in-cup draws.
"""

from __future__ import annotations

import numpy as np
import pytest

from gpdmp import streams
from gpdmp.environments.ball_in_cup.environment import STREAMS, calibration_stream
from gpdmp.environments.ball_in_cup.sim import perturb

P = streams.Purpose


def first_numbers(stream_id: int, index: int) -> np.ndarray:
    return streams.draw_rng(stream_id, index).standard_normal(8)


def test_the_old_seeding_collided_at_these_points():
    """The premise of the test: the former keys really were equal there."""
    old = [np.random.default_rng(k).standard_normal(4)
           for k in ([5, 512], [2**41 + 5, 0], [7, 1024], [2**42 + 7, 0])]
    np.testing.assert_array_equal(old[0], old[1])
    np.testing.assert_array_equal(old[2], old[3])


@pytest.mark.parametrize("index", [512, 1024, 2**32, 2**32 + 1, 2**40])
def test_former_collision_points_are_distinct(index):
    for s in (0, 5, 7, 2**31):
        a = first_numbers(STREAMS.exploration(s), index)
        for other in (STREAMS.stop_test(s), STREAMS.heldout(s), calibration_stream(s),
                      STREAMS.exploration(s + 1)):
            for j in (0, 1, index % 2**32, index // 2**32):
                assert not np.array_equal(a, first_numbers(other, j))
        if index >= 2**32:  # its low word alone is another index of the same stream
            assert not np.array_equal(a, first_numbers(STREAMS.exploration(s), index % 2**32))


def test_keys_are_fixed_length_and_injective():
    keys = {tuple(streams.key(p, n, i)) for p in P for n in (0, 1, 2**32, 2**39)
            for i in (0, 1, 512, 2**32, 2**63)}
    assert len(keys) == len(P) * 4 * 5
    assert {len(k) for k in keys} == {6} and all(0 <= w < 2**32 for k in keys for w in k)


def test_purposes_do_not_share_draws():
    draws = {}
    for p in (P.ADHOC, P.EXPLORATION, P.STOP_TEST, P.HELDOUT, P.CALIBRATION):
        for n in range(3):
            for i in range(3):
                draws[(p, n, i)] = first_numbers(streams.stream(p, n), i).tobytes()
    for n in range(3):
        draws[(P.POWER, n, 0)] = streams.power_rng(n).standard_normal(8).tobytes()
    assert len(set(draws.values())) == len(draws)


def test_power_noise_is_not_the_first_exploration_draw():
    """PoWER's generator used to be default_rng(seed), the generator of exploration draw 0."""
    for seed in (0, 3):
        assert not np.array_equal(streams.power_rng(seed).standard_normal(8),
                                  first_numbers(STREAMS.exploration(seed), 0))


def test_perturbation_draws_follow_the_keys():
    a = perturb.draw(perturb.S1, STREAMS.exploration(3), np.array([512]), 100, 0.002)
    b = perturb.draw(perturb.S1, STREAMS.stop_test(3), np.array([0]), 100, 0.002)
    assert not np.array_equal(a.pos, b.pos)
    again = perturb.draw(perturb.S1, STREAMS.exploration(3), np.array([7, 512]), 100, 0.002)
    np.testing.assert_array_equal(again.pos[1], a.pos[0])  # a draw depends on (stream, index)


def test_bad_ids_are_refused():
    for bad in (-1, int(P.POWER) << streams.NUMBER_BITS):
        with pytest.raises(ValueError, match="stream id"):
            streams.split(bad)
    with pytest.raises(ValueError, match="stream number"):
        streams.stream(P.HELDOUT, 2**40)
    with pytest.raises(ValueError, match="draw index"):
        streams.key(P.HELDOUT, 0, 2**64)
