"""Shared measurement protocol of the experiments: held-out verdicts, rollout accounting, stats.

- Held-out validity: a policy's success rate at a length is measured on ``streams`` held-out
  perturbation streams (``gpdmp.environments.ball_in_cup.environment.STREAMS.heldout(k)``)
  of ``draws`` rollouts each, never seen by any learner; it is *valid* there when the success
  rate is at least ``VALID_RATE`` (``gpdmp.campaign.VALID_RATE``, the one threshold). The
  paper's test (10 consecutive successes) passes a policy of true rate p with probability p^10
  (0.35 at p = 0.9); a rate over several streams is the steadier verdict, and each stream's
  pass/fail of the paper's test is reported beside it.
- A validity range is the contiguous run of valid lengths around a reference length; the widest
  run is a campaign's coverage (``gpdmp.campaign.coverage``, the same runs).
- Learning numbers: exploration rollouts (the paper's count, 11 initial included) and stopping
  test rollouts are reported separately, and their sum; a run that hits the cap counts as
  ">= cap" (its number is the cap, with ``converged`` false).
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence

import numpy as np

from gpdmp.campaign import VALID_RATE, valid_runs
from gpdmp.constants import N_VALIDITY
from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.worker.learn import Learned

__all__ = ["VALID_RATE", "grid", "imitation_at", "learned_summary", "n_valid", "range_stats",
           "stats", "sweep", "valid_range"]


def grid(lo: float, hi: float, step: float) -> list[float]:
    """Lengths lo..hi (m) in ``step`` steps, rounded to 0.1 mm."""
    n = int(round((hi - lo) / step))
    return [round(lo + i * step, 4) for i in range(n + 1)]


def sweep(env: BallInCupEnvironment, config, weights: np.ndarray,
          lengths: Sequence[float] | np.ndarray, *,
          streams: int, draws: int, stream_of: Callable[[int], int] | None = None) -> dict:
    """Held-out success rates of one policy ``weights [2, N]`` at each length (m), on
    ``streams`` held-out streams (or ``stream_of(k)``, e.g. calibration streams) of ``draws``."""
    rates, passes = [], []
    for length in lengths:
        ok = env.heldout_successes(config, weights, float(length), streams, draws, stream_of)
        rates.append(float(ok.mean()))
        # The paper's test on each stream: its first N_VALIDITY draws all succeed.
        passes.append(int(ok[:, :N_VALIDITY].all(axis=1).sum()))
    valid = [r >= VALID_RATE for r in rates]
    return {"lengths": [float(x) for x in lengths], "rates": rates, "valid": valid,
            "paper_test_passed_streams": passes, "streams": streams, "draws": draws}


def valid_range(result: dict, at: float | None = None) -> list[float] | None:
    """[lo, hi] (m): the contiguous valid run containing ``at`` (None = the widest run: the
    coverage of ``gpdmp.campaign.coverage``)."""
    runs = valid_runs(result["lengths"], result["valid"])
    if at is not None:
        runs = [r for r in runs if r[0] - 1e-9 <= at <= r[1] + 1e-9]
    if not runs:
        return None
    widest = max(runs, key=lambda r: r[1] - r[0])
    return list(widest)


def n_valid(result: dict) -> int:
    """Number of valid lengths in a sweep."""
    return int(sum(result["valid"]))


def learned_summary(out: Learned, wall: float | None = None) -> dict:
    """The JSON of one learning run (no weights)."""
    d = {"length": out.task["length"], "seed": out.seed, "converged": out.converged,
         "exploration_rollouts": out.rollouts, "stop_test_rollouts": out.check_rollouts,
         "total_rollouts": out.total_rollouts, "stop_tests": out.stop_tests,
         "nominal_return": out.reward, "nominal_success": out.success,
         "unstable": out.unstable,
         "curve": [[int(i), round(float(r), 4), round(float(b), 4)] for i, r, b in out.curve]}
    if wall is not None:
        d["wall_s"] = round(wall, 2)
    return d


def stats(values: Sequence[float | None]) -> dict:
    """Median and range of numbers (None entries, e.g. 'no valid range', are counted apart)."""
    vals = [float(v) for v in values if v is not None]
    out: dict[str, float] = {"n": len(values), "n_missing": len(values) - len(vals)}
    if vals:
        out.update(median=statistics.median(vals), min=min(vals), max=max(vals))
    return out


def range_stats(ranges: Sequence[list[float] | None]) -> dict:
    """Median and range of the lower and upper ends of validity ranges over seeds."""
    return {"lo": stats([r[0] if r else None for r in ranges]),
            "hi": stats([r[1] if r else None for r in ranges]),
            "none": sum(r is None for r in ranges)}


def imitation_at(level: str | None, stream: int, draws: int, length: float = 0.37) -> dict:
    """The paper's premise on one stream: the imitated demonstration's successes at ``length``
    on draws 0..draws-1 of ``stream``, beside its unperturbed return."""
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration

    env = BallInCupEnvironment(level=level, nthread=1)
    try:
        dmp = imitate_demonstration()
        res = env.evaluate(dmp.config, np.repeat(dmp.weights[None], draws, axis=0),
                           {"length": length}, seed=stream)
        nominal = env.evaluate(dmp.config, dmp.weights[None], {"length": length})
        return {"successes": int(res.successes.sum()), "draws": draws,
                "rate": float(res.successes.mean()), "mean_return": float(res.returns.mean()),
                "nominal_return": float(nominal.returns[0]),
                "nominal_success": bool(nominal.successes[0])}
    finally:
        env.close()
