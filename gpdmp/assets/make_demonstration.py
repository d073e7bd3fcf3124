"""Make the synthetic kinesthetic demonstration of ball-in-a-cup at l = 0.37 m.

Writes ``assets/demonstration.csv`` (columns ``t, y, z``: seconds, metres, 500 Hz) and
``assets/demonstration.json`` (how it was made, and what it scores).

There is no robot and no person here, so the demonstration is synthetic, made in three steps:

1. A "teacher" motion: a smooth cup path through via points every 0.4 s (clamped cubic
   spline, at rest at both ends, then held still), found by a seeded cross-entropy search in
   the nominal simulation at 0.37 m for a path that lands the ball, with a penalty on speeds
   above 2 m/s and accelerations above 30 m/s^2 so that it stays a human-like swing.
2. Human imperfection: the person's catching movement is off to one side. A smooth bump
   (Gaussian in time, 0.25 s wide, centred on the catch) is added to the cup's y; its
   amplitude is the smallest on a grid for which the 55-kernel DMP imitation of the result
   still brings the ball above the rim but misses the cup (return in [0.25, 0.75], no
   success) and succeeds in at most 2.5 % of 200 perturbed rollouts (level ``LEVEL``, an
   ad-hoc stream that no learner, calibration or verdict draws from), as in the paper, where
   the imitation missed and RL was needed (issue 16: with the former check, 0 of 10 perturbed
   rollouts, the imitation still succeeded in 14 % of held-out draws at 0.37 m).
3. Recording: physiological tremor (9 Hz, 0.3 mm) and encoder noise (0.05 mm) on both axes,
   sampled at 500 Hz.

Run: ``python assets/make_demonstration.py`` (about 2 minutes; deterministic: reruns rewrite
the same files).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from gpdmp import streams
from gpdmp.constants import DEFAULT_SKILL
from gpdmp.dmp import imitate
from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.environments.ball_in_cup.sim.evaluate import Evaluator
from gpdmp.environments.ball_in_cup.sim.reward import crossing

HERE = Path(__file__).resolve().parent  # writes beside itself: the repository's assets/

LENGTH = 0.37
DT = 0.002            # 500 Hz
MOVE = 2.0            # s of motion
DURATION = 2.4        # s recorded (the person holds the cup still at the end)
KNOTS = np.arange(0.0, MOVE + 1e-9, 0.4)
SEED = 7
MAX_SPEED, MAX_ACC = 2.0, 30.0
# The cup and perturbations the demonstration is made for: the 9 cm ball-in-a-cup toy.
LEVEL = "S1"
CHECK_DRAWS, MAX_CHECK_SUCCESSES = 200, 5
CHECK_STREAM = streams.stream(streams.Purpose.ADHOC, SEED)
OUT_CSV = HERE / "demonstration.csv"
OUT_JSON = HERE / "demonstration.json"


def paths(theta: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Via points ``theta [P, K-1, 2]`` (the first is the origin) -> pos, vel, acc [P, T, 2]."""
    tt = np.minimum(t, MOVE)
    moving = (t <= MOVE)[:, None]
    out = np.zeros((3, theta.shape[0], t.size, 2))
    for p, via in enumerate(theta):
        spline = CubicSpline(KNOTS, np.vstack([[0.0, 0.0], via]), bc_type="clamped")
        out[0, p] = spline(tt)
        out[1, p] = spline(tt, 1) * moving
        out[2, p] = spline(tt, 2) * moving
    return out[0], out[1], out[2]


def search_teacher(ev: Evaluator, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cross-entropy search for via points whose path lands the ball (nominal robot, times t)."""
    n = (len(KNOTS) - 1, 2)
    mean, std = np.zeros(n), np.full(n, 0.12)
    for generation in range(200):
        theta = mean + std * rng.standard_normal((64, *n))
        pos, vel, acc = paths(theta, t)
        res = ev.simulate(LENGTH, pos, vel, traces=True)
        assert res.ball is not None and res.rim is not None  # traces=True
        crossed, _, _ = crossing(res.ball, res.rim)
        height = (res.ball[..., 2] - res.rim[..., 2]).max(axis=1)
        score = np.where(crossed, res.returns + res.successes, np.clip(height, -1, 0))
        score -= np.clip(np.abs(vel).max(axis=(1, 2)) - MAX_SPEED, 0, None)
        score -= 0.05 * np.clip(np.abs(acc).max(axis=(1, 2)) - MAX_ACC, 0, None)
        elite = np.argsort(score)[-8:]
        best = elite[-1]
        if res.successes[best] and score[best] > 1.99:
            print(f"teacher found in generation {generation}", flush=True)
            return theta[best]
        mean = 0.7 * theta[elite].mean(axis=0) + 0.3 * mean
        std = 0.7 * theta[elite].std(axis=0) + 0.3 * std + 0.002
    raise RuntimeError("no teacher path found; change SEED")


def main() -> None:
    rng = np.random.default_rng(SEED)
    t = np.arange(int(round(DURATION / DT)) + 1) * DT
    env = BallInCupEnvironment(level=LEVEL)
    ev = env.evaluator
    # Search on the whole rollout (motion, recorded still part, then the hold).
    t_roll = np.arange(int(round((DURATION + env.hold) / DT)) + 1) * DT
    teacher = search_teacher(ev, t_roll, rng)
    teacher_pos = paths(teacher[None], t)[0][0]
    res = ev.simulate(LENGTH, *paths(teacher[None], t_roll)[:2], traces=True)
    assert res.ball is not None and res.rim is not None  # traces=True
    t_catch = float(np.nanmin(crossing(res.ball, res.rim)[1]) * DT)
    bump = np.exp(-0.5 * ((t - t_catch) / 0.25) ** 2)
    tremor = 3e-4 * np.sin(2 * np.pi * 9.0 * t[:, None] + rng.uniform(0, 2 * np.pi, 2))
    noise = 5e-5 * rng.standard_normal((t.size, 2))
    chosen = None
    for amplitude in np.arange(0.01, 0.301, 0.005):
        demo = teacher_pos + tremor + noise
        demo[:, 0] += amplitude * bump
        demo = np.round(demo, 6)  # check exactly what the CSV will hold (1 um resolution)
        dmp = imitate(t, demo, dims=("y", "z"), n_kernels=55, dt=DT)
        nominal = env.evaluate(dmp.config, dmp.weights[None], {"length": LENGTH})
        perturbed = env.evaluate(dmp.config, np.repeat(dmp.weights[None], CHECK_DRAWS, 0),
                                 {"length": LENGTH}, seed=CHECK_STREAM)
        r = float(nominal.returns[0])
        print(f"bump {amplitude * 100:.1f} cm: imitation return {r:.3f}, "
              f"success {bool(nominal.successes[0])}, perturbed successes "
              f"{int(perturbed.successes.sum())}/{CHECK_DRAWS}", flush=True)
        if (0.25 <= r <= 0.75 and not nominal.successes[0]
                and perturbed.successes.sum() <= MAX_CHECK_SUCCESSES):
            chosen = (amplitude, demo, r, perturbed)
            break
    if chosen is None:
        raise RuntimeError("no bump amplitude gives a near miss; change SEED")
    amplitude, demo, r, perturbed = chosen
    np.savetxt(OUT_CSV, np.column_stack([t, demo]), delimiter=",", header="t,y,z",
               comments="", fmt="%.6f")
    meta = {
        "skill": DEFAULT_SKILL,
        "length": LENGTH,
        "synthetic": True,
        "how": __doc__[__doc__.index("There is no robot"):].strip(),
        "seed": SEED,
        "level": LEVEL,
        "sample_rate_hz": 1 / DT,
        "duration_s": DURATION,
        "catch_time_s": round(t_catch, 3),
        "catch_bump_m": round(float(amplitude), 4),
        "teacher_via_points_m": np.round(teacher, 5).tolist(),
        "imitation": {"n_kernels": 55, "method": "ridge (gpdmp.dmp.imitate default)",
                      "return": round(r, 4), "success": False,
                      "perturbed_check": {"stream": CHECK_STREAM, "draws": CHECK_DRAWS,
                                          "successes": int(perturbed.successes.sum()),
                                          "max_successes": MAX_CHECK_SUCCESSES}},
    }
    OUT_JSON.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {OUT_CSV} and {OUT_JSON}")


if __name__ == "__main__":
    main()
