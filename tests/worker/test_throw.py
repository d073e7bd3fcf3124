"""The throw plugin: its scene (a hand-made throw lands where ballistics says, the grip holds
until the release), its reward and success test, its perturbations and streams, the environment's
checks, the demonstration and one learning run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpdmp import assets, streams
from gpdmp.assets import make_throw_demonstration as demo_maker
from gpdmp.constants import MAX_SEED
from gpdmp.dmp import DMPConfig
from gpdmp.environments.throw.demonstration import imitate_demonstration
from gpdmp.environments.throw.environment import STREAMS, ThrowEnvironment
from gpdmp.environments.throw.sim import perturb, reward
from gpdmp.environments.throw.sim.evaluate import Evaluator
from gpdmp.environments.throw.sim.scene import ThrowSpec
from gpdmp.worker.learn import learn

DT = 0.002
T = 700
RELEASE = 250  # step: the teacher's release time, 0.5 s
G = 9.81


def thrown_at(target: tuple[float, float], steps: int = T) -> tuple[np.ndarray, np.ndarray]:
    """The demonstration generator's teacher throw aimed to pass (drag-free) through
    ``target`` (x, z), as commanded position and velocity [1, T, 2]."""
    t = np.arange(steps) * DT
    speed = 3.0
    for _ in range(20):
        speed = demo_maker.ballistic_speed(demo_maker.teacher(t, speed)[RELEASE],
                                           np.asarray(target))
    pos = demo_maker.teacher(t, speed)
    return pos[None], np.gradient(pos, DT, axis=0)[None]


@pytest.fixture(scope="module")
def vacuum():
    """The scene without air and without perturbations: ballistics holds exactly."""
    ev = Evaluator(ThrowSpec(density=0.0), perturb.NONE, nthread=1)
    yield ev
    ev.close()


@pytest.fixture(scope="module")
def env():
    e = ThrowEnvironment(nthread=1)
    yield e
    e.close()


def test_a_hand_made_throw_lands_where_ballistics_says(vacuum):
    rim = (1.3, 0.1)
    res = vacuum.simulate(rim, *thrown_at((1.25, 0.1 + 0.033)), RELEASE, traces=True)
    assert res.ball is not None and res.hand is not None
    ball, hand = res.ball[0], res.hand[0]
    # Held: the ball rides in the hand until the release (the weld's give is under 1 mm) ...
    assert np.abs(ball[:RELEASE] - hand[:RELEASE]).max() < 1e-3
    # ... and flies free after it: constant horizontal speed, vertical acceleration -g.
    flight = ball[RELEASE + 2:RELEASE + 120]
    acc = np.diff(flight, 2, axis=0) / DT**2
    np.testing.assert_allclose(acc[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(acc[:, 1], -G, rtol=1e-6)
    # Where the parabola from the released state meets the plane z = h + r (the reward's
    # crossing, before anything of the basket can be touched):
    x0, z0 = ball[RELEASE + 1]
    vx, vz = (ball[RELEASE + 2] - ball[RELEASE]) / (2 * DT)
    plane = rim[1] + vacuum.spec.ball_radius
    t_c = (vz + np.sqrt(vz**2 + 2 * G * (z0 - plane))) / G
    crossed, _, dx = reward.crossing(res.ball, np.array([rim[0], plane]), res.release)
    assert crossed[0]
    assert abs(rim[0] + dx[0] - (x0 + vx * t_c)) < 1e-3
    # The teacher aimed 5 cm short of the rim centre: the actuators' tracking (the hand is
    # 1.3 % fast at the release, measured) carries the ball 3.7 cm further, no more.
    assert -0.05 < dx[0] < -0.005


def test_a_throw_into_the_middle_succeeds_and_one_short_of_the_basket_does_not(vacuum):
    rim = (1.2, 0.2)
    into = vacuum.simulate(rim, *thrown_at((1.2, 0.2 + 0.033)), RELEASE, traces=True)
    short = vacuum.simulate(rim, *thrown_at((0.95, 0.2 + 0.033)), RELEASE, traces=True)
    # Aimed at the middle, it enters ~4 cm long (the tracking, as above): reward ~0.92.
    assert into.successes[0] and into.returns[0] > np.exp(-reward.ALPHA * 0.05**2)
    assert into.ball is not None and short.ball is not None
    end = into.ball[0, -1]  # at rest on the basket's floor, inside
    assert abs(end[0] - rim[0]) < vacuum.spec.half_width
    assert end[1] == pytest.approx(rim[1] - vacuum.spec.depth + vacuum.spec.ball_radius,
                                   abs=2e-3)
    assert not short.successes[0] and short.returns[0] < np.exp(-reward.ALPHA * 0.2**2)
    assert short.ball[0, -1, 1] < rim[1] - vacuum.spec.depth  # fell past the basket


def test_reward_on_constructed_flights():
    # Straight down through the rim plane at x = 1.05 (5 cm short of a rim at 1.1); the
    # steps before the release (start) never count, even where they cross the plane.
    z = np.concatenate([np.linspace(-0.5, 0.5, 10), np.linspace(0.5, -0.5, 11)])
    x = np.where(np.arange(21) < 10, 1.1, 1.05)
    ball = np.stack([x, z], axis=1)[None]
    rim = np.array([1.1, 0.0])
    crossed, t_c, dx = reward.crossing(ball, rim, np.array([10]))
    assert crossed[0] and t_c[0] == pytest.approx(15.0) and dx[0] == pytest.approx(-0.05)
    # Never above the plane after the release: the reward is the closest approach's.
    low = np.stack([np.linspace(0.6, 1.6, 21), np.full(21, -0.3)], axis=1)[None]  # x = 1.1 too
    returns, successes = reward.score(low, rim, np.array([0]), 0.1, 0.15, radius=0.0)
    assert not successes[0]
    assert returns[0] == pytest.approx(np.exp(-reward.ALPHA * 0.3**2))
    # In the basket at the end, but it never came through the rim plane: no success.
    inside = np.tile([[1.1, -0.1]], (21, 1))[None]
    assert not reward.score(inside, rim, np.array([0]), 0.1, 0.15, radius=0.0)[1][0]


def test_perturbations_depend_on_stream_and_index_only():
    p = perturb.DEFAULT
    a = perturb.draw(p, 5, np.array([3, 7]), 400, DT)
    b = perturb.draw(p, 5, np.array([7]), 400, DT)
    c = perturb.draw(p, 6, np.array([7]), 400, DT)
    np.testing.assert_array_equal(a.pos[1], b.pos[0])
    assert a.release_shift[1] == b.release_shift[0] and a.drag_factor[1] == b.drag_factor[0]
    assert not np.array_equal(b.pos, c.pos)
    many = perturb.draw(p, 1, np.arange(200), 400, DT)
    assert set(many.release_shift) == set(range(-p.release_jitter, p.release_jitter + 1))
    assert np.all(np.abs(many.mass_factor - 1) <= p.mass_jitter)
    assert 0.5 * p.tracking_std < many.pos[:, 100:].std() < 2 * p.tracking_std
    none = perturb.draw(perturb.NONE, 1, np.arange(3), 400, DT)
    assert not none.pos.any() and not none.release_shift.any()
    assert np.all(none.mass_factor == 1) and np.all(none.drag_factor == 1)


def test_the_streams_never_share_a_draw():
    seeds = (0, MAX_SEED - 1)
    explore = {STREAMS.exploration(s) for s in seeds}
    stop = {STREAMS.stop_test(s) for s in seeds}
    heldout = {STREAMS.heldout(k) for k in (0, 10**6)}
    purposes = [{streams.split(x)[0] for x in ids} for ids in (explore, stop, heldout)]
    assert purposes == [{streams.Purpose.EXPLORATION}, {streams.Purpose.STOP_TEST},
                        {streams.Purpose.HELDOUT}]
    # A draw is keyed by (purpose, number, index): the former collision point differs.
    a = perturb.draw(perturb.DEFAULT, STREAMS.exploration(3), np.array([512]), 400, DT)
    b = perturb.draw(perturb.DEFAULT, STREAMS.stop_test(3), np.array([0]), 400, DT)
    assert not np.array_equal(a.pos, b.pos)


def test_a_heavier_ball_and_thicker_air_change_the_throw_but_a_little(env):
    """Mass and drag perturbations act (through the drag on the ball) and stay small: the
    landing moves by millimetres, not centimetres (the grip's constants follow the mass)."""
    dmp = imitate_demonstration()
    ev = env.evaluator
    w = np.repeat(dmp.weights[None], 2, axis=0)
    pos, vel = env.controls(dmp.config, w)
    rim = (1.2, 0.15)
    rim_plane = np.array([1.2, 0.15 + ev.spec.ball_radius])
    nominal = ev.simulate(rim, pos[:1], vel[:1], env.release_step(dmp.config), traces=True)
    base = reward.crossing(nominal.ball, rim_plane, nominal.release)[2][0]
    for only in (perturb.Perturbation(tracking_std=0.0, release_jitter=0, mass_jitter=0.3,
                                      drag_jitter=0.0),
                 perturb.Perturbation(tracking_std=0.0, release_jitter=0, mass_jitter=0.0,
                                      drag_jitter=0.3)):
        ev.perturbation = only
        try:
            res = ev.simulate(rim, pos, vel, env.release_step(dmp.config), seed=1, traces=True)
        finally:
            ev.perturbation = perturb.DEFAULT
        shift = reward.crossing(res.ball, rim_plane, res.release)[2] - base
        assert 1e-5 < np.abs(shift).max() < 0.01, (only, shift)


def test_the_environment_checks_tasks_and_primitives(env):
    config = imitate_demonstration().config
    env.check_config(config)
    env.check_task({"distance": 1.2, "height": 0.15})
    for task, match in (({"length": 0.3}, "throw task"),
                        ({"distance": 1.2}, "throw task"),
                        ({"distance": 0.1, "height": 0.0}, "too short"),
                        ({"distance": 1.2, "height": -0.9}, "below the ground"),
                        ({"distance": float("nan"), "height": 0.0}, "finite")):
        with pytest.raises(ValueError, match=match):
            env.check_task(task)
    for change, match in (({"dims": ("y", "z")}, "dims"), ({"dt": 0.004}, "timestep"),
                          ({"duration": 0.4}, "release time")):
        bad = DMPConfig(**{**config.to_dict(), **change})
        with pytest.raises(ValueError, match=match):
            env.check_config(bad)


def test_the_skill_definition_is_the_imitated_demonstrations_and_it_misses(env):
    definition = json.loads(assets.path("skills", "throw.json").read_text())
    dmp = imitate_demonstration()
    assert DMPConfig.from_dict(definition["dmp"]) == dmp.config
    assert [p["name"] for p in definition["parameters"]] == ["distance", "height"]
    meta = json.loads(assets.path("throw_demonstration.json").read_text())
    res = env.evaluate(dmp.config, dmp.weights[None], meta["task"])
    assert not res.successes[0] and 0.2 <= res.returns[0] <= 0.75
    assert res.returns[0] == pytest.approx(meta["imitation"]["return"], abs=1e-3)


def test_learning_from_the_demonstration_converges(env):
    dmp = imitate_demonstration()
    out = learn(env, dmp, {"distance": 1.2, "height": 0.15}, seed=0, max_rollouts=300)
    assert out.converged and out.success
    assert out.rollouts > 11  # the demonstration misses: it had to learn


def test_the_experiments_verdict_rule():
    from gpdmp.environments.throw.verdict import verdict

    assert verdict([0.9, 0.8], [0.7, 0.7]) == "better"
    assert verdict([0.9, 0.75], [0.7, 0.7]) == "no clear difference"  # 0.05 on seed 1
    assert verdict([0.5], [0.6]) == "worse"
    assert verdict([0.5, 0.9], [0.7, 0.7]) == "no clear difference"
    with pytest.raises(ValueError):
        verdict([0.5], [0.5, 0.6])
