"""Calibration of the simulation against the paper's two baselines only (issue 9, part 1).

For each candidate level (``gpdmp.environments.ball_in_cup.sim.levels``) and each calibration seed:

1. learn 0.37 m from the imitated demonstration (``gpdmp.worker.learn.learn``, cap 400);
2. the held-out validity range of that single policy (paper: 35-38 cm);
3. learn 0.40 m starting from that 0.37 m policy (paper: 97 rollouts, 11 initial included).

Nothing else is measured here: the calibration must not see the claims being tested.
Calibration seeds (``SEEDS``) are disjoint from the experiments' seeds (0, 1, ...), so no
experiment reuses a calibration run.

Choice rule (fixed before the measurement): the level with the smallest
|lo - 0.35| + |hi - 0.38| (median range ends, m) + 0.01 * |log2(median exploration rollouts
at 0.40 / 97)|, i.e. a factor 2 in the cost of learning weighs as much as 1 cm of range; a
level whose 0.40 m runs mostly hit the cap is scored with the cap.

``python -m gpdmp.environments.ball_in_cup.experiments.calibration OUT.json [LEVEL ...]`` runs it
(two processes).
"""

from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from gpdmp.constants import MAX_ROLLOUTS
from gpdmp.environments.ball_in_cup.experiments.common import (
    grid,
    learned_summary,
    range_stats,
    stats,
    sweep,
    valid_range,
)

SEEDS = (100, 101, 102)
CAP = MAX_ROLLOUTS
PAPER_RANGE = (0.35, 0.38)
PAPER_ROLLOUTS_040 = 97
LENGTHS = grid(0.32, 0.42, 0.01)
STREAMS, DRAWS = 2, 10


def one_run(level: str, seed: int) -> dict:
    """Both baseline figures for one level and one seed."""
    from gpdmp.dmp import DMP
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.learn import learn

    env = BallInCupEnvironment(level=level, nthread=1)
    try:
        t0 = time.perf_counter()
        base = learn(env, imitate_demonstration(), {"length": 0.37}, seed=seed,
                     max_rollouts=CAP)
        sw = sweep(env, base.config, base.weights, LENGTHS, streams=STREAMS, draws=DRAWS)
        restart = learn(env, DMP(base.config, base.weights), {"length": 0.40}, seed=seed,
                        max_rollouts=CAP)
        return {"level": level, "seed": seed, "learn_037": learned_summary(base),
                "sweep_037": sw, "range_037": valid_range(sw, 0.37),
                "learn_040_from_037": learned_summary(restart),
                "wall_s": round(time.perf_counter() - t0, 1)}
    finally:
        env.close()


def score(row: dict) -> float:
    """The choice rule of the module docstring for one level's summary row."""
    lo, hi = row["range_037"]["lo"].get("median"), row["range_037"]["hi"].get("median")
    range_err = 1.0 if lo is None else abs(lo - PAPER_RANGE[0]) + abs(hi - PAPER_RANGE[1])
    cost = row["rollouts_040"]["median"]
    return range_err + 0.01 * abs(math.log2(cost / PAPER_ROLLOUTS_040))


def summarize(level: str, runs: list[dict]) -> dict:
    from gpdmp.environments.ball_in_cup.sim.levels import get_level

    row = {"level": get_level(level).to_dict(),
           "range_037": range_stats([r["range_037"] for r in runs]),
           "rollouts_040": stats([r["learn_040_from_037"]["exploration_rollouts"]
                                  for r in runs]),
           "stop_test_rollouts_040": stats([r["learn_040_from_037"]["stop_test_rollouts"]
                                            for r in runs]),
           "converged_040": sum(r["learn_040_from_037"]["converged"] for r in runs),
           "rollouts_037": stats([r["learn_037"]["exploration_rollouts"] for r in runs]),
           "rate_037_at_037": stats([r["sweep_037"]["rates"][LENGTHS.index(0.37)]
                                     for r in runs]),
           "runs": runs}
    row["score"] = score(row)
    return row


def calibrate(levels: list[str], seeds=SEEDS, workers: int = 2) -> dict:
    """Run the calibration; returns the table (one row per level) and the chosen level."""
    t0 = time.perf_counter()
    jobs = [(lv, s) for lv in levels for s in seeds]
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(one_run, *zip(*jobs, strict=True)))
    rows = [summarize(lv, [r for r in results if r["level"] == lv]) for lv in levels]
    chosen = min(rows, key=lambda r: r["score"])["level"]["name"]
    return {"paper": {"range_037": list(PAPER_RANGE), "rollouts_040": PAPER_ROLLOUTS_040},
            "seeds": list(seeds), "cap": CAP, "lengths": LENGTHS, "streams": STREAMS,
            "draws": DRAWS, "rule": __doc__.split("Choice rule")[1].split("``python")[0].strip(),
            "rows": rows, "chosen": chosen, "wall_s": round(time.perf_counter() - t0, 1)}


if __name__ == "__main__":
    from gpdmp.environments.ball_in_cup.sim.levels import LEVELS

    out = sys.argv[1]
    levels = sys.argv[2:] or list(LEVELS)
    result = calibrate(levels)
    with open(out, "w") as f:
        json.dump(result, f, indent=1)
    for row in result["rows"]:
        print(row["level"]["name"], row["range_037"], row["rollouts_040"],
              row["converged_040"], round(row["score"], 4))
    print("chosen", result["chosen"], "wall", result["wall_s"])
