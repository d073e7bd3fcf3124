"""Calibration of the simulated robot against the paper's premise and its two baselines
(issue 16), as the preregistered protocol (``protocol.json``, section ``calibration``) says.

For each candidate level:

0. the premise: the imitated demonstration's success at 0.37 m on 200 calibration draws
   (the paper: "the reproduced movement did not put the ball back into the cup");

and for each calibration seed:

1. learn 0.37 m from the imitated demonstration (``gpdmp.worker.learn.learn``, cap 400): its
   exploration rollouts (11 initial included) are the premise's "RL is needed";
2. the held-out validity range of that policy on calibration draws (paper: 35-38 cm);
3. learn 0.40 m starting from that 0.37 m policy (paper: 97 rollouts, 11 initial included).

Every draw is a calibration draw (``calibration_stream(k)``) or a learning draw of a
calibration seed (100..107), disjoint from every verdict draw of the experiments. The choice
rule is the protocol's ``choice_rule``, implemented by :func:`choose`.

``python -m gpdmp.environments.ball_in_cup.experiments.calibration OUT.json [LEVEL ...]`` runs
it (two processes, a progress line per finished run).
"""

from __future__ import annotations

import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

import numpy as np

from gpdmp.environments.ball_in_cup.experiments import protocol
from gpdmp.environments.ball_in_cup.experiments.common import (
    grid,
    imitation_at,
    learned_summary,
    range_stats,
    stats,
    sweep,
    valid_range,
)

SPEC = protocol.load()["calibration"]
SEEDS = tuple(SPEC["seeds"])
CAP = SPEC["cap"]
PAPER_RANGE = tuple(SPEC["paper"]["range_037"])
PAPER_ROLLOUTS_040 = SPEC["paper"]["rollouts_040"]
LENGTHS = grid(*SPEC["sweep_lengths"])
PREMISE = SPEC["premise"]


def imitation(level: str) -> dict:
    """The premise's first half: the imitated demonstration at 0.37 m on calibration stream 0."""
    from gpdmp.environments.ball_in_cup.environment import calibration_stream

    return {"level": level,
            **imitation_at(level, calibration_stream(0), SPEC["imitation_draws"])}


def one_run(level: str, seed: int) -> dict:
    """Steps 1-3 for one level and one calibration seed."""
    from gpdmp.dmp import DMP
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
    from gpdmp.environments.ball_in_cup.environment import (
        BallInCupEnvironment,
        calibration_stream,
    )
    from gpdmp.worker.learn import learn

    env = BallInCupEnvironment(level=level, nthread=1)
    try:
        t0 = time.perf_counter()
        base = learn(env, imitate_demonstration(), {"length": 0.37}, seed=seed,
                     max_rollouts=CAP)
        # Calibration streams 1..sweep_streams (stream 0 is the imitation check's).
        sw = sweep(env, base.config, base.weights, LENGTHS, streams=SPEC["sweep_streams"],
                   draws=SPEC["sweep_draws"], stream_of=lambda k: calibration_stream(k + 1))
        restart = learn(env, DMP(base.config, base.weights), {"length": 0.40}, seed=seed,
                        max_rollouts=CAP)
        return {"level": level, "seed": seed, "learn_037": learned_summary(base),
                "sweep_037": sw, "range_037": valid_range(sw, 0.37),
                "learn_040_from_037": learned_summary(restart),
                "wall_s": round(time.perf_counter() - t0, 1)}
    finally:
        env.close()


def score(row: dict) -> float:
    """The baseline distance of the choice rule for one level's summary row."""
    lo, hi = row["range_037"]["lo"].get("median"), row["range_037"]["hi"].get("median")
    range_err = 1.0 if lo is None else abs(lo - PAPER_RANGE[0]) + abs(hi - PAPER_RANGE[1])
    cost = row["rollouts_040"]["median"]
    return range_err + 0.01 * abs(math.log2(cost / PAPER_ROLLOUTS_040))


def premise(row: dict) -> dict:
    """The three premise conditions of the choice rule for one level's row."""
    rollouts = [r["learn_037"]["exploration_rollouts"] for r in row["runs"]]
    at_floor = sum(x <= PREMISE["floor"] for x in rollouts)
    checks = {"imitation_fails": row["imitation"]["rate"] <= PREMISE["imitation_success_max"],
              "rl_needed": float(np.median(rollouts)) >= PREMISE["rollouts_037_median_min"],
              "few_at_floor": at_floor <= PREMISE["at_floor_max"]}
    return {**checks, "at_floor": at_floor, "met": all(checks.values())}


def summarize(level: str, runs: list[dict], imit: dict) -> dict:
    from gpdmp.environments.ball_in_cup.sim.levels import get_level

    runs = sorted(runs, key=lambda r: r["seed"])
    row = {"level": get_level(level).to_dict(), "imitation": imit,
           "range_037": range_stats([r["range_037"] for r in runs]),
           "rollouts_040": stats([r["learn_040_from_037"]["exploration_rollouts"]
                                  for r in runs]),
           "stop_test_rollouts_040": stats([r["learn_040_from_037"]["stop_test_rollouts"]
                                            for r in runs]),
           "converged_040": sum(r["learn_040_from_037"]["converged"] for r in runs),
           "rollouts_037": stats([r["learn_037"]["exploration_rollouts"] for r in runs]),
           "stop_test_rollouts_037": stats([r["learn_037"]["stop_test_rollouts"]
                                            for r in runs]),
           "rate_037_at_037": stats([r["sweep_037"]["rates"][LENGTHS.index(0.37)]
                                     for r in runs]),
           "runs": runs}
    row["premise"] = premise(row)
    row["score"] = score(row)
    return row


def choose(rows: list[dict]) -> str:
    """The protocol's choice rule: among levels meeting the premise the smallest score; if
    none does, the most premise conditions met, then the smallest score."""
    def key(row: dict) -> tuple[int, float]:
        met = sum(bool(row["premise"][c]) for c in ("imitation_fails", "rl_needed",
                                                    "few_at_floor"))
        return (-met, row["score"])
    return min(rows, key=key)["level"]["name"]


def calibrate(levels: list[str], seeds=SEEDS, workers: int = 2) -> dict:
    """Run the calibration; returns the table (one row per level) and the chosen level."""
    t0 = time.perf_counter()
    jobs = [(lv, s) for lv in levels for s in seeds]
    results: list[dict] = []
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        imits = dict(zip(levels, pool.map(imitation, levels), strict=True))
        for lv, im in imits.items():
            print(f"{lv}: imitation succeeds in {im['successes']}/{im['draws']} calibration "
                  f"draws at 0.37 m", flush=True)
        futures = [pool.submit(one_run, lv, s) for lv, s in jobs]
        for done, fut in enumerate(as_completed(futures), 1):
            r = fut.result()
            results.append(r)
            a, b = r["learn_037"], r["learn_040_from_037"]
            print(f"[{done}/{len(jobs)}] {r['level']} seed {r['seed']}: 0.37 m in "
                  f"{a['exploration_rollouts']} (+{a['stop_test_rollouts']} stop test), range "
                  f"{r['range_037']}, 0.40 m from it in {b['exploration_rollouts']} "
                  f"(+{b['stop_test_rollouts']}), {r['wall_s']} s, "
                  f"{time.perf_counter() - t0:.0f} s in all", flush=True)
    rows = [summarize(lv, [r for r in results if r["level"] == lv], imits[lv])
            for lv in levels]
    chosen = choose(rows)
    return {"protocol": protocol.record(),
            "paper": {"range_037": list(PAPER_RANGE), "rollouts_040": PAPER_ROLLOUTS_040},
            "seeds": list(seeds), "cap": CAP, "lengths": LENGTHS,
            "streams": SPEC["sweep_streams"], "draws": SPEC["sweep_draws"],
            "imitation_draws": SPEC["imitation_draws"], "premise": PREMISE,
            "rule": SPEC["choice_rule"], "rows": rows, "chosen": chosen,
            "premise_met": next(r for r in rows if r["level"]["name"] == chosen)["premise"]["met"],
            "wall_s": round(time.perf_counter() - t0, 1)}


if __name__ == "__main__":
    out = sys.argv[1]
    levels = sys.argv[2:] or list(SPEC["levels"])
    result = calibrate(levels)
    with open(out, "w") as f:
        json.dump(result, f, indent=1)
    for row in result["rows"]:
        print(row["level"]["name"], "imitation", row["imitation"]["successes"],
              "0.37:", row["rollouts_037"], row["range_037"], "0.40:", row["rollouts_040"],
              row["converged_040"], "premise", row["premise"], round(row["score"], 4))
    print("chosen", result["chosen"], "premise met", result["premise_met"], "wall",
          result["wall_s"])
