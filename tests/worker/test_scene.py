"""The generated MJCF scene: loads, hangs the ball at the string length, tracks the cup."""

import mujoco
import numpy as np
import pytest

from gpdmp.environments.ball_in_cup.sim.scene import (
    BALL,
    RIM,
    STRING,
    CupSpec,
    build_mjcf,
    check_length,
    load_scene,
)


@pytest.mark.parametrize("length", [0.30, 0.33, 0.37, 0.41, 0.45])
def test_ball_hangs_at_rest_at_string_length(length):
    spec = CupSpec(length)
    mj_model = load_scene(spec)
    data = mujoco.MjData(mj_model)
    for _ in range(500):  # 1 s
        mujoco.mj_step(mj_model, data)
    anchor = data.sensordata[RIM] + np.array([0.0, 0.0, spec.anchor_z])
    distance = np.linalg.norm(data.sensordata[BALL] - anchor)
    assert abs(distance - length) < 5e-4  # the taut string gives less than 0.5 mm
    assert abs(data.sensordata[STRING] - length) < 5e-4
    assert np.abs(data.qvel).max() < 1e-3  # at rest, not oscillating
    assert sum(w.number for w in data.warning) == 0


def test_model_options_reach_the_mjcf():
    spec = CupSpec(0.40, half_width=0.04, ball_mass=0.03, cup_mass=0.5, timestep=0.001)
    mj_model = load_scene(spec)
    assert mj_model.opt.timestep == 0.001
    assert mj_model.tendon_range[0, 1] == pytest.approx(0.40)
    assert mj_model.body("ball").mass[0] == pytest.approx(0.03)
    assert mj_model.body("cup").mass[0] == pytest.approx(0.5)
    assert mj_model.geom("cup_wall_right").pos[1] == pytest.approx(0.04 + 0.005)
    # critical damping of the velocity actuators follows the cup mass
    assert mj_model.actuator("vel_y").gainprm[0] == pytest.approx(2 * np.sqrt(1e4 * 0.5))
    assert "$" not in build_mjcf(spec)


@pytest.mark.parametrize("bad", [0.0, -0.37, float("nan"), float("inf"), 0.01, "abc"])
def test_lengths_the_scene_cannot_model_are_rejected(bad):
    """Not a number, or no longer than the ball's radius (0.02 m): the ball would start in the
    cup's floor."""
    with pytest.raises(ValueError, match="length"):
        CupSpec(bad)
    with pytest.raises(ValueError, match="length"):
        check_length(bad, 0.02)


def test_the_scene_checks_physics_only():
    """A 5 m string is physics the scene models; whether it is ball-in-cup is the skill's
    limits ([0.2, 0.6] m), checked by the service and by `gpdmp-worker learn` (test_cli)."""
    assert check_length(5.0, 0.02) == 5.0 and CupSpec(5.0).length == 5.0


def test_string_goes_slack_when_the_cup_drops():
    """Drop the cup faster than gravity: the string slackens (length < l), never stretches."""
    spec = CupSpec(0.37)
    mj_model = load_scene(spec)
    data = mujoco.MjData(mj_model)
    lengths = []
    for k in range(150):
        t = (k + 1) * mj_model.opt.timestep
        data.ctrl[:] = [0.0, -10.0 * t * t, 0.0, -20.0 * t]  # 2 g downward
        mujoco.mj_step(mj_model, data)
        lengths.append(data.sensordata[STRING])
    assert min(lengths) < 0.37 - 0.05
    assert max(lengths) < 0.37 + 1e-3


def test_cup_tracks_a_fast_swing(env):
    """Position + velocity actuators track a 1.4 m/s swing within a few millimetres."""
    t = np.arange(1501) * env.evaluator.dt
    w = 2 * np.pi / 0.8
    pos = np.zeros((1, t.size, 2))
    vel = np.zeros_like(pos)
    pos[0, :, 0] = 0.18 * np.sin(w * t)
    vel[0, :, 0] = 0.18 * w * np.cos(w * t)
    pos[0, :, 1] = 0.05 * (1 - np.cos(w * t))
    vel[0, :, 1] = 0.05 * w * np.sin(w * t)
    res = env.evaluator.simulate(0.37, pos, vel, traces=True)
    error = np.abs(res.rim[0, :, 1:] - pos[0])
    assert np.abs(vel).max() > 1.4
    assert error.max() < 0.004
    assert not res.unstable[0]
