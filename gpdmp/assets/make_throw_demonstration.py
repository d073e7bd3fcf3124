"""Make the synthetic demonstration of the throw skill, aimed at a basket at (1.2 m, 0.15 m).

Writes ``assets/throw_demonstration.csv`` (columns ``t, x, z``: seconds, metres, 500 Hz) and
``assets/throw_demonstration.json`` (how it was made, and what it scores).

There is no robot and no person here, so the demonstration is synthetic, made in three steps:

1. A "teacher" throw: a wind-up (minimum-jerk, 0.35 s) back and down to (-0.15, -0.15) m, then
   a straight throw at 45 degrees whose speed is a sin^2 bell 0.3 s long peaking at the release
   time (0.5 s), where the hand's acceleration is zero, then at rest. The peak speed is the
   drag-free ballistic speed that lands the ball on an aimed point.
2. Human imperfection: the person misjudges the distance. The aimed point is the basket's rim
   centre moved towards the thrower; the shortfall is the smallest on a 1 cm grid for which
   the DMP imitation of the result misses the basket on the nominal robot with a return in
   [0.2, 0.75], and also in 10 perturbed rollouts, so that learning is needed (as for
   ball-in-cup's demonstration).
3. Recording: physiological tremor (9 Hz, 0.3 mm) and encoder noise (0.05 mm) on both axes,
   sampled at 500 Hz, rounded to 1 um.

Run: ``python assets/make_throw_demonstration.py`` (a few seconds; deterministic: reruns
rewrite the same files).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gpdmp.dmp import imitate
from gpdmp.environments.throw.demonstration import N_KERNELS
from gpdmp.environments.throw.environment import DIMS, RELEASE_TIME, ThrowEnvironment

HERE = Path(__file__).resolve().parent  # writes beside itself: the repository's assets/

TASK = {"distance": 1.2, "height": 0.15}
DT = 0.002
DURATION = 0.8        # s recorded
WINDUP = np.array([-0.15, -0.15])   # m
WINDUP_END = 0.35     # s
THROW = 0.3           # s: the speed bell's length, centred on the release
ANGLE = np.pi / 4
G = 9.81
SEED = 11
OUT_CSV = HERE / "throw_demonstration.csv"
OUT_JSON = HERE / "throw_demonstration.json"


def teacher(t: np.ndarray, speed: float) -> np.ndarray:
    """Hand positions [T, 2] (m) of the teacher's throw with peak speed ``speed`` (m/s)."""
    u = np.array([np.cos(ANGLE), np.sin(ANGLE)])
    s = np.clip(t / WINDUP_END, 0, 1)
    windup = (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * WINDUP[None]
    r = np.clip((t - (RELEASE_TIME - THROW / 2)) / THROW, 0, 1)
    travel = speed * THROW * (r / 2 - np.sin(2 * np.pi * r) / (4 * np.pi))
    return windup + travel[:, None] * u[None]


def ballistic_speed(release: np.ndarray, target: np.ndarray) -> float:
    """Drag-free release speed (m/s) at ANGLE from ``release`` through ``target`` (x, z)."""
    dx, dz = target - release
    return float(np.sqrt(G * dx**2 / (2 * np.cos(ANGLE) ** 2 * (dx * np.tan(ANGLE) - dz))))


def main() -> None:
    rng = np.random.default_rng(SEED)
    t = np.arange(int(round(DURATION / DT)) + 1) * DT
    rim = np.array([TASK["distance"], TASK["height"]])
    tremor = 3e-4 * np.sin(2 * np.pi * 9.0 * t[:, None] + rng.uniform(0, 2 * np.pi, 2))
    noise = 5e-5 * rng.standard_normal((t.size, 2))
    env = ThrowEnvironment(nthread=1)
    k_release = int(round(RELEASE_TIME / DT))
    chosen = None
    try:
        for shortfall in np.arange(0.0, 0.401, 0.01):
            aim = rim - np.array([shortfall, 0.0])
            # The release point depends on the speed (the hand has travelled a quarter of
            # speed * THROW by then): iterate to the fixed point.
            speed = 3.0
            for _ in range(20):
                speed = ballistic_speed(teacher(t, speed)[k_release], aim)
            demo = np.round(teacher(t, speed) + tremor + noise, 6)
            dmp = imitate(t, demo, dims=DIMS, n_kernels=N_KERNELS, dt=DT)
            nominal = env.evaluate(dmp.config, dmp.weights[None], TASK)
            perturbed = env.evaluate(dmp.config, np.repeat(dmp.weights[None], 10, 0), TASK,
                                     seed=0)
            r = float(nominal.returns[0])
            print(f"shortfall {shortfall * 100:.0f} cm: speed {speed:.3f} m/s, imitation return "
                  f"{r:.3f}, success {bool(nominal.successes[0])}, perturbed successes "
                  f"{int(perturbed.successes.sum())}/10", flush=True)
            if 0.2 <= r <= 0.75 and not nominal.successes[0] and not perturbed.successes.any():
                chosen = (shortfall, speed, demo, r, perturbed)
                break
    finally:
        env.close()
    if chosen is None:
        raise RuntimeError("no shortfall gives a near miss")
    shortfall, speed, demo, r, perturbed = chosen
    np.savetxt(OUT_CSV, np.column_stack([t, demo]), delimiter=",", header="t,x,z",
               comments="", fmt="%.6f")
    meta = {
        "skill": "throw",
        "task": TASK,
        "synthetic": True,
        "how": __doc__[__doc__.index("There is no robot"):].strip(),
        "seed": SEED,
        "sample_rate_hz": 1 / DT,
        "duration_s": DURATION,
        "release_time_s": RELEASE_TIME,
        "shortfall_m": round(float(shortfall), 3),
        "peak_speed_m_s": round(speed, 4),
        "imitation": {"n_kernels": N_KERNELS, "method": "ridge (gpdmp.dmp.imitate default)",
                      "return": round(r, 4), "success": False,
                      "perturbed_returns": np.round(perturbed.returns, 3).tolist()},
    }
    OUT_JSON.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {OUT_CSV} and {OUT_JSON}")


if __name__ == "__main__":
    main()
